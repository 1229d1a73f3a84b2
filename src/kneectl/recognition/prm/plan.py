"""What both faces of the PRM derive once from config, calibration and the sensors present.

:class:`Plan` resolves the prosthetic side, the inputs the layout provides, the compiled portion
rules (block 124) and the event bits and frame counts the event logic uses; the streaming
(:mod:`.streaming`) and batch (:mod:`.batch`) faces read the same plan, so they cannot disagree
on a threshold or a window.
"""

from __future__ import annotations

from kneectl.recognition.config import PRMConfig
from kneectl.recognition.portion import (
    EVENT_BIT,
    Portion,
    PortionTable,
    compile_rules,
    load_portion_table,
)
from kneectl.recognition.states import SensorStateTables, load_state_tables
from kneectl.sensing.calibration import Calibration
from kneectl.sensing.filters import filter_coefficients
from kneectl.sensing.side import SIDES, Side

HEEL, MP = 0, 1
LEFT, RIGHT = Side.LEFT.pair_index, Side.RIGHT.pair_index


class Plan:
    """Everything derived once from config + calibration + availability (shared by both faces)."""

    def __init__(self, config: PRMConfig, calibration: Calibration, sampling_rate_hz: float,
                 available: tuple[bool, bool, bool, bool], aux: frozenset[str],
                 states: SensorStateTables | None, portions: PortionTable | None) -> None:
        self.config = config
        self.cal = calibration
        self.fs = float(sampling_rate_hz)
        self.available = available
        self.aux = aux
        st = states or load_state_tables()
        self.state_rules = (st.heel, st.mp)
        prost_side = Side.parse(config.prosthetic_side)
        prost, leg = prost_side.pair_index, prost_side.other.pair_index
        self.prost, self.leg = prost, leg
        # sensor index of (foot, region): f_r1 left heel, f_r2 left MP, f_r3 right heel, f_r4 ...
        self.idx = {(s.pair_index, region): s.sensors[region] for s in SIDES
                    for region in (HEEL, MP)}
        inputs: set[str] = set()
        for side, name in ((leg, "leg"), (prost, "prost")):
            if available[self.idx[(side, HEEL)]]:
                inputs.add(f"heel_{name}")
            if available[self.idx[(side, MP)]]:
                inputs.add(f"mp_{name}")
        gyro_map = {"gyro_shank_sound": "gyro_leg", "gyro_thigh_prosthetic": "gyro_prost",
                    "knee_angle": "knee", "gyro_yaw_pelvis": "yaw", "thigh_angle": "thigh"}
        inputs |= {v for k, v in gyro_map.items() if k in aux}
        self.inputs = inputs
        table = portions or load_portion_table()
        self.rules, self.report = compile_rules(table, inputs, self.fs,
                                                config.enable_experimental, config.enable_curve)
        self.initial_portion = Portion[table.initial]
        self.all_sensors = all(available)
        self.dcoef = filter_coefficients(config.preprocess.derivative_filter, self.fs,
                                         "preprocess.derivative_filter.cutoff_hz")
        p = config.portion
        self.still_frames = int(round(p.still_contact_s * self.fs))
        self.swing_min = int(round(p.typical_swing_min_s * self.fs))
        self.swing_max = int(round(p.typical_swing_max_s * self.fs))
        self.btw_window = int(round(p.btw_swing_window_s * self.fs))
        self.strike_window = int(round(p.strike_window_s * self.fs))
        self.env_heel = p.sta_envelope_heel
        self.env_mp = p.sta_envelope_mp
        self.zv_fr = config.preprocess.thresholds.zv_fr
        b = EVENT_BIT
        self.side_bits = tuple(
            (side, (b[f"SWING_{nm}"], b[f"FR_BIN_{nm}_heel"], b[f"FR_BIN_{nm}_mp"],
                    b[f"FR_LOW_{nm}_heel"], b[f"FR_HIGH_{nm}_heel"], b[f"FR_LOW_{nm}_mp"],
                    b[f"FR_HIGH_{nm}_mp"], b[f"SUM_BIN_{nm}"], b[f"STILL_CONTACT_{nm}"]))
            for side, nm in ((leg, "leg"), (prost, "prost")))
        self.gyro_bits = ((b["STATIC_GR_leg"], b["GR_POS_leg"]),
                          (b["STATIC_GR_prost"], b["GR_POS_prost"]))
        self.forefoot_bits = ((leg, b["FOREFOOT_FIRST_leg"]), (prost, b["FOREFOOT_FIRST_prost"]))
        self.b_sta = b["STA_BIN"]
        self.b_typical = b["TYPICAL_SWING_leg"]
        self.has_aux = bool(aux & {"gyro_shank_sound", "gyro_thigh_prosthetic", "knee_angle",
                                   "gyro_yaw_pelvis", "thigh_angle"})
        self.has_mp = available[1] or available[3]
        self.bits = EVENT_BIT
        # read by the event kernel on every frame (a tuple unpacking each)
        self.level_consts = (self.strike_window, self.env_heel, self.env_mp, self.zv_fr,
                             self.still_frames, self.swing_min, self.swing_max, self.b_sta,
                             self.b_typical)
        self.side_consts = tuple((side, 2 * side, 2 * side + 1) + bits
                                 for side, bits in self.side_bits)
        fb = dict(self.forefoot_bits)
        self.latched_bits = (b["KNEE_FLEXED_STRIKE"], b["KNEE_MID_STRIKE"],
                             b["KNEE_EXTENDED_STRIKE"], b["HEEL_FAST_LOADING_prost"],
                             fb[LEFT], fb[RIGHT], b["THIGH_FLEXED_CONTACT"],
                             b["THIGH_LOW_CONTACT"])
        self.thigh_window = int(round(p.stair_thigh_window_s * self.fs))
        self.latched_consts = (p.stair_knee_rad, p.ramp_knee_rad, p.extended_knee_rad,
                               p.fast_heel_loading_per_s, p.stair_thigh_rad)
