"""From vertical ground reaction and centre of pressure to the four localized pressures.

Gait-lab data have force plates, not insoles. kneectl's foot model splits a foot's vertical
force between the two sensor sites of the patent's Table 1 - calcaneus at 0.14 L and MP at
0.76 L along the foot (L = foot length) - by lever arm: with the centre of pressure (COP) at
``y`` (fraction of L from the heel),

    heel share = clip((0.76 - y) / (0.76 - 0.14), 0, 1),   MP share = 1 - heel share

and each localized pressure is its share of the vertical force in body weights.

The BMClab trials give the COP from the force plates (projected on the heel-to-second-metatarsal
axis, the metatarsal marker standing for the MP site). When the COP is not recorded (normative
curves), it is modelled as moving linearly over the stance phase from the heel sensor (0.14 L)
at foot strike to 0.90 L (toe region) at foot off.

What this model cannot capture: the toes' load (beyond the MP site it all goes to MP), any
medio-lateral distribution, the real (non-linear, person-specific) COP path, flat-foot or
forefoot strikes, and the difference between a pressure sensor's local reading and a share of the
whole-foot force. Static characteristics built on it are therefore a model of the patent's, not
a measurement of it; the time-dependent equations do not use it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

HEEL_SITE = 0.14  # Table 1, fraction of foot length from the heel
MP_SITE = 0.76
COP_AT_STRIKE = HEEL_SITE
COP_AT_FOOT_OFF = 0.90

FloatArray = NDArray[np.float64]


def split_heel_mp(fz_bw: FloatArray, cop_fraction: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Heel and MP localized pressures (body weights) from vertical force and COP position."""
    share = np.clip((MP_SITE - np.asarray(cop_fraction)) / (MP_SITE - HEEL_SITE), 0.0, 1.0)
    fz = np.maximum(np.asarray(fz_bw, float), 0.0)
    return fz * share, fz * (1.0 - share)


def modelled_cop(cycle_fraction: FloatArray, foot_off_fraction: float) -> FloatArray:
    """COP (fraction of foot length) of the linear progression model over stance (0..foot off)."""
    s = np.clip(np.asarray(cycle_fraction) / foot_off_fraction, 0.0, 1.0)
    return COP_AT_STRIKE + (COP_AT_FOOT_OFF - COP_AT_STRIKE) * s


def cycle_pressures(cycle_fraction: FloatArray, fz_bw: FloatArray, foot_off_fraction: float,
                    contralateral_strike_fraction: float,
                    cop_fraction: FloatArray | None = None) -> FloatArray:
    """(n, 4) localized pressures over a gait cycle: ipsilateral heel, ipsilateral MP,
    contralateral heel, contralateral MP (body weights). The contralateral foot repeats the
    ipsilateral curves shifted by the contralateral foot-strike time. ``cop_fraction``: the
    measured COP along the foot (fraction of L, NaN in swing); default: the linear model."""
    c = np.asarray(cycle_fraction, float)
    fz = np.asarray(fz_bw, float)
    if cop_fraction is None:
        cop = modelled_cop(c, foot_off_fraction)
    else:
        cop = np.where(np.isfinite(cop_fraction), cop_fraction, COP_AT_FOOT_OFF)
    ih, im = split_heel_mp(fz, cop)
    cc = np.mod(c - contralateral_strike_fraction, 1.0)
    ch, cm = split_heel_mp(np.interp(cc, c, fz), np.interp(cc, c, cop))
    return np.column_stack((ih, im, ch, cm))
