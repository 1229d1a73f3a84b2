"""What counts as a buckle (the closed loop's criterion; kept apart so that every judge of a
run - :mod:`kneectl.evaluation.closed_loop`, :mod:`kneectl.evaluation.mujoco_outcomes` -
imports the same numbers without importing each other), and :func:`true_runs`, the stretches
of a per-frame mask they all measure them on."""

import numpy as np

# A buckle: the knee flexing beyond this while the foot carries a quarter of the body weight
# (level walking's loaded stance stays below 25 deg; a knee that lands flexed and extends
# under the load is not giving way; docs/safety.md), or held beyond it under half the body
# weight (a knee that landed flexed and is stopped there by the brake: the user falls)
BUCKLE_FLEXION_DEG = 40.0
BUCKLE_LOAD_SHARE = 0.25
HELD_FLEXED_LOAD_SHARE = 0.5  # ... or held at BUCKLE_FLEXION_DEG or more under half the body
HELD_FLEXED_S = 0.05          # weight for this long (fixed before measuring, 2026-12-16)


def true_runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The runs of True in ``mask``: their first indices and one past their last."""
    d = np.diff(np.concatenate(([0], np.asarray(mask).astype(np.int8), [0])))
    return np.flatnonzero(d == 1), np.flatnonzero(d == -1)
