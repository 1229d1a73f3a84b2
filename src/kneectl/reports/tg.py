"""The TG section of docs/validation.md, rendered from :func:`kneectl.evaluation.tg.tg_results`
(no number typed in)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from kneectl.datasets.normative import SCHWARTZ_LEG_LENGTH_M
from kneectl.evaluation.tg import (
    ANGLE_TARGET_DEG,
    GAITLAB,
    METHODS,
    MODELLED_METHODS,
    MOMENT_TARGET,
    PAIRED_ALPHA,
    POOL_TABLE,
    SHIPPED_SOURCES,
    SIGN_FLIP_ENUMERATE_MAX,
    STANCE_WINDOW,
    SWING_PEAK_FLOOR_DEG,
    SWING_TIMING_BAR_MS,
    SWING_WINDOW,
    TABLE_CHOICES,
    TRAJ_BOVI,
    TRAJ_METHODS,
    TRAJ_TABLE_CLOCK,
    TRAJ_TG,
    UNSEEN_ANGLE_AIM_DEG,
    UNSEEN_ANGLE_TARGET_DEG,
    USER_FLOOR,
    USER_TIMED,
    USER_TIMING_FS_HZ,
    TGResults,
    landmark_summary,
    method_scores,
    paired_comparison,
    paired_methods,
    per_subject_differences,
    protocol_summary,
    sign_flip_p,
    tg_results,
    user_timing_bar,
)
from kneectl.trajectory.table import flag_names


def _f(x: float, spec: str) -> str:
    return "-" if not np.isfinite(x) else format(x, spec)


def _beats(per: dict[str, tuple[float, float]], tol: float) -> str:
    """'yes' when the TG's mean is below both baselines' by more than ``tol`` (half the
    printed precision), 'tie' when equal within it, else 'no'."""
    tg = per["TG"][0]
    if not np.isfinite(tg):
        return "-"
    others = [per[m][0] for m in METHODS[1:]]
    if all(tg < o - tol for o in others):
        return "yes"
    return "tie" if all(tg <= o + tol for o in others) else "**no**"


def _landmark_lines(res: TGResults) -> list[str]:
    """The gait-cycle landmarks table: what a knee that swings late and short gets wrong."""
    marks = landmark_summary(res.folds)
    lines = ["", "Gait-cycle landmarks, per protocol: the mean absolute error (and the mean "
             "signed error, prediction minus curve) of the swing peak's height and time and of "
             "the stance-flexion peak's height. The swing peak is the largest flexion in "
             f"{SWING_WINDOW[0] * 100:.0f}-{SWING_WINDOW[1] * 100:.0f} % of the cycle, the "
             f"stance-flexion peak the largest in {STANCE_WINDOW[0] * 100:.0f}-"
             f"{STANCE_WINDOW[1] * 100:.0f} %; a stride lasts 120 / cadence s. Bar (fixed "
             f"before measuring): on the gait-lab leave-one-subject-out protocol the TG's mean "
             f"swing-peak timing error <= {SWING_TIMING_BAR_MS:g} ms.", "",
             "| protocol | curves | swing peak (deg): TG / mean curve / nearest curve | "
             "swing peak time (ms): TG / mean curve / nearest curve | stance-flexion peak "
             "(deg): TG / mean curve / nearest curve |", "|---|---|---|---|---|"]
    for proto, per in marks.items():
        n = int(per["TG"]["swing_peak_ms|n"])
        if not n:
            continue
        cells = []
        for lm, spec in (("swing_peak_deg", ".1f"), ("swing_peak_ms", ".0f"),
                         ("stance_peak_deg", ".1f")):
            cells.append(" / ".join(f"{_f(per[m][f'{lm}|abs'], spec)} "
                                    f"({_f(per[m][f'{lm}|bias'], '+' + spec)})"
                                    for m in METHODS))
        lines.append(f"| {proto} | {n} | " + " | ".join(cells) + " |")
    if GAITLAB in marks:
        t = marks[GAITLAB]["TG"]["swing_peak_ms|abs"]
        lines += ["", f"- gait-lab leave-one-subject-out: the TG's mean swing-peak timing error "
                  f"{_f(t, '.0f')} ms against the bar of {SWING_TIMING_BAR_MS:g} ms: "
                  + ("met" if np.isfinite(t) and t <= SWING_TIMING_BAR_MS else "**not met**")]
    return lines


def _user_timing_lines(res: TGResults) -> list[str]:
    """Issue 24: the user-timed TG beside the shipped TG and the baselines (gait-lab LOSO)."""
    from kneectl.trajectory.config import load_tg_config

    scores = method_scores(res.folds)
    if not any(sc.method == USER_TIMED for sc in scores):
        return []
    tm = load_tg_config().timing  # the evaluation's timing settings (besides the mode)
    gaitlab = [f for f in res.folds if f.protocol == GAITLAB]
    turn = sum(1 for f in gaitlab if f.label.startswith("Turn_"))
    pool = (f"{len(gaitlab)} curves of {len({f.subject for f in gaitlab})} subjects, "
            f"{turn} of them from the biomechZoo Turn trials (their approach, turning and exit "
            "strides, scored as level walking)")
    lines = ["", "### Timing from the user (issue 24), gait-lab leave-one-subject-out", "",
             f"'{USER_TIMED}': the same fold's table with `[timing] mode = \"user_split\"` "
             "(no swing floor): the streaming TG run over each held-out knee's "
             "strides in time order at "
             f"{USER_TIMING_FS_HZ:g} Hz, fed a heel strike at each stride's start, the file's "
             "toe-off and the cadence. The table's stance is played over the stance share "
             "learned from that knee's earlier strides (its first stride on the table's "
             "clock), its swing over the time left of the stride after the measured toe-off "
             "(piecewise-linear landmark registration, Helwig et al. 2011); the table's toe-off "
             "is the training cycles' mean toe-off fraction. "
             f"'{USER_FLOOR}', the shipped TG's timing (the packaged `tg.toml`): the same "
             f"with `swing_peak_min_deg = {SWING_PEAK_FLOOR_DEG:g}` "
             f"(level walking from {tm.swing_floor_min_cadence_steps_per_min:g} steps/min on: "
             "where the table's swing peak at the cadence is lower, the swing above the toe-off "
             "angle is scaled up to it, the scale moving by at most "
             f"{tm.max_swing_gain_change_per_stride:g} per stride from 1). 'TG' (the same "
             "table on its own clock, `mode = \"table\"`, as in the tables above) and the "
             "baselines are placed by the cycle fraction between the file's own foot "
             "strikes (they know where the stride ends; the streamed TG knows only the "
             f"cadence). The pool: {pool}. Per curve "
             "RMSE^2 = offset^2 + shape^2 (offset: |mean error|; shape: the RMSE left once it "
             "is removed); landmarks as above (mean absolute error); worst subject: the one "
             "whose curves' mean RMSE is the largest. Bar (issue 24, fixed before measuring): "
             "RMSE below the mean curve's with the paired test's p < "
             f"{PAIRED_ALPHA:g}, and mean swing-peak timing error <= {SWING_TIMING_BAR_MS:g} "
             "ms.", "",
             "| method | curves | RMSE mean (worst) | offset | shape | swing peak (deg) | "
             "swing peak time (ms) | stance-flexion peak (deg) | worst subject (mean RMSE) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for sc in scores:
        lines.append(f"| {sc.method} | {sc.n} | {sc.rmse_mean_deg:.2f} "
                     f"({sc.rmse_worst_deg:.2f}) | {sc.offset_mean_deg:.2f} | "
                     f"{sc.shape_mean_deg:.2f} | {_f(sc.swing_peak_deg, '.1f')} | "
                     f"{_f(sc.swing_peak_ms, '.0f')} | {_f(sc.stance_peak_deg, '.1f')} | "
                     f"{sc.worst_subject} ({sc.worst_subject_rmse_deg:.2f}) |")
    lines += ["", "Paired (the method minus the other; negative: the method is better; exact "
              "sign-flip test as above, beyond "
              f"{SIGN_FLIP_ENUMERATE_MAX} curves every pattern counted by meeting in the "
              "middle). 'per subject': the same test on "
              "each held-out subject's mean difference over its curves, the unit the folds "
              "leave out (a subject's curves are not independent; with m subjects the smallest "
              "possible p is 2 / 2^m: 0.016 for 7, 0.031 for 6):", "",
              "| method | against | quantity | curves | mean difference | method better on | p "
              "| verdict | per subject: better on, p |", "|---|---|---|---|---|---|---|---|---|"]
    methods = [m for m in (USER_TIMED, USER_FLOOR) if any(sc.method == m for sc in scores)]
    for method in methods:
        for base in ("mean curve", "nearest curve", "TG"):
            for q, qn in (("angle", "angle"),
                          ("angle_first_stride", "angle, first-stride offset"),
                          ("angle_shape", "angle, own offset removed")):
                pr = paired_methods(res.folds, method, base, q)
                verdict = pr.verdict.replace("TG", "method")
                ds = per_subject_differences(gaitlab, method, base, q)
                lines.append(f"| {method} | {base} | {qn} | {pr.n} | "
                             f"{pr.mean_difference:+.2f} | {pr.tg_better} of {pr.n} | "
                             f"{_f(pr.p_value, '.3f')} | {verdict} | "
                             f"{int(np.count_nonzero(ds < 0))} of {ds.size}, "
                             f"{_f(sign_flip_p(ds), '.3f')} |")
    lines.append("")
    for method in methods:
        bar = user_timing_bar(res.folds, method)
        parts = [("RMSE below the mean curve's", bar["rmse_below_mean_curve"]),
                 (f"paired test p < {PAIRED_ALPHA:g} (p = {_f(bar['p_value'], '.3f')})",
                  bar["paired_p_below_alpha"]),
                 (f"mean swing-peak timing error <= {SWING_TIMING_BAR_MS:g} ms",
                  bar["swing_timing_within_bar"])]
        lines.append(f"- issue 24's bar for {method}: "
                     + "; ".join(f"{name} {'yes' if ok else '**no**'}" for name, ok in parts)
                     + ": " + ("**met**" if bar["met"] else "**not met**"))
    return lines + _table_choice_lines(res) + _trajectory_trial_lines(res)


def _trajectory_trial_lines(res: TGResults) -> list[str]:
    """The shipped TG on gait-lab trials as `kneectl trajectory` runs them."""
    ks = res.trajectory_trials
    if not ks:
        return []
    lines = ["", "#### `kneectl trajectory` on gait-lab trials", "",
             "What a lab sees: each knee of the biomechZoo Straight and Turn trials and "
             "gait-pig.c3d run as `kneectl trajectory <trial.c3d> --side <side>` runs it (the "
             "shipped table and the packaged `tg.toml`, the file's strikes, toe-offs and "
             "cadence, no plantar pressures; the table was not built from these trials, but "
             "they were looked at while the first stride's clock was mended, so they are not "
             "an unseen check). Per knee the mean over its complete cycles between the file's "
             f"strikes of the angle RMSE (deg): '{TRAJ_TG}', the same TG on the table's own "
             f"clock ('{TRAJ_TABLE_CLOCK}', `mode = \"table\"`), and '{TRAJ_BOVI}' (Bovi et "
             "al. 2011's young and adult natural-speed curves averaged and stretched between "
             "the same strikes: the textbook curve; Bovi's data has no licence and is only "
             "read here, not shipped). No knee offset is learned (the file's "
             "`knee_angle_deg_first_stride_offset` column of `kneectl trajectory` has one); "
             "bias: the shipped TG minus the file.", "",
             "| trial | side | subject | cycles | " + " | ".join(TRAJ_METHODS)
             + " | TG bias (deg) |", "|---|---|---|---|" + "---|" * len(TRAJ_METHODS) + "---|"]
    for k in ks:
        lines.append(f"| {k.trial} | {k.side} | {k.subject} | {k.cycles} | "
                     + " | ".join(f"{k.rmse(m):.2f}" for m in TRAJ_METHODS)
                     + f" | {k.bias_deg:+.2f} |")
    tg = np.array([k.rmse(TRAJ_TG) for k in ks])
    bovi = np.array([k.rmse(TRAJ_BOVI) for k in ks])
    d = np.array([a - b for k in ks
                  for a, b in zip(k.per_cycle[TRAJ_TG], k.per_cycle[TRAJ_BOVI], strict=True)])
    worst = max(ks, key=lambda k: k.rmse(TRAJ_TG))
    lines += ["", f"- over the {len(ks)} knees: "
              + "; ".join(f"{m} {np.mean([k.rmse(m) for k in ks]):.2f}" for m in TRAJ_METHODS)
              + f" (mean of the knees); the shipped TG at least as close as the textbook curve on "
              f"{int(np.count_nonzero(tg <= bovi))} of {len(ks)} knees; per cycle "
              f"({d.size}) the TG minus the curve {np.mean(d):+.2f} deg, sign-flip p = "
              f"{_f(sign_flip_p(d), '.3f')}; worst knee {worst.trial} {worst.side} "
              f"{worst.rmse(TRAJ_TG):.2f} (bias {worst.bias_deg:+.2f}; a laboratory's knee "
              "zero against BMClab's is removed only by the user's offset)",
              "- issue 24's unseen-trial criteria (at least as close as the natural-speed mean "
              "on 5 of 6 knees, and in the mean) read on these trials: in the mean "
              + ("yes" if tg.mean() <= bovi.mean() else "**no**") + "; on "
              f"{np.count_nonzero(tg <= bovi) / len(ks):.0%} of the knees (5 of 6 is 83 %) "
              + ("yes" if np.count_nonzero(tg <= bovi) * 6 >= 5 * len(ks) else "**no**")]
    return lines


def _table_choice_lines(res: TGResults) -> list[str]:
    """More people in the table? The BMClab-only table against every other subject's."""
    if not res.table_choice:
        return []
    lines = ["", "#### More people in the table?", "",
             "Before the biomechZoo children (MIT) go into the shipped table: per held-out "
             f"subject outside BMClab, '{SHIPPED_SOURCES}' (the recipe on BMClab's cycles only, "
             "as `make table` builds it) against "
             f"'{POOL_TABLE}' (the recipe on every other subject's cycles, BMClab, gait-pig.c3d "
             "and the other children: the table a fold above builds), both streamed with the "
             "shipped timing, beside the mean curve of every other subject's curves. Mean angle "
             "RMSE over the subject's curves (deg):", "",
             "| subject | curves | " + " | ".join(TABLE_CHOICES) + " |",
             "|---|---|" + "---|" * len(TABLE_CHOICES)]
    for tc in res.table_choice:
        lines.append(f"| {tc.subject} | {tc.curves} | "
                     + " | ".join(f"{tc.rmse_deg[k]:.2f}" for k in TABLE_CHOICES) + " |")
    allc = {k: [x for tc in res.table_choice for x in tc.per_curve[k]] for k in TABLE_CHOICES}
    d = np.array(allc[SHIPPED_SOURCES]) - np.array(allc[POOL_TABLE])
    better = sum(1 for tc in res.table_choice
                 if tc.rmse_deg[SHIPPED_SOURCES] < tc.rmse_deg[POOL_TABLE])
    n = len(allc[SHIPPED_SOURCES])
    p = sign_flip_p(d)
    if np.isfinite(p) and p < PAIRED_ALPHA and float(np.mean(d)) > 0:
        verdict = ("The pooled table is closer: the shipped table should take the other "
                   "subjects (not done here).")
    elif np.isfinite(p) and p < PAIRED_ALPHA:
        verdict = "The BMClab table is closer: shipped as it is."
    else:
        verdict = ("No difference shown: the shipped table stays BMClab's (adults, the users "
                   "the device is for; the children's cycles add no accuracy on people the "
                   "table has not seen).")
    lines += ["", f"- over the {n} curves: "
              + "; ".join(f"{k} {np.mean(allc[k]):.2f}" for k in TABLE_CHOICES)
              + f"; the BMClab table minus the pooled one {np.mean(d):+.2f} deg per curve "
              f"(better on {int(np.count_nonzero(d < 0))} of {n} curves and {better} of "
              f"{len(res.table_choice)} subjects; sign-flip p = {_f(p, '.3f')}). "
              + verdict]
    return lines


