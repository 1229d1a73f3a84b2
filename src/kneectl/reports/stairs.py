"""docs/stairs.md: stairs up from the prosthetic thigh's angle at its contact (issue 20), from code.

The experimental stairs-up rules (``portions.toml``: CTW -> BGU -> CGU -> EGU -> CTW) read
THIGH_FLEXED_CONTACT: the ``thigh_angle`` channel (the prosthetic thigh's sagittal angle from
vertical, a thigh IMU's pitch) at the prosthetic foot's landing: its largest value over
``stair_thigh_window_s`` (0.25 s) after a prosthetic heel strike, at least ``stair_thigh_rad``
(prm.toml, 0.70 rad = 40.1 deg); THIGH_LOW_CONTACT, that window over without it, ends the
stairs. The knee at the strike, which the
rules read before, is the controller's own output on a prosthesis; the thigh is the user's.

Evidence, each beside the bar fixed before it was measured:

* **normative** (the design data; Bovi et al. 2011, ``../shared/data/bovi2011-multitask-normative``,
  internal use, not shipped): the thigh at the foot strike, mean and SD of 20 young and 20 adult
  subjects per task; bar: the threshold at least 3 SD above the mean of every level-walking
  task and at least 3 SD below the step-ascending mean, in both groups;
* **gait-lab level walks** (not used to design the rule): the biomechZoo straight and turning
  trials and c3d.org's gait-pig (``kneectl recognize`` on the C3D, the thigh from the
  Plug-in-Gait femur segment, ``sensing.c3d.thigh_angle_channels``), each side taken as the
  prosthetic one, the experimental rules on: the thigh at each of the PRM's prosthetic strikes
  (the rule's value), and the frames the PRM spends in the stairs-up family; bar: no strike at
  or above the threshold, no frame in BGU/CGU/EGU. Baseline: the plain threshold on the thigh
  angle at any frame (no strike);
* **simulated stairs**: the MuJoCo leg on stairs up of four rise/tread pairs and on the other
  terrains, the experimental rules on (:func:`simulated`, minutes); bar: the stairs-up family
  within 2 strides of the change onto the stairs on every stairs run, none on the others.

``python -m kneectl.reports.stairs [DATA [OUT]]`` writes docs/stairs.json and docs/stairs.md
(the runs' logs under OUT); ``make stairs-doc`` runs it; tests/test_stairs.py checks the
normative and gait-lab figures against a fresh run and the page against its JSON.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from kneectl.datasets.normative import bovi_thigh_at_strike
from kneectl.recognition.config import load_prm_config
from kneectl.recognition.portion import Portion
from kneectl.recognition.prm import recognize_batch
from kneectl.recognition.prm.batch import _thigh_max_since_strike
from kneectl.reports._docfile import write_doc
from kneectl.runtime.recognition import run_recognition
from kneectl.sensing.side import SIDES

BOVI = "bovi2011-multitask-normative/bovi2011_mmc3.xls"
TRIALS = (("biomechzoo-turning-gait", "Straight_*.c3d"), ("biomechzoo-turning-gait", "Turn_*.c3d"),
          ("c3d-org-gait-samples", "gait-pig.c3d"))
LEVEL_TASKS = ("Natural", "XS", "S", "M", "L", "Toe", "Heel")
BAR_SD = 3.0
BAR_DELAY_STRIDES = 2.0
STAIRS_UP = (Portion.BGU, Portion.CGU, Portion.EGU)


def normative(data: Path, threshold_deg: float) -> list[dict[str, Any]]:
    rows = []
    for group, task, mean, sd in bovi_thigh_at_strike(data / BOVI):
        margin = (threshold_deg - mean) / sd if task != "Ascending" else (mean - threshold_deg) / sd
        rows.append({"group": group, "task": task, "mean_deg": round(mean, 2),
                     "sd_deg": round(sd, 2), "margin_sd": round(margin, 2),
                     "in_bar": task in LEVEL_TASKS or task == "Ascending"})
    return rows


def gait_lab(data: Path) -> list[dict[str, Any]]:
    base = load_prm_config()
    rows = []
    for folder, pattern in TRIALS:
        for path in sorted((data / folder).glob(pattern)):
            run = run_recognition(path)  # read, calibrated once; each side's PRM below
            lp = run.pressures
            fs = run.recording.sampling_rate_hz
            for side in SIDES:
                th = run.recording.channels.get(f"{side.prefix}_thigh_angle")
                if th is None:
                    continue
                cfg = base.model_copy(update={"prosthetic_side": str(side),
                                              "enable_experimental": True})
                res, _ = recognize_batch(cfg, run.calibration, fs, lp.raw, lp.available,
                                         {**lp.aux, "thigh_angle": th})
                strikes = np.flatnonzero(res.heel_strike[:, side.pair_index])
                w = int(round(cfg.portion.stair_thigh_window_s * fs))
                held = _thigh_max_since_strike(th, strikes, w)
                # the rule's value once each strike's window is over (or the next strike came)
                end = np.minimum(strikes + w, np.r_[strikes[1:] - 1, th.size - 1])
                at = np.degrees(held[end])
                rows.append({
                    "trial": path.name, "side": str(side), "strikes": int(at.size),
                    "thigh_at_strike_min_deg": None if not at.size else round(float(at.min()), 1),
                    "thigh_at_strike_max_deg": None if not at.size else round(float(at.max()), 1),
                    "strikes_at_threshold": int((at >= math.degrees(cfg.portion.stair_thigh_rad)
                                                 ).sum()),
                    "stairs_up_frames": int(np.isin(res.portion, STAIRS_UP).sum()),
                    "frames": int(res.portion.size),
                    "threshold_frames": int((th >= cfg.portion.stair_thigh_rad).sum()),
                    "thigh_max_deg": round(float(np.degrees(th.max())), 1)})
    return rows


SIM_STAIRS = ((0.17, 0.29, "design"), (0.15, 0.30, "design"), (0.18, 0.28, "held out"),
              (0.16, 0.31, "held out"))
"""Stair rise and tread (m) of the simulated stairs-up runs: the packaged ones and one more
looked at while the rule's window was chosen ("design"), two others only to check it."""
SIM_OTHERS = ("level", "ramp-up", "ramp-down", "stairs-down")


