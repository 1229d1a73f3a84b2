"""``docs/mujoco.md``: kneectl and the OSL FSM side by side on the MuJoCo Open-Source Leg.

``python -m kneectl.reports.mujoco`` (``make mujoco-doc``) runs each controller for 30 s on the
same model, human side and seed, writes the results to ``docs/mujoco.json`` and renders
``docs/mujoco.md`` from it. A test renders the JSON again and compares, checks that the
JSON was made from the present configuration and model, and (on the machine and MuJoCo build
that made it) re-runs the rows.

Rows: kneectl (PRM -> TG -> PID, ``kneectl run --device mujoco``), the OSL FSM (MyoSuite's,
``--controller osl-fsm``), and the trivial method beside them: a locked knee (a stiff spring
at 5 deg, no sensing). Every figure is from the simulator's truth by one function
(:func:`kneectl.evaluation.mujoco_outcomes.body_metrics`), so the rows are judged alike.

A second table runs kneectl on each terrain (``--terrain``, :data:`TERRAINS`, issue 20 item
3): its outcomes and how well the PRM's portion follows the simulator's ``terrain_portion``
(:func:`kneectl.evaluation.terrain.score_run`), and the OSL FSM's outcomes on the same
terrain. The level row is the kneectl and osl-fsm rows' runs. A third table runs kneectl on
each terrain again with the PRM's experimental stairs/ramps rules on and the knee encoder fed
to it (off as shipped). A fourth runs the course (``--terrain course``: level, ramp up, level,
stairs up, landing, stairs down, level, ramp down, level) with kneectl (shipped and experimental
PRM rules) and the OSL FSM, and says per stretch of it which controller completed it without a
fall or a buckle (:func:`kneectl.evaluation.terrain.segment_outcomes`, issue 20 item 5).
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import platform
import tempfile
from pathlib import Path
from typing import Any

from kneectl.reports._docfile import cpu_model
from kneectl.resources import data_path

DURATION_S = 30.0
ROWS = ("kneectl", "osl-fsm", "locked-knee")
TERRAINS = ("level", "ramp-up", "ramp-down", "stairs-up", "stairs-down")
COURSE = "course"
# the course's bar (issue 20, fixed before measuring): the PRM's family on >= 95 % of the
# frames outside one stride after each change, every change within 2 strides, no fall, no
# buckle with kneectl's controller
COURSE_AGREEMENT_MIN = 0.95
COURSE_DELAY_MAX_STRIDES = 2.0
# the truth's portion that each terrain is about (its agreement is the table's)
TERRAIN_PORTION = {"level": "level", "ramp-up": "ramp_up", "ramp-down": "ramp_down",
                   "stairs-up": "stairs_up", "stairs-down": "stairs_down"}


def _sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def provenance() -> dict[str, str]:
    """What the results depend on: the device's code and configuration, the model's file and
    the simulator's build, the machine."""
    import mujoco

    from kneectl.devices import osl_mujoco

    model = osl_mujoco._model_file(osl_mujoco.load_mujoco_config(), None)
    return {"osl_mujoco.py": _sha(Path(osl_mujoco.__file__)),
            "mujoco.toml": _sha(data_path("mujoco.toml")),
            "model": _sha(model), "mujoco": str(mujoco.__version__),
            "myo-sim": importlib.metadata.version("myo-sim"),
            "machine": f"{platform.machine()} {cpu_model()}"}




def run_row(name: str, out: Path, duration_s: float = DURATION_S) -> dict[str, Any]:
    """One row's run (its summary)."""
    from kneectl.evaluation.mujoco_peer import locked_knee_law, run_law, run_osl_fsm

    if name == "kneectl":
        from kneectl.evaluation.closed_loop import run_closed_loop
        from kneectl.runtime.replay import replay_run

        _res, s = run_closed_loop(None, None, None, device="mujoco", duration_s=duration_s,
                                  out=out)
        s["body"]["safe_state_s"] = s["safe_state_s"]
        # the run's loop time includes MuJoCo's physics (the device's write steps it); the
        # controller's own is measured on the run's replay (the logged frames read back, the
        # same decisions: replay_identical)
        rep = replay_run(out, out / "replay")
        rs = json.loads((out / "replay" / "summary.json").read_text())
        s["compute_us_p50"] = rs["compute_us_p50"]
        s["replay_identical"] = rep["identical"]
        return s
    if name == "osl-fsm":
        return run_osl_fsm(out, duration_s)
    if name == "locked-knee":
        return run_law(out, lambda dev: locked_knee_law(), "locked-knee",
                       duration_s=duration_s, description="a stiff spring at 5 deg")
    raise ValueError(name)


