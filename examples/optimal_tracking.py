"""Popović et al. 1991: optimal tracking of a real gait cycle with a 45 N·m torque limit.

Needs ../shared/data (BMClab walk2). Run: .venv/bin/python examples/optimal_tracking.py
"""

from pathlib import Path

from kneectl.datasets.body_segments import deleva_body
from kneectl.datasets.gait_input import load_bmclab_cycle
from kneectl.evaluation.popovic import simulate
from kneectl.plant.model import AKPModel

data = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "bmclab-bmc-gait"
motion = load_bmclab_cycle(data / "walk2.trc", data / "walk2.forces", lookahead_s=0.3)
model = AKPModel()                                         # Table 1 body (the tracker's)
plant = AKPModel(deleva_body(data.parent))                 # the leg it drives: another body
for method in ("paper", "paper-hold", "horizon"):
    r = simulate(model, motion, method, limit_nm=45.0, plant="rk4", plant_model=plant)
    print(f"{method:8s} RMS shank {r.rms_shank_deg:.3f} deg, thigh {r.rms_thigh_deg:.3f} deg, "
          f"saturated {100 * r.saturation_fraction:.1f} % of samples, "
          f"E_knee {r.energy_knee_j:.1f} J, E_hip {r.energy_hip_j:.1f} J, "
          f"torque chatter {r.torque_chatter_nm:.1f} N·m/sample")