def _sim_run(kind: str, rise_m: float, tread_m: float, out: Path) -> dict[str, Any]:
    """One 30 s MuJoCo run with the experimental rules (as docs/mujoco.md's table of them) on
    ``kind`` with stairs of ``rise_m``/``tread_m``: the stairs-up family's frames and delay."""
    from kneectl.devices.osl_mujoco import load_mujoco_config
    from kneectl.evaluation.closed_loop import run_closed_loop
    from kneectl.runtime.log import read_log

    c = load_mujoco_config()
    stairs = c.model_copy(update={"terrain": c.terrain.model_copy(
        update={"stair_rise_m": rise_m, "stair_tread_m": tread_m})})
    prm = load_prm_config().model_copy(update={"enable_experimental": True,
                                               "knee_angle_input": True})
    _r, summary = run_closed_loop(None, None, None, device="mujoco", duration_s=30.0,
                                  out=out, terrain=kind, prm=prm, mujoco_config=stairs)
    portion = np.asarray(read_log(out).column("portion").to_pylist())
    fam = np.isin(portion, [p.name for p in STAIRS_UP])
    tp = summary["terrain_portions"]
    tr = [t for t in tp["transitions"] if t["to"] == "stairs_up"]
    return {"terrain": kind, "rise_m": rise_m, "tread_m": tread_m,
            "stairs_up_frames": int(fam.sum()), "frames": int(fam.size),
            "delay_strides": tr[0]["delay_strides"] if tr else None,
            "on_stairs": tp["by_portion"].get("stairs_up"),
            "buckled": bool(summary["body"]["buckled"])}


def simulated(out: Path) -> dict[str, Any]:
    """The stairs-up runs (:data:`SIM_STAIRS`) and the other terrains (packaged stairs)."""
    stairs = [{**_sim_run("stairs-up", r, t, out / f"stairs-{r}-{t}"), "set": role}
              for r, t, role in SIM_STAIRS]
    others = [_sim_run(k, 0.17, 0.29, out / k) for k in SIM_OTHERS]
    return {"stairs_up": stairs, "others": others}


def results(data: Path, sim: dict[str, Any] | None) -> dict[str, Any]:
    """The figures (``sim``: :func:`simulated`'s, which takes minutes; the sync test passes the
    committed ones)."""
    thr = load_prm_config().portion.stair_thigh_rad
    thr_deg = math.degrees(thr)
    norm = normative(data, thr_deg)
    lab = gait_lab(data)
    bars = {
        "normative": all(r["margin_sd"] >= BAR_SD for r in norm if r["in_bar"]),
        "gait_lab": all(r["strikes_at_threshold"] == 0 and r["stairs_up_frames"] == 0
                        for r in lab),
        "simulated": (sim is not None
                      and all(r["delay_strides"] is not None
                              and r["delay_strides"] <= BAR_DELAY_STRIDES
                              for r in sim["stairs_up"])
                      and all(r["stairs_up_frames"] == 0 for r in sim["others"])),
    }
    return {"threshold_rad": thr, "threshold_deg": round(thr_deg, 2),
            "window_s": load_prm_config().portion.stair_thigh_window_s, "normative": norm,
            "gait_lab": lab, "simulated": sim, "bars": bars}


