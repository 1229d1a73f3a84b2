"""Stairs up from the prosthetic thigh (issue 20): the thigh angle of a gait-lab trial, the
THIGH_FLEXED_CONTACT event in both PRM faces, the controller feeding it, docs/stairs.json in
sync."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from kneectl.recognition.portion import EVENT_BIT
from kneectl.reports import stairs
from kneectl.runtime.controller import PRM_AUX_CHANNELS
from kneectl.sensing.c3d import femur_pitch_rad
from tests.conftest import REPO
from tests.test_prm import assert_faces_agree


def _femur(theta: np.ndarray, heading: float, up: int = 2, side: float = 1.0):  # type: ignore[no-untyped-def]
    """Segment points of a femur flexed by ``theta`` (rad) walking toward ``heading``: origin
    at the knee, a proximal point 0.4 m up its long axis, an anterior point 0.1 m ahead."""
    n = theta.size
    fwd = np.array([math.cos(heading), math.sin(heading), 0.0])
    z = np.array([0.0, 0.0, 1.0])
    knee = np.zeros((3, n)) + np.array([[1.0], [2.0], [0.5]])
    u = -np.sin(theta)[None, :] * fwd[:, None] + np.cos(theta)[None, :] * z[:, None]
    a = np.cos(theta)[None, :] * fwd[:, None] + np.sin(theta)[None, :] * z[:, None]
    pts = [knee, knee + 0.4 * u, knee + 0.1 * a]
    if up != 2:  # the laboratory's vertical another axis (y up)
        pts = [p[[0, 2, 1]] for p in pts]
    return pts


@pytest.mark.parametrize("heading", [0.0, 1.2, math.pi / 2, math.pi, -2.5])
@pytest.mark.parametrize("up", [2, 1])
def test_femur_pitch_does_not_depend_on_heading_or_axes(heading: float, up: int) -> None:
    """The thigh angle from a femur segment is its flexion whatever the walking direction and
    the laboratory's vertical axis (hip flexion less pelvic tilt is not: after a turn it read
    40-52 deg at level strikes)."""
    theta = np.radians(np.linspace(-25.0, 65.0, 19))
    o, p, a = _femur(theta, heading, up)
    got = femur_pitch_rad(o, p, a)
    assert np.allclose(got, theta, atol=1e-12)
    # millimetres or metres alike
    assert np.allclose(femur_pitch_rad(1000 * o, 1000 * p, 1000 * a), theta, atol=1e-12)


def test_the_controller_feeds_the_thigh_angle_to_its_prm() -> None:
    """A device declaring ``thigh_angle``: the controller hands each sample's
    ``thigh_angle_rad`` to its PRM, which holds the thigh's largest angle after a prosthetic
    strike; without the declaration the PRM has no thigh input."""
    from kneectl.devices.device import DeviceWrapper
    from kneectl.runtime.compose import Insoles, build_controller, sim_device
    from kneectl.runtime.config import LoopConfig
    from kneectl.runtime.loop import run_loop

    class WithThigh(DeviceWrapper):
        @property
        def aux_channels(self) -> frozenset[str]:
            return frozenset({"thigh_angle"})

    assert "thigh_angle" in PRM_AUX_CHANNELS
    for declared in (True, False):
        sim = sim_device(Insoles(None), "walking", 83.0, 1000.0)
        dev = (WithThigh(sim, on_read=lambda f: f._replace(thigh_angle_rad=0.9)) if declared
               else sim)
        ctrl, _ = build_controller(dev, 1000.0, mass_kg=83.0)
        dev.start()
        try:
            run_loop(ctrl, dev, 15000, False, LoopConfig())
        finally:
            dev.stop()
        prm = ctrl._prm
        assert prm is not None and prm._latched_in is not None
        held = prm._latched_in.thigh_max_since_strike
        assert (held == 0.9) if declared else held is None
    # new events go last: the bits of the others (in logged masks) stay
    assert EVENT_BIT["THIGH_FLEXED_CONTACT"] == 1 << (len(EVENT_BIT) - 2)
    assert EVENT_BIT["THIGH_LOW_CONTACT"] == 1 << (len(EVENT_BIT) - 1)


def test_faces_agree_with_a_real_thigh_channel(shared_data: Path) -> None:
    """Both PRM faces on a turning trial with its thigh angle (and pelvis yaw), every rule on."""
    from kneectl.runtime.recognition import run_recognition

    path = shared_data / "biomechzoo-turning-gait" / "Turn_HC031A23.c3d"
    run = run_recognition(path)
    assert "thigh_angle" in run.pressures.aux
    th = np.degrees(run.pressures.aux["thigh_angle"])
    assert th.min() > -40.0 and th.max() < 60.0
    # a thigh 35 deg higher: the stairs-up rules fire, and both faces still agree
    raised = run.pressures.aux["thigh_angle"] + math.radians(35.0)
    from kneectl.sensing.c3d import read_c3d_recording

    rec = read_c3d_recording(path)
    assert np.array_equal(rec.channels["R_thigh_angle"], run.pressures.aux["thigh_angle"])
    assert_faces_agree(path, {"thigh_angle": raised}, enable_experimental=True)


def test_stairs_doc_matches_a_fresh_run(shared_data: Path) -> None:
    committed = json.loads((REPO / "docs" / "stairs.json").read_text())
    # the simulated runs take minutes: their committed figures (the page is rendered from them)
    res = stairs.results(shared_data, committed["simulated"])
    assert res == committed, "docs/stairs.json is stale: run make stairs-doc"
    assert res["bars"]["normative"] and res["bars"]["gait_lab"]


def test_stairs_doc_is_rendered_from_its_json() -> None:
    committed = json.loads((REPO / "docs" / "stairs.json").read_text())
    assert (REPO / "docs" / "stairs.md").read_text() == stairs.render(committed)
    # the rules reach the stairs-up family on every simulated stairs run
    sim = committed["simulated"]
    assert all(r["delay_strides"] is not None for r in sim["stairs_up"])
    assert {r["set"] for r in sim["stairs_up"]} == {"design", "held out"}


def test_femur_pitch_of_a_seated_thigh_needs_the_vertical_given() -> None:
    """A thigh flexed 85 deg all the time (seated): the long axis is mostly horizontal, so the
    vertical must come from elsewhere (the reader takes the pelvis segment's)."""
    theta = np.radians(np.full(50, 85.0))
    o, p, a = _femur(theta, 0.7)
    assert np.allclose(femur_pitch_rad(o, p, a, up_axis=2, up_sign=1.0), theta, atol=1e-12)
    assert not np.allclose(femur_pitch_rad(o, p, a), theta, atol=0.1)  # the guess is wrong


def test_a_thigh_column_of_another_format_is_not_the_prms(tmp_path: Path) -> None:
    """Only the C3D reader's per-side thigh angles are taken as the PRM's ``thigh_angle``: a
    frame table's ``R_thigh_angle`` column (unchecked, maybe in degrees) is not."""
    from kneectl.resources import sample_path
    from kneectl.runtime.recognition import run_recognition
    from kneectl.sensing.sources import read_recording

    rec = read_recording(sample_path())
    path = tmp_path / "walk.csv"
    ch = rec.channel
    # the frame schema from the gaitpdb sample: heel = sensor 1, MP = sensors 6 + 7
    cols = {"t": rec.t, "fr1": ch("L1"), "fr2": ch("L6") + ch("L7"), "fr3": ch("R1"),
            "fr4": ch("R6") + ch("R7")}
    cols["R_thigh_angle"] = np.full(rec.t.size, 57.0)  # degrees by mistake
    np.savetxt(path, np.column_stack(list(cols.values())), delimiter=",",
               header=",".join(cols), comments="")
    run = run_recognition(path)
    assert "thigh_angle" not in run.pressures.aux


def test_the_batch_preprocessor_refuses_other_than_four_columns() -> None:
    from kneectl.recognition.config import load_prm_config
    from kneectl.sensing.preprocess import preprocess_batch

    cfg = load_prm_config().preprocess
    for cols in (3, 5, 8):
        with pytest.raises(ValueError, match=r"\(n, 4\)"):
            preprocess_batch(cfg, 100.0, np.ones((20, cols)), compiled=True)
