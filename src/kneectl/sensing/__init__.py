"""Sensing layer: sources (readers), sensor layouts, calibration, the Eq. 3-4 filter,
derivatives, binary formatting and complementary signals (patent FIG. 15-17, Tables 3-5, 8).

Imports nothing from the layers above.
"""
