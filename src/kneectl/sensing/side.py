"""The side of the body, resolved once: which of the four localized pressures are whose.

The pressures are ``f_r1..f_r4`` = left heel, left MP, right heel, right MP (patent FIG. 8a-8d;
:data:`kneectl.sensing.layouts.SENSOR_NAMES`). Every layer that needs "the prosthetic foot's
sensors" or "the sound foot's" asks a :class:`Side` instead of mapping a string to indices.

Examples
--------
>>> from kneectl.sensing.side import Side
>>> s = Side.parse("right")
>>> s.sensors, s.other.sensors, s.prefix
((2, 3), (0, 1), 'R')
>>> s == "right"
True
"""

from __future__ import annotations

from enum import StrEnum


class Side(StrEnum):
    """A side of the body; equal to its name (``Side.RIGHT == "right"``), so that the
    configuration files keep their strings."""

    LEFT = "left"
    RIGHT = "right"

    @classmethod
    def parse(cls, value: str) -> Side:
        """``value`` as a side; a ``ValueError`` naming the two allowed values otherwise."""
        try:
            return cls(value)
        except ValueError:
            raise ValueError(f"side: expected 'left' or 'right', got {value!r}") from None

    @property
    def pair_index(self) -> int:
        """0 for the left side, 1 for the right (the order of per-foot pairs)."""
        return 1 if self is Side.RIGHT else 0

    @property
    def sensors(self) -> tuple[int, int]:
        """(heel, MP) columns of this foot among ``f_r1..f_r4`` (0-based)."""
        return (2, 3) if self is Side.RIGHT else (0, 1)

    @property
    def heel(self) -> int:
        """The heel column of this foot among ``f_r1..f_r4`` (0-based)."""
        return self.sensors[0]

    @property
    def mp(self) -> int:
        """The metatarsophalangeal (MP) column of this foot among ``f_r1..f_r4`` (0-based)."""
        return self.sensors[1]

    @property
    def other(self) -> Side:
        """The contralateral side."""
        return Side.LEFT if self is Side.RIGHT else Side.RIGHT

    @property
    def prefix(self) -> str:
        """``"L"`` or ``"R"``, as in the channel names ``L_total``, ``R_ref_strike``."""
        return "R" if self is Side.RIGHT else "L"


SIDES = (Side.LEFT, Side.RIGHT)
"""Both sides, left first (the order of ``f_r1..f_r4``)."""