def row_figures(name: str, s: dict[str, Any]) -> dict[str, Any]:
    """The figures of a row the document shows (and a re-run is compared on)."""
    b = s["body"]
    st = s.get("strikes", {}).get("prosthetic", {})
    score = st.get("prm") or st.get("stance_onsets") or {}
    return {"controller": name, "stop_reason": s["stop_reason"], "fell": s["fell"],
            "buckled": b["buckled"], "pelvis_min_height_m": s["pelvis_min_height_m"],
            "strides": s["strides"], "safe_state_s": s.get("safe_state_s"),
            "strike_recall": score.get("recall"), "strike_precision": score.get("precision"),
            "strike_reference": score.get("reference"),
            "stance_flexion_deg": b["stance_flexion_deg"], "swing_peak_deg": b["swing_peak_deg"],
            "knee_torque_peak_nm": b["knee_torque_peak_nm"],
            "knee_energy_per_stride_j": b["knee_energy_per_stride_j"],
            "compute_us_p50": s.get("compute_us_p50"),
            "replay_identical": s.get("replay_identical"),
            "knee_rms_vs_setpoint_deg": s.get("knee_rms_error_deg"),
            "raw_threshold_recall": st.get("raw_threshold", {}).get("recall"),
            "raw_threshold_precision": st.get("raw_threshold", {}).get("precision")}


def run_terrain(kind: str, out: Path, duration_s: float = DURATION_S,
                experimental: bool = False) -> dict[str, Any]:
    """kneectl's run on one terrain (its summary; ``kneectl run --device mujoco --terrain``);
    ``experimental``: with the PRM's stairs/ramps rules and the knee encoder fed to it
    (``prm.toml`` ``enable_experimental``, ``knee_angle_input``; off as shipped)."""
    from kneectl.evaluation.closed_loop import run_closed_loop
    from kneectl.recognition.config import load_prm_config

    prm = (load_prm_config().model_copy(update={"enable_experimental": True,
                                                "knee_angle_input": True})
           if experimental else None)
    _res, s = run_closed_loop(None, None, None, device="mujoco", duration_s=duration_s,
                              out=out, terrain=kind, prm=prm)
    return s


def experimental_figures(kind: str, s: dict[str, Any]) -> dict[str, Any]:
    """The PRM's figures on a terrain with its experimental rules (``exp_`` keys)."""
    f = terrain_figures(kind, s)
    return {f"exp_{k}": f[k] for k in ("fell", "buckled", "agreement", "agreement_on_portion",
                                       "delay_strides", "recognized", "false_transitions")}


def terrain_figures(kind: str, s: dict[str, Any]) -> dict[str, Any]:
    """The figures of a terrain row (from a kneectl run's summary)."""
    tp = s["terrain_portions"]
    own = TERRAIN_PORTION[kind]
    tr = [t for t in tp["transitions"] if t["to"] == own]
    return {"terrain": kind, "stop_reason": s["stop_reason"], "fell": s["fell"],
            "buckled": s["body"]["buckled"], "pelvis_min_height_m": s["pelvis_min_height_m"],
            "strides": s["strides"], "safe_state_s": s.get("safe_state_s"),
            "portion_s": tp["truth_s"].get(own), "agreement": tp["agreement"],
            "agreement_on_portion": tp["by_portion"].get(own),
            "delay_strides": tr[0]["delay_strides"] if tr else None,
            "recognized": bool(tr) and tr[0]["delay_strides"] is not None,
            "false_transitions": tp["false_transitions"]}


def run_osl_fsm_on(kind: str, out: Path, duration_s: float = DURATION_S) -> dict[str, Any]:
    """The OSL FSM's run on one terrain (``--controller osl-fsm --terrain``)."""
    from kneectl.evaluation.mujoco_peer import run_osl_fsm

    return run_osl_fsm(out, duration_s, terrain=kind)


