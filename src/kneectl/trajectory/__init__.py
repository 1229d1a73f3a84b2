"""Trajectory layer: the patent's Trajectory Generator (FIG. 18-21, Equations 5-19).

Not implemented yet (issue "Trajectory Generator"). May import sensing and recognition.
"""
