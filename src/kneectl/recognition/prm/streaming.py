"""The streaming face of the PRM: :class:`PhaseRecognizer`, one frame per ``step``.

O(1) work and no growing allocation per frame (the 1 kHz control path). Per frame: block 106
normalization (the kernel :func:`~kneectl.sensing.calibration.normalize_pressures`) ->
:class:`~kneectl.sensing.preprocess.Preprocessor` (filters, derivatives, binary formatting,
STA_BIN) -> heel/MP state machines (block 120) -> phase word (block 122, the kernel
:func:`~kneectl.recognition.phase.phase_word`) -> heel-strike / toe-off detectors on the
normalized (unfiltered) pressures -> Table 16 events -> portion state machine (block 124) ->
cadence (Equation 5).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from kneectl.recognition.config import PRMConfig
from kneectl.recognition.gait_events import CadenceEstimator, ContactDetector
from kneectl.recognition.phase import phase_word
from kneectl.recognition.portion import (
    AvailabilityReport,
    Portion,
    PortionStateMachine,
    PortionTable,
)
from kneectl.recognition.prm.events import AuxInputs, LatchedInputs, event_mask
from kneectl.recognition.prm.plan import LEFT, RIGHT, Plan
from kneectl.recognition.states import SensorStateMachine, SensorStateTables
from kneectl.sensing.calibration import Calibration, normalize_pressures
from kneectl.sensing.filters import SecondOrderFilter
from kneectl.sensing.preprocess import Features, Preprocessor

# ``Recognition(...)`` without the NamedTuple's Python-level ``__new__`` (one frame less per step;
# every field is given)
_new_tuple = tuple.__new__

# the state machine's integer code -> the Portion member (a tuple index: the enum call
# ``Portion(code)`` costs ~10 times more on the per-frame path)
_PORTION_OF_CODE = tuple(sorted(Portion, key=int))


class Recognition(NamedTuple):
    """PRM output for one frame.

    ``f`` normalized pressures (block 106, fraction of standing total); ``states`` decimal labels
    (-1 = no sensor); ``phase`` 40-bit word (0 = unavailable); ``portion`` the :class:`Portion`;
    ``heel_strike`` / ``toe_off`` per foot (left, right) this frame; ``contact`` per foot;
    ``cadence_steps_per_min`` latest Equation 5 estimate (NaN before two strikes);
    ``sensor_fault`` True when this frame's raw pressures had a non-finite value, which was
    replaced by the last valid one (sample-and-hold, as ``nan_policy="hold"`` does in batch).
    """

    f: tuple[float, float, float, float]
    states: tuple[int, int, int, int]
    phase: int
    portion: Portion
    heel_strike: tuple[bool, bool]
    toe_off: tuple[bool, bool]
    contact: tuple[bool, bool]
    cadence_steps_per_min: float
    sensor_fault: bool = False


class PhaseRecognizer:
    """Streaming Phase Recognition Module.

    Parameters
    ----------
    config : PRMConfig
        From :func:`~kneectl.recognition.config.load_prm_config`.
    calibration : Calibration
        Zero and weight values (block 106).
    sampling_rate_hz : float
    available : tuple of 4 bool
        Which of f_r1..f_r4 the layout provides.
    aux_channels : iterable of str
        Auxiliary channels present (``gyro_shank_sound``, ``gyro_thigh_prosthetic``,
        ``knee_angle``, ``gyro_yaw_pelvis``); absent ones make their events unavailable.

    Attributes
    ----------
    report : AvailabilityReport
        Unavailable events, surrogates used and disabled rules.
    """

    def __init__(self, config: PRMConfig, calibration: Calibration, sampling_rate_hz: float,
                 available: tuple[bool, bool, bool, bool] = (True, True, True, True),
                 aux_channels: frozenset[str] | set[str] | tuple[str, ...] = (),
                 states: SensorStateTables | None = None,
                 portions: PortionTable | None = None) -> None:
        self._plan = plan = Plan(config, calibration, sampling_rate_hz, available,
                                  frozenset(aux_channels), states, portions)
        self.report: AvailabilityReport = plan.report
        self._zero = calibration.zero
        self._pre: Preprocessor | None = None
        self._sm = [SensorStateMachine(plan.state_rules[j % 2]) for j in range(4)]
        gp = config.gait_events
        self._swing_share = float(gp.swing_max_share)
        self._heel = [ContactDetector(gp, plan.fs) for _ in range(2)]
        self._foot = [ContactDetector(gp, plan.fs) if available[2 * s + 1] else None
                      for s in range(2)]
        # the detector whose segment STILL_CONTACT measures: the foot's, else the heel's
        self._seg_det = [self._foot[s] or self._heel[s] for s in range(2)]
        self._portion = PortionStateMachine(plan.rules, plan.initial_portion)
        self._cadence = CadenceEstimator(plan.fs)
        self._dfilt = {name: SecondOrderFilter(plan.dcoef) for name in
                       ("gyro_leg", "gyro_prost", "knee")}
        self.reset()

    def reset(self) -> None:
        self._pre = None
        # a frame between begin() and finish(): normalized pressures, features, fault flag
        self._begun: tuple[tuple[float, float, float, float], Features, bool] | None = None
        for sm in self._sm:
            sm.reset()
        for d in self._heel:
            d.reset()
        for fd in self._foot:
            if fd is not None:
                fd.reset()
        self._portion.reset()
        self._cadence.reset()
        for flt in self._dfilt.values():
            flt.reset()
        self._prev_aux = {"gyro_leg": math.nan, "gyro_prost": math.nan, "knee": math.nan}
        self._k = 0
        self._last_btw = -(10**12)
        self._last_hs = [-(10**12), -(10**12)]
        self._foot_swung = [False, False]
        self._foot_unloaded = [False, False]  # ... and carried at most swing_max_share since
        # before any valid frame, a missing sample is taken as the sensor's zero value
        self._last_raw: tuple[float, float, float, float] = self._zero
        # values held from the last prosthetic strike / contact onsets (latched events)
        plan = self._plan
        self._latched_in: LatchedInputs | None = (
            LatchedInputs(math.nan, math.nan, (False, False),
                          math.nan if "thigh_angle" in plan.aux else None)
            if plan.has_aux or plan.has_mp else None)
        self.last_event_mask = 0  # the Table 16 event mask of the last frame

    def step(self, raw: tuple[float, float, float, float],
             gyro_shank_sound: float = math.nan, gyro_thigh_prosthetic: float = math.nan,
             knee_angle: float = math.nan, gyro_yaw_pelvis: float = math.nan,
             thigh_angle: float = math.nan) -> Recognition:
        """Push one frame of raw localized pressures (sensor units) and aux channels.

        Auxiliary values are NaN when the channel is absent (``aux_channels`` fixes which are
        present for the whole run). The same as :meth:`begin` then :meth:`finish`.
        """
        self.begin(raw)
        return self.finish(gyro_shank_sound, gyro_thigh_prosthetic, knee_angle, gyro_yaw_pelvis,
                           thigh_angle)

    def begin(self, raw: tuple[float, float, float, float]) -> None:
        """The first half of :meth:`step` (a real-time controller's first slice of a sample's
        work): the hold of non-finite values, block 106 normalization and the pre-processor
        (filters, derivatives, binary codes). :meth:`finish` must follow before the next
        ``begin``; the pair is :meth:`step`, operation for operation."""
        plan = self._plan
        z = self._zero
        w = plan.cal.weight
        av = plan.available
        fault = False
        if not (raw[0] == raw[0] and raw[1] == raw[1] and raw[2] == raw[2] and raw[3] == raw[3]
                and abs(raw[0]) + abs(raw[1]) + abs(raw[2]) + abs(raw[3]) < math.inf):
            # a non-finite sample would poison the filters for good: hold the last valid frame
            # (missing sensors are NaN by design and are not faults)
            fault = any(av[j] and not math.isfinite(raw[j]) for j in range(4))
            last = self._last_raw
            raw = tuple(raw[j] if math.isfinite(raw[j]) else last[j]  # type: ignore[assignment]
                        for j in range(4))
        self._last_raw = raw
        x: tuple[float, float, float, float] = normalize_pressures(raw[0], raw[1], raw[2], raw[3],
                                                                  z, w, av)
        pre = self._pre
        if pre is None:
            pre = self._pre = Preprocessor(plan.config.preprocess, plan.fs, x)
        self._begun = (x, pre.step(x), fault)

    def finish(self, gyro_shank_sound: float = math.nan, gyro_thigh_prosthetic: float = math.nan,
               knee_angle: float = math.nan, gyro_yaw_pelvis: float = math.nan,
               thigh_angle: float = math.nan) -> Recognition:
        """The second half of :meth:`step` for the frame given to :meth:`begin` (with its
        auxiliary channels): the heel/MP state machines, the phase word, the gait events,
        the Table 16 events, the portion and the cadence."""
        begun = self._begun
        if begun is None:
            raise RuntimeError("PhaseRecognizer.finish without begin")
        self._begun = None
        x, feat, fault = begun
        plan = self._plan
        av = plan.available
        codes = feat.codes
        sm = self._sm
        if plan.all_sensors:
            s0, s1, s2, s3 = (sm[0].step(codes[0]), sm[1].step(codes[1]), sm[2].step(codes[2]),
                              sm[3].step(codes[3]))
            states = (s0, s1, s2, s3)
            phase = phase_word(s0, s1, s2, s3)
        else:
            states = (sm[0].step(codes[0]) if av[0] else -1, sm[1].step(codes[1]) if av[1] else -1,
                      sm[2].step(codes[2]) if av[2] else -1, sm[3].step(codes[3]) if av[3] else -1)
            phase = 0
        # gait events on normalized, unfiltered pressures; left and right are written out (not
        # a loop over sides) because this is the per-frame hot path
        k = self._k
        hs_l = hs_r = to_l = to_r = False
        heel, foot = self._heel, self._foot
        swung = self._foot_swung
        unloaded = self._foot_unloaded
        load_l = x[0] + x[1]
        load_r = x[2] + x[3]
        # the most a foot may carry, at some frame of its swing, for the heel rise that ends the
        # swing to be a strike: a share of the two feet's load (a weight shift while standing
        # leaves each foot 35 % or more; a swinging foot carries nothing)
        share_cap = self._swing_share * ((load_l if load_l > 0.0 else 0.0)
                                         + (load_r if load_r > 0.0 else 0.0))
        ev = heel[0].step(x[0])
        fd = foot[0]
        if fd is None:
            fev, c_l = ev, heel[0].in_contact
            hs_l = ev == 1
        else:
            # a heel rise is a heel strike only if the whole foot left the ground since the
            # last one (a pivot on the forefoot unloads the heel but is no step) and unloaded
            # (a weight shift from foot to foot is no step either)
            if ev == 1:
                hs_l = swung[0] and unloaded[0]
                swung[0] = False
                unloaded[0] = False
            fev = fd.step(load_l)
            c_l = fd.in_contact
            if fev == -1 or (k == 0 and not c_l):
                swung[0] = True
            if swung[0] and (load_l if load_l > 0.0 else 0.0) <= share_cap:
                unloaded[0] = True
        if hs_l:
            self._cadence.heel_strike(k, LEFT)
        fev_l = fev
        to_l = fev == -1
        ev = heel[1].step(x[2])
        fd = foot[1]
        if fd is None:
            fev, c_r = ev, heel[1].in_contact
            hs_r = ev == 1
        else:
            if ev == 1:
                hs_r = swung[1] and unloaded[1]
                swung[1] = False
                unloaded[1] = False
            fev = fd.step(load_r)
            c_r = fd.in_contact
            if fev == -1 or (k == 0 and not c_r):
                swung[1] = True
            if swung[1] and (load_r if load_r > 0.0 else 0.0) <= share_cap:
                unloaded[1] = True
        if hs_r:
            self._cadence.heel_strike(k, RIGHT)
        to_r = fev == -1
        hs = (hs_l, hs_r)
        contact = (c_l, c_r)
        last_hs = self._last_hs
        if hs_l:
            last_hs[0] = k
        if hs_r:
            last_hs[1] = k
        aux = None
        if plan.has_aux:
            aux = self._aux_inputs(gyro_shank_sound, gyro_thigh_prosthetic, knee_angle,
                                   gyro_yaw_pelvis)
        latched = self._latched_in
        # held values change only at a prosthetic strike or a foot-contact onset (a rise of a
        # foot detector; the first frame, which has none, starts no contact)
        if latched is not None and (hs[plan.prost] or (fev_l == 1 and foot[0] is not None)
                                    or (fev == 1 and foot[1] is not None)):
            latched = self._latch(latched, feat, x, hs, (fev_l == 1, fev == 1), knee_angle)
        if latched is not None and latched[3] is not None:
            # the prosthetic thigh's largest angle from its strike on, over the thigh window
            # (np.fmax: a NaN sample leaves it as it is)
            since = k - last_hs[plan.prost]
            m = latched[3]
            if since == 0 or (since <= plan.thigh_window and thigh_angle == thigh_angle
                               and not thigh_angle <= m):
                m = thigh_angle
            if m is not latched[3]:
                self._latched_in = latched = latched._replace(thigh_max_since_strike=m)
        seg = self._seg_det
        mask = event_mask(plan, codes, feat.sta_bin, x, (k - last_hs[0], k - last_hs[1]), contact,
                          (seg[0].frames_in_segment, seg[1].frames_in_segment),
                          heel[plan.leg].last_swing_frames, aux, latched)
        self.last_event_mask = mask
        portion = _PORTION_OF_CODE[self._portion.step(mask)]
        self._k = k + 1
        return _new_tuple(Recognition, (x, states, phase, portion, hs, (to_l, to_r), contact,
                                        self._cadence.cadence_steps_per_min, fault))

    def _aux_inputs(self, g_leg: float, g_prost: float, knee: float,
                    yaw: float) -> AuxInputs:
        plan = self._plan
        fs = plan.fs
        # derivative = derivative filter of the backward difference (as for the pressures)
        dg_leg = self._aux_derivative("gyro_leg", g_leg, fs)
        dg_prost = self._aux_derivative("gyro_prost", g_prost, fs)
        dknee = self._aux_derivative("knee", knee, fs)
        if abs(g_leg) >= plan.config.portion.btw_swing_speed_rad_s:  # False for NaN
            self._last_btw = self._k
        return AuxInputs(g_leg, dg_leg, g_prost, dg_prost, self._k - self._last_btw, knee,
                         dknee, yaw)

    def _aux_derivative(self, name: str, v: float, fs: float) -> float:
        prev = self._prev_aux[name]
        if math.isnan(prev):
            prev = v
        self._prev_aux[name] = v
        return self._dfilt[name].step((v - prev) * fs) if not math.isnan(v) else 0.0

    def _latch(self, prev: LatchedInputs, feat: Features, x: tuple[float, ...],
               hs: tuple[bool, bool], foot_rise: tuple[bool, bool],
               knee: float) -> LatchedInputs:
        """Hold the values decided at a prosthetic strike or a foot-contact onset."""
        plan = self._plan
        ks, d1s, ff, ts = prev
        prost = plan.prost
        if hs[prost]:
            ks = knee if plan.has_aux else math.nan  # the knee is an auxiliary channel
            d1s = feat.d1[2 * prost]
        ff_l, ff_r = ff
        if foot_rise[0] and self._foot[0] is not None:
            ff_l = x[1] > x[0]
        if foot_rise[1] and self._foot[1] is not None:
            ff_r = x[3] > x[2]
        self._latched_in = lat = LatchedInputs(ks, d1s, (ff_l, ff_r), ts)
        return lat