def render_tg(res: TGResults) -> list[str]:
    """The Markdown section of docs/validation.md for ``res`` (no number typed in)."""
    st = res.summary
    summ = protocol_summary(res.folds)
    lines = [
        "## Trajectory Generator (knee angle and moment)", "",
        "Tables built by regression (25 phases per cycle, cubic time equations; on the "
        "normative protocols the speed dimension by regression too, the cadence model chosen "
        "by inner cross-validation on the training curves only, see docs/trajectory.md and "
        "the choices below; the gait-lab protocol uses the shipped recipe, whose speed "
        "dimension is the cited speed model) and evaluated "
        "on folds that leave out whole subjects, or a whole data set (see "
        "`kneectl.evaluation.tg`); near-duplicate curves of one population are always "
        "in the same fold. Beside the TG, on the same folds: the **mean curve** (the mean of "
        "the training curves, ignoring cadence) and the **nearest curve** (the training curve "
        "of the nearest cadence). Targets, fixed before measuring: angle RMSE <= "
        f"{ANGLE_TARGET_DEG:g} deg, moment RMSE <= {MOMENT_TARGET:g} N·m/kg (mean over the "
        "held-out curves), and the TG below both baselines. 'TG' in these tables is the "
        "table on its own clock (`[timing] mode = \"table\"`), placed by the cycle fraction "
        "between the curve's own foot strikes; the shipped TG times stance and swing from the "
        "user (`user_split`), scored streaming on the gait-lab folds in \"Timing from the "
        "user\" below.", "",
        "| protocol | quantity | held-out curves | TG mean (worst) | mean curve mean (worst) | "
        "nearest curve mean (worst) | TG beats both | TG within target |",
        "|---|---|---|---|---|---|---|---|"]
    for key, per in summ.items():
        proto, q = key.split("|")
        n = sum(1 for f in res.folds if f.protocol == proto
                and np.isfinite(getattr(f, q)["TG"]))
        if not n:
            continue
        spec = ".3f" if q == "moment" else ".2f"
        target = MOMENT_TARGET if q == "moment" else ANGLE_TARGET_DEG
        cells = [f"{_f(per[m][0], spec)} ({_f(per[m][1], spec)})" for m in METHODS]
        qn = {"angle_shape": "angle, own offset removed",
              "angle_first_stride": "angle, first-stride offset"}.get(q, q)
        tol = 0.0005 if q == "moment" else 0.005
        lines.append(f"| {proto} | {qn} | {n} | " + " | ".join(cells)
                     + f" | {_beats(per, tol)} | "
                     + ("yes" if per["TG"][0] <= target else "**no**") + " |")
    pairs = paired_comparison(res.folds)
    qnames = {"angle_shape": "angle, own offset removed",
              "angle_first_stride": "angle, first-stride offset"}
    lines += ["", "Is the difference more than the curves' scatter? Per protocol and quantity, "
              "the per-curve RMSE differences TG minus baseline (negative: the TG is better), "
              "the curves on which the TG is better, and the two-sided p-value of the exact "
              "sign-flip test of their mean (`evaluation.tg.sign_flip_p`; level "
              f"{PAIRED_ALPHA:g}, fixed before the test was first run). The curves are taken as "
              "independent pairs, which curves of one subject or fold are not: the p-values "
              "are if anything too small. With n curves the smallest possible p-value is "
              "2 / 2^n.", "",
              "| protocol | quantity | curves | vs mean curve: mean difference, TG better on, p "
              "| vs nearest curve: mean difference, TG better on, p | verdict vs mean / "
              "nearest |", "|---|---|---|---|---|---|"]
    verdicts: dict[str, int] = {}
    for pkey in dict.fromkeys((pr.protocol, pr.quantity) for pr in pairs):
        two = {pr.baseline: pr for pr in pairs if (pr.protocol, pr.quantity) == pkey}
        if set(two) != set(METHODS[1:]):
            continue
        spec = ".4f" if pkey[1] == "moment" else ".2f"
        cells = [f"{two[b].mean_difference:+{spec}}, {two[b].tg_better} of {two[b].n}, "
                 f"{two[b].p_value:.3f}" for b in METHODS[1:]]
        for b in METHODS[1:]:
            verdicts[two[b].verdict] = verdicts.get(two[b].verdict, 0) + 1
        lines.append(f"| {pkey[0]} | {qnames.get(pkey[1], pkey[1])} | {two[METHODS[1]].n} | "
                     + " | ".join(cells) + " | "
                     + " / ".join(two[b].verdict for b in METHODS[1:]) + " |")
    lines += ["", "- over the " + str(sum(verdicts.values())) + " comparisons: "
              + ", ".join(f"{k} {v}" for k, v in sorted(verdicts.items()))]
    lines += _landmark_lines(res)
    lines += _user_timing_lines(res)
    if res.speed_fits:
        lines += ["", "Cadence model chosen by each outer-fold table's inner cross-validation "
                  "(level walking; one portion with a single training curve keeps it: "
                  "'bins'), with its inner-CV score beside the constant's and the per-bin "
                  "fits' (deg; N·m/kg):", "",
                  "| protocol | table trained on | quantity | inner folds (by) | chosen | "
                  "inner-CV chosen / constant / bins |", "|---|---|---|---|---|---|"]
        for proto, trained, infos in res.speed_fits:
            for i in infos:
                if i.portion != "CTW":
                    continue
                spec = ".3f" if i.quantity == "angle" else ".4f"
                sc = " / ".join(_f(i.scores.get(k, float("nan")), spec)
                                for k in (i.chosen, "constant", "bins"))
                lines.append(f"| {proto} | {trained} | {i.quantity} | {i.inner_folds} "
                             f"({i.grouping}) | {i.chosen} | {sc} |")
    lines += [
        "", "'angle, first-stride offset': each method's offset learned on the same knee's "
        "first stride of the held-out subject and applied to its later strides (the first "
        "strides are not scored), as `StrideOffsetLearner` does at run time. "
        "'angle, own offset removed': each method's prediction shifted by its own mean "
        "error on the held-out curve, i.e. the error left once the user's knee offset is "
        "calibrated (the laboratories' and subjects' knee zeros differ; see the shipped-table "
        "section below for offsets found without the held-out cycle). Stairs: each age group "
        "has one curve per portion, so the table, the mean curve and the nearest curve are "
        "the other group's one curve, and no method can differ.",
        "", "Per held-out curve (RMSE; angle in deg, moment in N·m/kg; bias = TG minus the "
        "curve, the laboratories' knee zeros):", "",
        "| protocol | held out | subject | cadence (steps/min) | angle TG | angle mean curve | "
        "angle nearest curve | angle TG, own offset removed | moment TG | moment mean curve | "
        "moment nearest curve | angle bias TG (deg) | flags |", "|" + "---|" * 13]
    for f in res.folds:
        lines.append(
            f"| {f.protocol} | {f.label} | {f.subject} | {f.cadence_steps_per_min:.1f} | "
            + " | ".join(_f(f.angle[m], ".2f") for m in METHODS)
            + f" | {_f(f.angle_shape['TG'], '.2f')} | "
            + " | ".join(_f(f.moment[m], ".3f") for m in METHODS)
            + f" | {f.angle_bias_tg_deg:+.2f} | {flag_names(f.flags)} |")
    verdict = {k: ("met" if st[f"unseen_{k}_tg_worst"] <= UNSEEN_ANGLE_TARGET_DEG
                   else "**missed**") for k in ("standing", "first_stride")}
    lines += [
        "", "### The shipped table on gait-lab trials it was not built from", "",
        f"`{res.shipped_created_by}` on every complete cycle of the biomechZoo Straight trials "
        "(MIT; children, Plug-in-Gait) and gait-pig.c3d, time equations at the cycle's "
        "cadence. The knee offset (`kneectl.trajectory.knee_zero`) comes from a standing "
        "calibration (the subject's Static trial, where there is one) or is learned from the "
        "knee's first complete stride in the trial and scored on the later strides only. "
        "Baselines: the mean of the shipped table's measured cycles and its measured cycle "
        "of the nearest cadence, each with the same offset. "
        f"Target, fixed before measuring: angle RMSE <= {UNSEEN_ANGLE_TARGET_DEG:g} deg "
        f"(aim {UNSEEN_ANGLE_AIM_DEG:g}) with the user's offset.", ""]
    for k, name in (("no", "no offset"), ("standing", "standing calibration"),
                    ("first_stride", "first-stride offset")):
        lines.append(
            f"- {name}: TG **{st[f'unseen_{k}_tg_mean']:.2f} deg** mean, "
            f"{st[f'unseen_{k}_tg_worst']:.2f} worst over {st[f'unseen_{k}_cycles']:.0f} "
            f"cycles; mean curve {st[f'unseen_{k}_mean_mean']:.2f} mean, "
            f"{st[f'unseen_{k}_mean_worst']:.2f} worst; nearest curve "
            f"{st[f'unseen_{k}_nearest_mean']:.2f} mean, "
            f"{st[f'unseen_{k}_nearest_worst']:.2f} worst")
    if res.standing_check:
        lines.append("- the standing calibration assumes the knee in quiet standing is at its "
                     "late-stance extension; where a subject has both, standing minus "
                     "late-stance extension of the same knee: " + ", ".join(
                         f"{sj} {sd} {a - b:+.2f} deg" for sj, sd, a, b in res.standing_check))
    lines += [f"- target on the worst cycle: with the standing calibration {verdict['standing']}, "
              f"with the first-stride offset {verdict['first_stride']}; without an offset the "
              "default table's zero is the BMClab recordings' and the target does not apply",
              "",
              "| cycle | subject | cadence (steps/min) | no offset: TG / mean / nearest | "
              "standing offset (deg) | TG / mean / nearest | first-stride offset (deg) | "
              "TG / mean / nearest |", "|" + "---|" * 8]

    def trio(d: dict[str, float] | None) -> list[str]:
        return ["-"] if d is None else [" / ".join(_f(d[m], ".2f") for m in METHODS)]

    for u in res.unseen:
        s_cells = trio(u.standing)
        f_cells = trio(u.first_stride)
        lines.append(f"| {u.label} | {u.subject} | {u.cadence_steps_per_min:.1f} | "
                     f"{trio(u.no_offset)[0]} | "
                     f"{_f(u.offsets_deg[0], '+.2f')} | " + " | ".join(s_cells)
                     + f" | {_f(u.offsets_deg[1], '+.2f')} | " + " | ".join(f_cells) + " |")
    def better(q: str, tol: float) -> str:
        mod = st[f"modelled_{q}_modelled entries_mean"]
        others = [st[f"modelled_{q}_{m}_mean"] for m in MODELLED_METHODS[1:]]
        if all(mod < o - tol for o in others):
            return "beat"
        return "tie with" if all(mod <= o + tol for o in others) else "**do not beat**"

    lines += [
        "", "### Modelled cadences against normative curves", "",
        "The default table's modelled entries (docs/trajectory.md) at the normative curves' "
        "cadences in the modelled range outside the measured span, beside tables without "
        "modelled entries that clamp to their nearest entry (the pooled measured bin; the "
        "earlier default's per-cycle bins). Bovi is predicted with the shipped speed model "
        "(Schwartz's slopes), Schwartz with Bovi's slopes, so that no curve is predicted by a "
        "model fitted to it. Angle RMSE after removing each prediction's mean offset (the "
        "knee zero, which the user's offset sets); moment RMSE as it is.", "",
        f"- over {st['modelled_curves']:.0f} curves, angle: "
        + "; ".join(f"{m} {st[f'modelled_angle_{m}_mean']:.2f} deg "
                    f"(worst {st[f'modelled_angle_{m}_worst']:.2f})" for m in MODELLED_METHODS)
        + "; moment: " + "; ".join(f"{m} {st[f'modelled_moment_{m}_mean']:.3f}"
                                  for m in MODELLED_METHODS)
        + f" - the modelled entries {better('angle', 0.005)} the clamped nearest entries on "
        f"the angle and {better('moment', 0.0005)} them on the moment", "",
        "| curve | cadence (steps/min) | speed model | "
        + " | ".join(f"angle, {m}" for m in MODELLED_METHODS) + " | "
        + " | ".join(f"moment, {m}" for m in MODELLED_METHODS) + " |", "|" + "---|" * 9]
    for c in res.modelled:
        lines.append(f"| {c.label} | {c.cadence_steps_per_min:.1f} | {c.speed_model} | "
                     + " | ".join(_f(c.angle[m], ".2f") for m in MODELLED_METHODS) + " | "
                     + " | ".join(_f(c.moment[m], ".3f") for m in MODELLED_METHODS) + " |")
    idc = res.inverse_dynamics
    lines += [
        "", "- the BMClab reference moment is kneectl's inverse dynamics (Table 1 body, ground "
        "reaction at the measured centre of pressure); on gait-pig it follows Plug-in-Gait's "
        "moment with correlation " + ", ".join(f"{r:.3f}" for _, r, _, _ in idc)
        + " (implied body mass " + ", ".join(f"{k:.0f}" for _, _, k, _ in idc)
        + " kg, residual " + ", ".join(f"{e:.1f}" for _, _, _, e in idc) + " N·m)",
        f"- Schwartz's cadences use an assumed leg length of {SCHWARTZ_LEG_LENGTH_M} m "
        "(the workbook has dimensionless cadence only); the cross-dataset protocol and the "
        "modelled-cadence check depend on it", ""]
    return lines


def tg_markdown(data_dir: Path) -> list[str]:
    """The TG section of docs/validation.md (computed: :func:`tg_results`, rendered:
    :func:`render_tg`)."""
    return render_tg(tg_results(data_dir))
