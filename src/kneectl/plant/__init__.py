"""Actuation layer: the above-knee prosthesis model (Popović et al. 1991, Equations 1-12, 17;
:mod:`kneectl.plant.model`) and the residual limb's thigh template that the walking-leg
simulation replays (:mod:`kneectl.plant.thigh`).
"""
