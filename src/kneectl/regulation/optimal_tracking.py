"""Optimal tracking with torque limits: Popović, Oğuztöreli & Stein (1991), Appendix A, and a
receding-horizon extension under the same limits.

Both controllers see the plant through :class:`AffineModel` (``affine_terms(x, inputs)`` giving
Eq. 10-11's P and G), so this layer does not import the plant layer; ``kneectl.plant.model``'s
``AKPModel`` satisfies the protocol.

Paper method (A1-A20), per sample n with step h::

    y1 = x1 + 2 h x2 + h^2 P1,  y3 = x3 + 2 h x4 + h^2 P2            (A6)
    Q_j = h^2 G_j                                                     (A7)
    E1 = Q1^2 + Q3^2, E2 = E3 = Q1 Q2 + Q3 Q4, E4 = Q2^2 + Q4^2        (A20)
    E5 = Q1 (z1[n+2] - y1) + Q3 (z3[n+2] - y3)
    E6 = Q2 (z1[n+2] - y1) + Q4 (z3[n+2] - y3)
    W1 = E5 E4 - E6 E2, W2 = E1 E6 - E3 E5, W3 = E1 E4 - E2 E3        (A19)
    V_k = W_k / W3,  u_k = clip(V_k, M1, M2)                          (A17-A18)

i.e. the two torques that put both angles on the desired trajectory two samples ahead, each
clipped to the torque limits. Counted as in the paper it is a few tens of multiplications.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


class Affine(Protocol):
    """Eq. 10-11's terms at one state: dd(phi_S) = P1 + G1 u1 + G2 u2, dd(phi_T) = P2 + G3 u1 +
    G4 u2 (rad/s^2, rad/s^2 per N·m)."""

    @property
    def p1(self) -> float: ...
    @property
    def p2(self) -> float: ...
    @property
    def g1(self) -> float: ...
    @property
    def g2(self) -> float: ...
    @property
    def g3(self) -> float: ...
    @property
    def g4(self) -> float: ...


class AffineModel(Protocol):
    """What a model-based controller needs from the plant: Eq. 10-11's affine terms."""

    def affine_terms(self, x: tuple[float, float, float, float], inp: Any) -> Affine: ...


class PaperOptimalTracker:
    """Appendix A's closed-form discrete optimal tracking, clipped to [M1, M2] (N·m).

    Parameters
    ----------
    h_s : float
        Sampling period h = T/N (s).
    torque_min_nm, torque_max_nm : float
        M1, M2 of Eq. 13, the same for both joints.
    """

    __slots__ = ("h", "m1", "m2")

    def __init__(self, h_s: float, torque_min_nm: float, torque_max_nm: float) -> None:
        if not torque_min_nm < torque_max_nm:
            raise ValueError("need torque_min_nm < torque_max_nm")
        self.h = h_s
        self.m1 = torque_min_nm
        self.m2 = torque_max_nm

    def step(self, x: tuple[float, float, float, float], a: Affine, z1_next2: float,
             z3_next2: float) -> tuple[float, float]:
        """Control (u1 = knee, u2 = hip torque, N·m) at sample n from the state x_n, the affine
        terms at x_n and the desired shank/thigh angles two samples ahead (rad)."""
        h = self.h
        hh = h * h
        y1 = x[0] + 2.0 * h * x[1] + hh * a.p1
        y3 = x[2] + 2.0 * h * x[3] + hh * a.p2
        q1, q2, q3, q4 = hh * a.g1, hh * a.g2, hh * a.g3, hh * a.g4
        e1 = q1 * q1 + q3 * q3
        e2 = q1 * q2 + q3 * q4
        e4 = q2 * q2 + q4 * q4
        r1 = z1_next2 - y1
        r3 = z3_next2 - y3
        e5 = q1 * r1 + q3 * r3
        e6 = q2 * r1 + q4 * r3
        w1 = e5 * e4 - e6 * e2
        w2 = e1 * e6 - e2 * e5
        w3 = e1 * e4 - e2 * e2
        v1 = w1 / w3
        v2 = w2 / w3
        m1, m2 = self.m1, self.m2
        return (m1 if v1 < m1 else m2 if v1 > m2 else v1,
                m1 if v2 < m1 else m2 if v2 > m2 else v2)


