"""Recognition layer: the Phase Recognition Module (PRM) of the patent.

Heel and MP state machines (Tables 6-7, 9-12), 40-bit phase words (block 122, Tables 13-14),
the portion-of-locomotion state machine (block 124, FIG. 6, Tables 15-16), heel strikes,
toe-offs and cadence (Equations 5-6). Imports only :mod:`kneectl.sensing`.
"""

from kneectl.recognition.phase import decode_phase, encode_phase

__all__ = ["decode_phase", "encode_phase"]
