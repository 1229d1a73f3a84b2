"""Regulation layer: the patent's Regulator (Equations 20-27) and Popović's optimal tracking.

Not implemented yet. May import sensing, recognition and trajectory.
"""
