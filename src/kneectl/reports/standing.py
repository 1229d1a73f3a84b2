"""docs/standing.md: the PRM on people standing still (issue 20, item 1), generated from code.

The 12 BMClab PDS quiet-standing trials (``../shared/data/bmclab-pds-standing``, CC BY 4.0;
dos Santos et al. 2017: one 70-year-old man, 60 s each, eyes open/closed on a rigid floor or
foam) read by :func:`kneectl.sensing.sources.read_pds` and recognized by the batch PRM as
``kneectl recognize`` does. Per trial: the share of frames the PRM calls standing (STA), the
heel strikes it reports, and whether it reports a cadence, for

* ``kneectl``: the shipped reading (layout ``pds_plates``: zero values 0 N, the plates'
  own; weight value from the quiet stance, FIG. 17) and the strike rule of ``prm.toml``
  ``swing_max_share`` (a heel rise is a strike only if its foot unloaded since its toe-off);
* ``reversed AP``: the same with the plates' antero-posterior axis read the other way (the
  dataset does not say which way +X points, and the heel/MP split depends on it);
* ``no strike rule``: ``swing_max_share = 1`` (what the rule contributes);
* ``zero from recording``: the baseline a new user met before: the zero values estimated from
  the recording (each sensor's 1st percentile, FIG. 16), as for insoles with walking in them.

Bars (issue 20, fixed before measuring): every trial runs, >= 99 % STA, <= 1 heel strike per
minute, no cadence.

``python -m kneectl.reports.standing [DATA]`` writes docs/standing.json and docs/standing.md;
``make standing-doc`` runs it; tests/test_standing.py checks both against a fresh run.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np

from kneectl.errors import KneectlError
from kneectl.recognition.config import PRMConfig, load_prm_config
from kneectl.recognition.portion import Portion
from kneectl.recognition.prm import recognize_batch
from kneectl.reports._docfile import write_doc
from kneectl.runtime.recognition import layout_calibration
from kneectl.sensing.calibration import hold_implausible
from kneectl.sensing.layouts import LocalizedPressures, resolve_layout
from kneectl.sensing.sources import read_pds

FOLDER = "bmclab-pds-standing"
VARIANTS = ("kneectl", "reversed AP", "no strike rule", "zero from recording")
BAR_STA = 0.99
BAR_STRIKES_PER_MIN = 1.0


def trial_row(path: Path, variant: str, config: PRMConfig | None = None) -> dict[str, Any]:
    """One trial under one variant: STA share, heel strikes, cadence (or the refusal)."""
    cfg = config or load_prm_config()
    if variant == "no strike rule":
        cfg = cfg.model_copy(update={"gait_events": cfg.gait_events.model_copy(
            update={"swing_max_share": 1.0})})
    rec = read_pds(path, "hold", -1.0 if variant == "reversed AP" else 1.0)
    _, lay = resolve_layout(rec)
    if variant == "zero from recording":
        lay = lay.model_copy(update={"zero": "recording"})
    lp = LocalizedPressures(rec, lay)
    lp.raw = hold_implausible(lp.raw, lp.available)[0]
    row: dict[str, Any] = {"trial": path.name.removesuffix("grf.txt"), "variant": variant}
    try:
        # the calibration kneectl recognize makes for the layout
        cfg, cal = layout_calibration(rec, lay, lp, cfg)
    except KneectlError as exc:
        return row | {"refused": str(exc).split(": ", 1)[-1][:90], "sta_share": None,
                      "heel_strikes": None, "cadence": None}
    res, _ = recognize_batch(cfg, cal, rec.sampling_rate_hz, lp.raw, lp.available, lp.aux)
    minutes = (float(rec.t[-1]) - float(rec.t[0]) + 1.0 / rec.sampling_rate_hz) / 60.0
    cad = res.cadence_steps_per_min
    strikes = int(np.asarray(res.heel_strike).sum())
    feet = np.clip(lp.raw[:, 0] + lp.raw[:, 1], 0, None), np.clip(lp.raw[:, 2] + lp.raw[:, 3],
                                                                   0, None)
    total = np.maximum(feet[0] + feet[1], 1e-9)
    return row | {"refused": None,
                  "toe_offs": int(np.asarray(res.toe_off).sum()),
                  "min_foot_share": round(float(min((feet[0] / total).min(),
                                                    (feet[1] / total).min())), 3),
                  "sta_share": round(float(np.mean(res.portion == int(Portion.STA))), 4),
                  "heel_strikes": strikes,
                  "strikes_per_min": round(strikes / minutes, 2),
                  "cadence": (round(float(np.nanmax(cad)), 1) if np.isfinite(cad).any()
                              else None)}


def passes(row: dict[str, Any]) -> bool:
    return (row["refused"] is None and row["sta_share"] >= BAR_STA
            and row["strikes_per_min"] <= BAR_STRIKES_PER_MIN and row["cadence"] is None)


def results(data: Path) -> dict[str, Any]:
    folder = data / FOLDER
    trials = sorted(folder.glob("PDS*grf.txt"))
    if not trials:
        raise FileNotFoundError(f"{folder}: no PDS*grf.txt trials")
    cfg = load_prm_config()
    rows = [trial_row(p, v, cfg) for v in VARIANTS for p in trials]
    return {"source": f"../shared/data/{FOLDER}", "bars": {
        "sta_share_min": BAR_STA, "strikes_per_min_max": BAR_STRIKES_PER_MIN,
        "cadence": "none"}, "rows": rows}


def _cell(r: dict[str, Any]) -> str:
    if r["refused"] is not None:
        return "refused"
    cad = "" if r["cadence"] is None else f", cadence {r['cadence']:g}"
    return f"{100 * r['sta_share']:.1f} % / {r['heel_strikes']}{cad}"


def render(res: dict[str, Any]) -> str:
    rows = res["rows"]
    trials = sorted({r["trial"] for r in rows})
    by = {(r["trial"], r["variant"]): r for r in rows}
    out = ["# The PRM on people standing still", "",
           "Generated by `make standing-doc` (`kneectl.reports.standing`, from "
           "`docs/standing.json`); do not edit.", "",
           "The 12 BMClab PDS quiet-standing trials (dos Santos et al. 2017, CC BY 4.0: one "
           "70-year-old man, 60 s each; O/C eyes open/closed, R/F rigid floor/foam), read by "
           "`kneectl recognize` (format `pds`: each foot's plate force split heel/MP by its "
           "centre of pressure, `sensing/sources.py`). Each cell: the share of frames read as "
           "standing (STA) / the heel strikes reported, and a cadence where one is reported.",
           "", "| trial | " + " | ".join(VARIANTS) + " |",
           "|---|" + "---|" * len(VARIANTS)]
    for t in trials:
        out.append(f"| {t} | " + " | ".join(_cell(by[(t, v)]) for v in VARIANTS) + " |")
    out.append("")
    for v in VARIANTS:
        vr = [r for r in rows if r["variant"] == v]
        ok = sum(passes(r) for r in vr)
        ran = [r for r in vr if r["refused"] is None]
        worst = min(ran, key=lambda r: (r["sta_share"], -r["heel_strikes"])) if ran else None
        w = (f"; worst {worst['trial']} ({_cell(worst)})" if worst is not None else "")
        out.append(f"- **{v}**: {ok} of {len(vr)} trials meet the bars "
                   f"(>= {100 * BAR_STA:g} % STA, <= {BAR_STRIKES_PER_MIN:g} heel strike per "
                   f"minute, no cadence); {len(vr) - len(ran)} refused{w}.")
    mine = [r for r in rows if r["variant"] == "kneectl" and r["refused"] is None]
    min_share = min(r["min_foot_share"] for r in mine)
    max_to = max(r["toe_offs"] for r in mine)
    out += ["",
            "**kneectl** is the shipped reading: the plates' zero (0 N, a force plate is zeroed "
            "before the trial; an insole user gives `kneectl recognize --calibration FILE`, the "
            "zero values saved by `kneectl calibrate`), the weight value from the quiet stance "
            "(FIG. 17), and the strike rule of prm.toml `swing_max_share = 0.25`: a heel rise is "
            "a strike only if its foot carried at most a quarter of the two feet's load at some "
            f"frame since its toe-off. In these trials no foot ever carries less than "
            f"{min_share:.2f} of the load (a swinging foot carries none). **reversed AP** reads "
            "the plates' antero-posterior axis the other "
            "way (the dataset does not say which way it points). **zero from recording** is "
            "what a user met before: the zero values estimated from the recording, which for "
            "a person standing throughout are the standing load itself.",
            "",
            f"What is left: the foot-fall detector still reports toe-offs at large weight "
            f"shifts (up to {max_to} in a trial; events.csv), although no strike or cadence "
            "follows; the sit/stand portions and walking starts from standing on real data are "
            "not checked here (issue 20 items 2-5)."]
    return "\n".join(out) + "\n"


def write(data: Path, docs: Path) -> dict[str, Any]:
    return write_doc(docs, "standing", results(data), render)


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    data = Path(args[0]) if args else Path("../shared/data")
    res = write(data, Path("docs"))
    for v in VARIANTS:
        vr = [r for r in res["rows"] if r["variant"] == v]
        print(f"{v}: {sum(passes(r) for r in vr)} of {len(vr)} meet the bars")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