def _f(x: float | None, nd: int = 1) -> str:
    return "n/a" if x is None else f"{x:.{nd}f}"


def render(res: dict[str, Any]) -> str:
    thr = res["threshold_deg"]
    out = [
        "# Stairs up from the thigh at the prosthetic foot's contact (issue 20)", "",
        "Generated by `make stairs-doc` (`kneectl.reports.stairs`, from `docs/stairs.json`); do "
        "not edit.", "",
        "The experimental stairs-up rules (`portions.toml`: CTW -> BGU -> CGU -> EGU -> CTW) read "
        "THIGH_FLEXED_CONTACT: the prosthetic thigh's angle from vertical (`thigh_angle`, a thigh "
        "IMU's pitch) at the prosthetic foot's landing: its largest value over "
        f"{res['window_s']:g} s after a prosthetic heel strike (`stair_thigh_window_s`), at "
        f"least {res['threshold_rad']:.2f} rad ({thr:.1f} deg, `prm.toml` `stair_thigh_rad`); "
        "THIGH_LOW_CONTACT (the window over without it) ends the stairs. They read the knee "
        "at the strike before; on a prosthesis that is the controller's own output, the "
        "thigh is the user's. "
        "The threshold was chosen on the normative data below; the bars were fixed before the "
        "other two were measured.", "",
        "## Normative (design data)", "",
        "Bovi et al. 2011 (Gait & Posture 33: 6-13; 20 young and 20 adult subjects; internal "
        "use, not shipped): the thigh segment's angle at the foot strike (0 % of the cycle), "
        "mean and SD, and the threshold's distance from the mean in SDs (below it for the "
        "level tasks, above it for step ascending). Bar: at least "
        f"{BAR_SD:g} SD for every level task and for step ascending, both groups.", "",
        "| task | young: mean ± SD (deg) | margin (SD) | adult: mean ± SD (deg) | margin (SD) |",
        "|---|---|---|---|---|"]
    by = {(r["group"], r["task"]): r for r in res["normative"]}
    for task in [r["task"] for r in res["normative"] if r["group"] == "young"]:
        y, a = by[("young", task)], by[("adult", task)]
        note = "" if y["in_bar"] else " (not in the bar)"
        out.append(f"| {task}{note} | {y['mean_deg']:.1f} ± {y['sd_deg']:.1f} | "
                   f"{y['margin_sd']:.1f} | {a['mean_deg']:.1f} ± {a['sd_deg']:.1f} | "
                   f"{a['margin_sd']:.1f} |")
    worst = min((r for r in res["normative"] if r["in_bar"]), key=lambda r: r["margin_sd"])
    out += ["", f"Smallest margin: {worst['margin_sd']:.1f} SD ({worst['group']}, "
            f"{worst['task']}). Bar {'met' if res['bars']['normative'] else 'not met'}. Step "
            "descending's thigh at the strike lies among the level tasks' (the thigh does not "
            "tell stairs down).", "",
            "## Gait-lab level walks (not used to design the rule)", "",
            "`kneectl recognize` on each trial with the experimental rules on, each side as "
            "the prosthetic one; the thigh from the Plug-in-Gait femur segment (its long axis "
            "from vertical, which does not depend on the walking direction). **strikes**: the "
            "PRM's heel strikes of that foot, and the rule's thigh value at each (the largest "
            "over the window after it); **at threshold**: those at or above it; **stairs-up "
            "frames**: the PRM in BGU, CGU or EGU. Baseline: the plain threshold on the thigh "
            "at every frame (no strike), frames at or above it.", "",
            "| trial | side | strikes | thigh at strikes (deg) | at threshold | stairs-up frames "
            "| baseline: frames >= threshold (max thigh, deg) |",
            "|---|---|---|---|---|---|---|"]
    for r in res["gait_lab"]:
        out.append(f"| {r['trial']} | {r['side']} | {r['strikes']} | "
                   f"{_f(r['thigh_at_strike_min_deg'])}-{_f(r['thigh_at_strike_max_deg'])} | "
                   f"{r['strikes_at_threshold']} | {r['stairs_up_frames']} of {r['frames']} | "
                   f"{r['threshold_frames']} ({r['thigh_max_deg']:.1f}) |")
    lab = res["gait_lab"]
    hi = max((r["thigh_at_strike_max_deg"] for r in lab if r["strikes"]), default=None)
    n = sum(r["strikes"] for r in lab)
    fp_base = sum(r["threshold_frames"] > 0 for r in lab)
    out += ["", f"{n} strikes on {len(lab)} trial sides; the highest thigh at a strike "
            f"{_f(hi)} deg ({thr:.1f} deg needed). Bar "
            f"{'met' if res['bars']['gait_lab'] else 'not met'}. The plain threshold on every "
            f"frame reaches it on {fp_base} of {len(lab)} trial sides. A first reading of the "
            "thigh (the model's hip flexion less its pelvic tilt) put 8 strikes of the turning "
            "trials above the threshold: after a 90 deg turn the model's pelvic angles mix tilt "
            "and obliquity. The femur segment replaced it; the threshold was not changed.", "",
            "## Simulated stairs", ""]
    sim = res["simulated"]
    if sim is None:
        out.append("Not run.")
    else:
        out += ["The MuJoCo leg (docs/mujoco.md) with the experimental rules on (as that "
                "page's table of them; all of them: stairs down and ramps too), 30 s each, its "
                "thigh IMU's angle fed to the PRM: stairs up of several rise and tread (the "
                "packaged 0.17/0.29 m and 0.15/0.30 were looked at while the window after the "
                "strike was chosen; the other two only here), and the other terrains. "
                "**delay**: strides from the change onto the stairs to the PRM's first "
                "stairs-up frame; **on the stairs**: the PRM's family equal to the truth's on "
                "the stairs' frames; **stairs-up frames**: the PRM in BGU, CGU or EGU. Bar: "
                f"delay <= {BAR_DELAY_STRIDES:g} strides on every stairs-up run, no stairs-up "
                "frame on the other terrains.", "",
                "| terrain | rise / tread (m) | set | delay (strides) | on the stairs | "
                "stairs-up frames | buckled |", "|---|---|---|---|---|---|---|"]
        for r in sim["stairs_up"] + sim["others"]:
            stairs = r["terrain"] == "stairs-up"
            out.append(f"| {r['terrain']} | {r['rise_m']:.2f} / {r['tread_m']:.2f} | "
                       f"{r.get('set', '-')} | "
                       f"{_f(r['delay_strides'], 2) if stairs else '-'} | "
                       f"{_f(r['on_stairs'], 3) if stairs else '-'} | "
                       f"{r['stairs_up_frames']} of {r['frames']} | "
                       f"{'yes' if r['buckled'] else 'no'} |")
        bad = [r["terrain"] for r in sim["others"] if r["stairs_up_frames"]]
        out += ["", f"Bar {'met' if res['bars']['simulated'] else 'not met'}"
                + (f": stairs up named on {', '.join(bad)}" if bad else "") + ". Likely "
                "why: the simulated human lifts its thigh higher in swing than the normative "
                "walkers, and with the level-walking knee the prosthetic foot meets a slope "
                "or a riser early; the thigh's largest angle in the window after such a strike "
                "is then late swing's, not the landing's. The rule took the thigh at the heel "
                "strike alone first: on the packaged stairs its strikes came before the foot's "
                "landing (the heel meeting the riser) with the thigh still rising, and it "
                "named the stairs late; the window replaced it (docs/prm.md)."]
    ok = all(res["bars"].values())
    out += ["", "## Reading it", "",
            ("All three bars are met." if ok else
             "Not all bars are met: the stairs-up rules stay experimental (off as shipped, "
             "`enable_experimental`).") + " The TG has no stairs-up table yet (CGU plays the "
            "level-walking entries) and the safety supervisor's stance envelope is level "
            "walking's, so even a recognized stair is walked with a level-walking knee "
            "(issue 20).", ""]
    return "\n".join(out)


def write(data: Path, docs: Path, out: Path) -> dict[str, Any]:
    return write_doc(docs, "stairs", results(data, simulated(out)), render)


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    data = Path(args[0]) if args else Path("../shared/data")
    out = Path(args[1]) if len(args) > 1 else Path("out/stairs-doc")
    res = write(data, Path("docs"), out)
    print("bars: " + ", ".join(f"{k} {'met' if v else 'not met'}"
                               for k, v in res["bars"].items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
