"""Actuation layer: the above-knee prosthesis model (Popović et al. 1991, Equations 1-12, 17),
simulated sensors and sinks. Not implemented yet.
"""