class HorizonTracker:
    """Receding-horizon tracking under the same torque limits (kneectl's extension).

    At each sample the model is linearized in the controls along the horizon: with the affine
    terms P_k, G_k taken at the desired state z_k for the future samples (at the measured state
    for the current one), the Euler recursion of Eq. A4 makes the predicted angles an affine
    function of the H future torque pairs. The torques minimize the squared tracking error of
    both angles over the horizon (plus a small torque penalty ``effort_weight``) within
    [M1, M2], a bounded linear least-squares problem solved exactly by
    ``scipy.optimize.lsq_linear(method="bvls")``; the first pair is applied. SciPy is imported
    only when this controller is used: it is a design-study controller, not one for the
    per-frame loop on a small board (the paper method is).

    Parameters
    ----------
    h_s : float
    torque_min_nm, torque_max_nm : float
    horizon : int
        Number of samples H.
    block : int
        Move blocking: after the first sample, the planned torques are held over blocks of this
        many samples, so a long horizon stays a small problem (the first pair, the one applied,
        is free; all are re-planned every sample).
    effort_weight : float
        Weight of sum u^2 (rad^2 per (N·m)^2), a regularization that keeps the problem well posed.
    first_weight : float
        Weight of the two-samples-ahead error, the one the paper's method zeroes: with it the
        controller reproduces the paper's torques when no limit binds, and uses the rest of
        the horizon to plan around the limits when they do.
    """

    def __init__(self, h_s: float, torque_min_nm: float, torque_max_nm: float,
                 horizon: int = 40, block: int = 4, effort_weight: float = 1e-12,
                 first_weight: float = 30.0) -> None:
        self.h = h_s
        self.m1 = torque_min_nm
        self.m2 = torque_max_nm
        self.horizon = horizon
        self.block = max(1, block)
        self.first_weight = first_weight
        self.effort = effort_weight

    def step(self, x: tuple[float, float, float, float], terms: list[Affine],
             z1: FloatArray, z3: FloatArray) -> tuple[float, float]:
        """Control at sample n.

        ``terms[j]`` are the affine terms for sample n + j (j = 0..H-1); ``z1[j]``, ``z3[j]``
        the desired angles at sample n + 1 + j (j = 0..H-1).
        """
        h = self.h
        hz = len(terms)
        blk = self.block
        # decision pair of sample j: the first sample has its own pair, later ones share one
        # pair per block of ``blk`` samples
        pair = [0] + [1 + (j - 1) // blk for j in range(1, hz)]
        nu = 2 * (pair[-1] + 1)
        # x_{k+1} = x_k + h v_k ; v_{k+1} = v_k + h (P_k + G_k u_k): affine in u.
        pos_c = np.zeros((2, nu))
        vel_c = np.zeros((2, nu))
        pos0 = np.array([x[0], x[2]])
        vel0 = np.array([x[1], x[3]])
        rows = []
        rhs = []
        for j in range(hz):
            a = terms[j]
            pos0 = pos0 + h * vel0
            pos_c = pos_c + h * vel_c
            vel0 = vel0 + h * np.array([a.p1, a.p2])
            vel_c = vel_c.copy()
            col = 2 * pair[j]
            vel_c[0, col] += h * a.g1
            vel_c[0, col + 1] += h * a.g2
            vel_c[1, col] += h * a.g3
            vel_c[1, col + 1] += h * a.g4
            w = self.first_weight if j == 1 else 1.0
            rows.append(w * pos_c)
            rhs.append(w * (np.array([z1[j], z3[j]]) - pos0))
        amat = np.vstack(rows + [np.sqrt(self.effort) * np.eye(nu)])
        bvec = np.concatenate(rhs + [np.zeros(nu)])
        from scipy.optimize import lsq_linear

        sol = lsq_linear(amat, bvec, bounds=(self.m1, self.m2), method="bvls", tol=1e-12)
        return float(sol.x[0]), float(sol.x[1])