def fsm_figures(s: dict[str, Any]) -> dict[str, Any]:
    """The OSL FSM's outcomes on a terrain row."""
    return {"fsm_fell": s["fell"], "fsm_buckled": s["body"]["buckled"],
            "fsm_strides": s["strides"]}


def terrain_config() -> dict[str, Any]:
    """The terrain's parameters the document names (mujoco.toml [terrain])."""
    from kneectl.devices.osl_mujoco import load_mujoco_config

    t = load_mujoco_config().terrain
    return {"run_in_m": t.run_in_m, "ramp_slope_deg": t.ramp_slope_deg,
            "ramp_length_m": t.ramp_length_m, "stair_rise_m": t.stair_rise_m,
            "stair_tread_m": t.stair_tread_m, "steps": t.steps,
            "course_level_m": t.course_level_m, "landing_m": t.landing_m}


def course_figures(s: dict[str, Any]) -> dict[str, Any]:
    """The figures of a course run (kneectl's or the OSL FSM's summary): its outcomes, the
    PRM's scores when it has them, and the per-stretch outcomes (``segments``)."""
    tp = s.get("terrain_portions") or {}
    return {"stop_reason": s["stop_reason"], "fell": s["fell"],
            "buckled": s["body"]["buckled"], "pelvis_min_height_m": s["pelvis_min_height_m"],
            "strides": s["strides"], "safe_state_s": s.get("safe_state_s"),
            "agreement": tp.get("agreement"), "max_delay_strides": tp.get("max_delay_strides"),
            "false_transitions": tp.get("false_transitions"),
            "segments": s.get("segments", [])}


def course_results(out: Path, duration_s: float = DURATION_S) -> dict[str, Any]:
    """The course with kneectl (shipped PRM rules, then the experimental ones) and the OSL
    FSM."""
    return {"kneectl": course_figures(run_terrain(COURSE, out / "course", duration_s)),
            "experimental": course_figures(run_terrain(COURSE, out / "exp-course", duration_s,
                                                       experimental=True)),
            "osl_fsm": course_figures(run_osl_fsm_on(COURSE, out / "fsm-course", duration_s))}


def results(duration_s: float = DURATION_S) -> dict[str, Any]:
    rows = []
    terrains = []
    with tempfile.TemporaryDirectory() as d:
        for name in ROWS:
            s = run_row(name, Path(d) / name, duration_s)
            rows.append(row_figures(name, s))
            if name == "kneectl":
                terrains.append(terrain_figures("level", s))
            if name == "osl-fsm":
                terrains[0].update(fsm_figures(s))
        for kind in TERRAINS[1:]:
            row = terrain_figures(kind, run_terrain(kind, Path(d) / kind, duration_s))
            row.update(fsm_figures(run_osl_fsm_on(kind, Path(d) / f"fsm-{kind}",
                                                  duration_s)))
            terrains.append(row)
        for row in terrains:
            kind = row["terrain"]
            row.update(experimental_figures(kind, run_terrain(
                kind, Path(d) / f"exp-{kind}", duration_s, experimental=True)))
        course = course_results(Path(d), duration_s)
    return {"duration_s": duration_s, "provenance": provenance(), "rows": rows,
            "terrains": terrains, "terrain_config": terrain_config(), "course": course}


def _f(v: Any, nd: int = 2) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.{nd}f}"
    return str(v)


def render(res: dict[str, Any]) -> str:
    p = res["provenance"]
    out = [
        "# kneectl and the OSL FSM on the Open-Source Leg in MuJoCo",
        "",
        "Generated by `make mujoco-doc` (`kneectl.reports.mujoco`, from `docs/mujoco.json`); "
        "do not edit.",
        "",
        f"Each controller drives the prosthetic knee of myo-sim's `myolegs_osl` model for "
        f"{res['duration_s']:g} s: the same model, human side, sensor noise and seed "
        "(`kneectl.devices.osl_mujoco`, `kneectl/data/mujoco.toml`). The human walks a pattern "
        "solved for this model by inverse kinematics (109 steps/min, 0.82 m/s) on position "
        "servos; the pelvis is guided forward, its height pulled to the pattern's with at most "
        "20 % of the body weight. Scored from the end of the start ramp "
        "(2.5 s) on.",
        "",
        "| controller | fell | buckled | pelvis min (m) | strides | safe state (s) | "
        "prosthetic strikes: recall / precision (30 ms) | stance flexion (deg) | swing peak "
        "(deg) | knee RMS vs set point (deg) | peak torque (N·m) | energy / stride (J, Eq. 17) "
        "| compute p50 (µs) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in res["rows"]:
        strikes = (f"{_f(r['strike_recall'])} / {_f(r['strike_precision'])} "
                   f"(of {r['strike_reference']})" if r["strike_reference"] is not None
                   else "n/a")
        out.append(
            f"| {r['controller']} | {_f(r['fell'])} | {_f(r['buckled'])} | "
            f"{_f(r['pelvis_min_height_m'], 3)} | {r['strides']} | {_f(r['safe_state_s'])} | "
            f"{strikes} | {_f(r['stance_flexion_deg'], 1)} | {_f(r['swing_peak_deg'], 1)} | "
            f"{_f(r.get('knee_rms_vs_setpoint_deg'), 2)} | {_f(r['knee_torque_peak_nm'], 1)} | "
            f"{_f(r['knee_energy_per_stride_j'], 1)} | "
            f"{_f(r['compute_us_p50'], 1)} |")
    k = next((r for r in res["rows"] if r["controller"] == "kneectl"), None)
    out += [
        "",
        "What the columns are:",
        "",
        "- **fell**: the pelvis below 0.65 m. **buckled**: the true knee at 40 deg or more "
        "while flexing with a quarter of the body weight or more on the prosthetic foot, or "
        "held there under half of it for 0.05 s (the closed loop's criterion, on the "
        "simulator's knee and ground force).",
        "- **strides**: prosthetic contact onsets (ground force above 20 N after 0.2 s or "
        "more without) minus one, over the whole run. **safe state**: kneectl's supervisor "
        "holding the knee.",
        "- **strikes**: kneectl, the PRM's heel strikes (its batch face over the logged insole "
        "samples); the OSL FSM, its stance onsets (late swing -> early stance); matched one "
        "to one within 30 ms to the contact onsets. The locked knee detects nothing.",
        "- **stance flexion / swing peak**: per stride, the medians of the largest true knee "
        "flexion under a quarter body weight and with the foot off the ground. **energy**: "
        "Popović Eq. 17, sum |M| |dθ| of the applied knee torque, median per stride. "
        "**compute**: the controller's own time per 1 ms period on the machine below "
        "(kneectl: the whole supervised period - a logged frame read, the PRM, TG, regulator "
        "and supervisor, the command written and logged - measured on the run's bit-exact "
        "replay, as the run's own loop time includes MuJoCo's physics; the FSM: its update "
        "and torques). **knee RMS**: "
        "kneectl's measured knee against its own set point while it controls (the FSM has "
        "no set point).",
    ]
    if k is not None and k.get("raw_threshold_recall") is not None:
        out += ["", f"The trivial strike detector on the same run (a plain 20 N threshold on "
                    f"the prosthetic insole's sum, same gap rule): recall "
                    f"{_f(k['raw_threshold_recall'])}, precision "
                    f"{_f(k['raw_threshold_precision'])}."]
    out += ["", _reading(res), *_terrain_section(res), *_course_section(res)]
    out += [
        "",
        f"Provenance: MuJoCo {p['mujoco']}, model sha256 {p['model'][:12]}…, mujoco.toml "
        f"{p['mujoco.toml'][:12]}…, osl_mujoco.py {p['osl_mujoco.py'][:12]}…; {p['machine']}.",
        "",
    ]
    return "\n".join(out)


def _terrain_section(res: dict[str, Any]) -> list[str]:
    """The per-terrain table and what it says, from its own figures."""
    rows = res.get("terrains") or []
    if not rows:
        return []
    c = res["terrain_config"]
    out = [
        "",
        "## On terrain",
        "",
        f"kneectl on each terrain (`kneectl run --device mujoco --terrain KIND`, "
        f"{res['duration_s']:g} s): after {c['run_in_m']:g} m of level walking a ramp of "
        f"{c['ramp_slope_deg']:g} deg over {c['ramp_length_m']:g} m, or {c['steps']} stairs "
        f"of {c['stair_rise_m'] * 100:g} cm rise and {c['stair_tread_m'] * 100:g} cm tread "
        "(step over step), then level again (`kneectl/data/mujoco.toml` [terrain]). The "
        "human side's pattern is solved from the footfalls on it "
        "(`kneectl.devices.osl_mujoco.TerrainPattern`); the simulator's truth says per control "
        "period what the user is doing (`terrain_portion`: standing, level, ramp up / down, "
        "stairs up / down). **agreement**: the PRM's portion family equal to it, on the "
        "frames outside one stride after each change of it; **on the terrain**: the same on "
        "the terrain's own frames; **delay**: strides from the change onto the terrain to "
        "the PRM's first frame of that family (n/a: never); **false**: the PRM's changes to "
        "a family that is not the truth's. Pelvis height above the surface under it. The "
        "OSL FSM (`--controller osl-fsm --terrain KIND`) on the same terrain beside it.",
        "",
        "| terrain | fell | buckled | pelvis min (m) | strides | safe state (s) | on the "
        "terrain (s) | agreement | on the terrain | delay (strides) | false transitions | "
        "OSL FSM: fell / buckled / strides |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lvl = r["terrain"] == "level"
        out.append(
            f"| {r['terrain']} | {_f(r['fell'])} | {_f(r['buckled'])} | "
            f"{_f(r['pelvis_min_height_m'], 3)} | {r['strides']} | {_f(r['safe_state_s'])} | "
            f"{'-' if lvl else _f(r['portion_s'], 1)} | {_f(r['agreement'], 3)} | "
            f"{'-' if lvl else _f(r['agreement_on_portion'], 3)} | "
            f"{'-' if lvl else _f(r['delay_strides'], 2)} | {r['false_transitions']} | "
            f"{_f(r['fsm_fell'])} / {_f(r['fsm_buckled'])} / {r['fsm_strides']} |")
    exp = [r for r in rows if "exp_agreement" in r]
    other = [r for r in rows if r["terrain"] != "level"]
    seen = [r["terrain"] for r in other if r["recognized"]]
    ok = [r["terrain"] for r in other if not r["fell"] and not r["buckled"]]
    out += [
        "",
        "**Reading it.** The PRM's ramp and stairs rules are off (`prm.toml` "
        "`enable_experimental = false`) and the TG has only level walking: "
        + (f"the PRM recognized {', '.join(seen)}" if seen else
           "the PRM recognized none of the terrains (on their own frames its family agreed "
           f"on at most {_f(max(r['agreement_on_portion'] or 0.0 for r in other), 3)})")
        + "; without a fall or a buckle: "
        + (", ".join(ok) if ok else "none") + " (the OSL FSM: "
        + (", ".join(r["terrain"] for r in other if not r["fsm_fell"] and not r["fsm_buckled"])
           or "none") + "). Not yet a validation of anything but the "
        "level row: the terrain's human side, truth and scoring, for the PRM and TG portions "
        "to come (issue 20).",
    ]
    if exp:
        out += [
            "",
            "The same terrains with the PRM's experimental stairs and ramps rules on "
            "(`prm.toml` `enable_experimental = true`, and `knee_angle_input = true`: the knee "
            "encoder fed to the PRM, which the ramps' knee-at-strike events need; both off as "
            "shipped; stairs up reads the thigh's angle, which the leg's thigh IMU gives the "
            "PRM in every run, docs/stairs.md) and the same level-walking TG: what those "
            "rules, designed without data on terrain (docs/prm.md), make of it.",
            "",
            "| terrain | fell | buckled | agreement | on the terrain | delay (strides) | "
            "false transitions |",
            "|---|---|---|---|---|---|---|",
        ]
        for r in exp:
            lvl = r["terrain"] == "level"
            out.append(
                f"| {r['terrain']} | {_f(r['exp_fell'])} | {_f(r['exp_buckled'])} | "
                f"{_f(r['exp_agreement'], 3)} | "
                f"{'-' if lvl else _f(r['exp_agreement_on_portion'], 3)} | "
                f"{'-' if lvl else _f(r['exp_delay_strides'], 2)} | "
                f"{r['exp_false_transitions']} |")
        e_other = [r for r in exp if r["terrain"] != "level"]
        best = max(e_other, key=lambda r: r["exp_agreement_on_portion"] or 0.0)
        out += [
            "",
            "With the experimental rules the PRM "
            + (f"recognized {', '.join(r['terrain'] for r in e_other if r['exp_recognized'])}"
               if any(r["exp_recognized"] for r in e_other) else "recognized none of them")
            + f"; on its own frames at best {best['terrain']} "
            f"({_f(best['exp_agreement_on_portion'], 3)}); false transitions "
            + ", ".join(f"{r['terrain']} {r['exp_false_transitions']}" for r in exp)
            + ". They stay off: a recognizer that names a terrain the user is not on, or a "
            "terrain the TG has no curve for, is not validated by these few runs on one "
            "simulated human.",
        ]
    return out


def _outcome(g: dict[str, Any] | None) -> str:
    """A stretch's outcome cell."""
    if g is None:
        return "-"
    if g["fell"]:
        return "fell"
    if g["buckles"]:
        return f"{g['buckles']} buckle{'s' if g['buckles'] > 1 else ''}"
    return "completed" if g["completed"] else "to the end" if g["completed"] is None \
        else "after a fall"


def _course_bar(k: dict[str, Any]) -> list[str]:
    """The course bar's parts kneectl's run misses, each with what it measured."""
    walk = [g for g in k["segments"] if g["portion"] != "standing"]
    delay = k["max_delay_strides"]
    return [what for what, ok in (
        (f"agreement {_f(k['agreement'], 3)}", (k["agreement"] or 0.0) >= COURSE_AGREEMENT_MIN),
        ("a change never recognized" if delay is None else f"a change after {delay:g} strides",
         delay is not None and delay <= COURSE_DELAY_MAX_STRIDES),
        ("a fall", not k["fell"]),
        (f"buckles on {sum(1 for g in walk if g['buckles'])} of {len(walk)} stretches",
         not k["buckled"])) if not ok]


def _course_section(res: dict[str, Any]) -> list[str]:
    """The course's table per stretch and what it says, from its own figures."""
    c = res.get("course")
    if not c:
        return []
    k, e, f = c["kneectl"], c["experimental"], c["osl_fsm"]
    cfg = res["terrain_config"]
    out = [
        "",
        "## The course",
        "",
        f"`kneectl run --device mujoco --terrain course` ({res['duration_s']:g} s): "
        f"{cfg['run_in_m']:g} m of level, the ramp up, {cfg['course_level_m']:g} m of level, "
        f"the stairs up, a {cfg['landing_m']:g} m landing, the stairs down, "
        f"{cfg['course_level_m']:g} m of level, the ramp down and level again (the ramp and "
        "stairs of the table above; the course's stop, sit-down and stand-up are not built "
        "yet). Per stretch of what the user is doing (the simulator's `terrain_portion`): "
        "**completed**: its end reached with no buckle or fall on it and none before; a "
        "buckle is the criterion above (runs less than 0.2 s apart are one); **to the end**: "
        "the run ended on it. **agreement**: the PRM's family equal to the truth's from one "
        "stride after the stretch's start. kneectl with the shipped PRM rules and with the "
        "experimental ones (as in the table above), and the OSL FSM, on the same course.",
        "",
        "| stretch | time (s) | kneectl | agreement | kneectl, experimental rules | "
        "agreement | OSL FSM |",
        "|---|---|---|---|---|---|---|",
    ]
    ks, es, fs = k["segments"], e["segments"], f["segments"]
    for i, g in enumerate(ks):
        if g["portion"] == "standing":
            continue
        eg = es[i] if i < len(es) else None
        fg = fs[i] if i < len(fs) else None
        out.append(
            f"| {g['portion'].replace('_', ' ')} | {g['t_start_s']:.1f}-{g['t_end_s']:.1f} | "
            f"{_outcome(g)} | {_f(g.get('agreement'), 3)} | {_outcome(eg)} | "
            f"{_f(None if eg is None else eg.get('agreement'), 3)} | {_outcome(fg)} |")

    def done(segs: list[dict[str, Any]]) -> str:
        walk = [g for g in segs if g["portion"] != "standing"]
        return f"{sum(1 for g in walk if g['completed'] is not False)} of {len(walk)}"

    miss = _course_bar(k)
    out += [
        "",
        f"**Reading it.** Without a buckle or fall (completed, or on it at the end) kneectl "
        f"walks {done(ks)} stretches, with the experimental PRM rules {done(es)}, the OSL FSM "
        f"{done(fs)}. Over the whole course kneectl's PRM agrees on "
        f"{_f(k['agreement'], 3)} of the frames (experimental rules {_f(e['agreement'], 3)}), "
        f"{k['false_transitions']} false transitions ({e['false_transitions']}). Issue 20's "
        f"course bar (agreement >= {COURSE_AGREEMENT_MIN:g}, every change recognized within "
        f"{COURSE_DELAY_MAX_STRIDES:g} strides, no fall, no buckle): "
        + ("met." if not miss else "not met (" + ", ".join(miss) + ")."),
    ]
    return out


def _reading(res: dict[str, Any]) -> str:
    """What the table says, from its own figures."""
    rows = {r["controller"]: r for r in res["rows"]}
    k, f, lk = rows.get("kneectl"), rows.get("osl-fsm"), rows.get("locked-knee")
    if k is None:
        return ""
    unmet = [name for name, ok in (
        ("no fall", not k["fell"]), ("no buckle", not k["buckled"]),
        (">= 15 strides", k["strides"] >= 15),
        (">= 0.99 recall and precision within 30 ms",
         (k["strike_recall"] or 0) >= 0.99 and (k["strike_precision"] or 0) >= 0.99),
        ("<= 2 deg RMS", (k.get("knee_rms_vs_setpoint_deg") or 99) <= 2.0)) if not ok]
    text = [f"**Reading it.** kneectl: {'no fall' if not k['fell'] else 'a fall'}, "
            f"{'no buckle' if not k['buckled'] else 'a buckle'}, {k['strides']} strides, "
            f"{_f(k['safe_state_s'])} s of {res['duration_s']:g} in the safe state, the PRM's "
            f"prosthetic heel strikes {_f(k['strike_recall'])} / {_f(k['strike_precision'])} "
            f"against the simulator's contacts, the knee {_f(k.get('knee_rms_vs_setpoint_deg'))}"
            " deg RMS from its set point: "
            + ("issue 19's bars (no fall or buckle, >= 15 strides, >= 0.99 recall and "
               "precision, <= 2 deg) are met." if not unmet else
               "issue 19's bars are met but for " + ", ".join(unmet) + ".")]
    raw_p = k.get("raw_threshold_precision")
    if k.get("raw_threshold_recall") is not None:
        text.append(f" The plain 20 N threshold on the same insole scores "
                    f"{_f(k['raw_threshold_recall'])} / {_f(raw_p)} (it shares the "
                    "reference's 0.2 s gap rule, which a foot touching the floor mid-swing "
                    "does not pass" + ("; the PRM reports such a touch as a strike)."
                                       if (k["strike_precision"] or 0) < (raw_p or 0)
                                       else ")."))
    if k.get("replay_identical") is not None:
        text.append(" Replayed from its log (kneectl replay), every decision of the run is "
                    + ("reproduced bit for bit." if k["replay_identical"]
                       else "not reproduced: the replay differs."))
    if f is not None:
        text.append(f" The OSL FSM: {'a buckle' if f['buckled'] else 'no buckle'}, "
                    f"{f['strides']} strides.")
    if lk is not None:
        text.append(f" A knee locked straight: {lk['strides']} strides, pelvis down to "
                    f"{_f(lk['pelvis_min_height_m'], 3)} m (what the human side does with a "
                    "knee that never flexes).")
    return "".join(text)


def main() -> None:
    res = results()
    Path("docs/mujoco.json").write_text(json.dumps(res, indent=1) + "\n", encoding="utf-8")
    Path("docs/mujoco.md").write_text(render(res), encoding="utf-8")


if __name__ == "__main__":
    main()
