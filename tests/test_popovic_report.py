"""docs/popovic1991.md: the comparison with the paper's Table 2 is produced, and the committed
report is the one the code computes today (no stale or hand-typed numbers)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from kneectl.plant.model import load_popovic_data

REPO = Path(__file__).resolve().parents[1]
DOC = REPO / "docs" / "popovic1991.md"
NUMBER = re.compile(r"-?\d+(?:\.\d+)?(?:e[-+]?\d+)?")


def test_paper_helpers_read_table2() -> None:
    from kneectl.evaluation.popovic import paper_binding_limit, rise_limit

    t = load_popovic_data().table2
    # Table 2: energies first differ from the 80 N·m ones at 70 (hip 86.0 against 86.1)
    assert paper_binding_limit() == (70, 75)
    assert rise_limit(t.limit_nm, t.energy_knee_j, 1.10) == 50  # 93.8 > 1.1 x 85.2
    assert rise_limit(t.limit_nm, t.energy_knee_j, 2.0) == 40
    assert rise_limit([80, 60], [10.0, 10.5]) is None


def test_table2_comparison_is_produced(shared_data: Path) -> None:
    from kneectl.evaluation.popovic import HEADLINE, cached_run, table2_comparison
    from kneectl.reports.popovic import table2_markdown

    t = load_popovic_data().table2
    res, _ = cached_run(str(shared_data), HEADLINE)
    rows = table2_comparison(res)
    assert [r["limit_nm"] for r in rows] == [float(v) for v in t.limit_nm]
    by = {r.limit_nm: r for r in res}
    for row, eh, ek in zip(rows, t.energy_hip_j, t.energy_knee_j, strict=True):
        r = by[float(row["limit_nm"])]
        assert row["paper_hip_j"] == eh and row["paper_knee_j"] == ek
        assert row["kneectl_knee_j"] == r.energy_knee_j > 0
        assert row["ratio_knee"] == pytest.approx(r.energy_knee_j / ek)
        assert row["ratio_hip"] == pytest.approx(r.energy_hip_j / eh)
    md = table2_markdown(rows).splitlines()
    assert len(md) == 2 + len(t.limit_nm) and "ratio" in md[0]
    first = [c.strip() for c in md[2].split("|")[1:-1]]
    assert first[0] == f"{t.limit_nm[0]:g}" and first[1] == f"{t.energy_hip_j[0]:g}"
    assert float(first[3]) == pytest.approx(rows[0]["ratio_hip"], abs=0.006)


def _split(text: str) -> tuple[list[str], list[str]]:
    return NUMBER.split(text), NUMBER.findall(text)


def test_committed_report_matches_fresh_results(shared_data: Path) -> None:
    from kneectl.reports.popovic import popovic_report

    fresh = popovic_report(shared_data)
    committed = DOC.read_text()
    words_f, nums_f = _split(fresh)
    words_c, nums_c = _split(committed)
    hint = "docs/popovic1991.md is stale: run `make popovic`"
    assert words_c == words_f, hint
    bad = [(c, f) for c, f in zip(nums_c, nums_f, strict=True) if c != f]
    assert not bad, f"{hint}: (committed, fresh) {bad[:5]}"


# names and labels that contain digits but are not results
_LABELS = re.compile(
    r"2h\^2|2hv|h\^2|(Eqs?\.|Figs?\.|Figures|Table|Appendix)\s?\d+(?:\s?[-/]\s?\d+)?"
    r"|\b[A-Za-zκ]{1,2}_?\{?\d+(?:,n)?\}?(?:\.\.[A-Z]\d+)?|\b[A-Z]\d+-[A-Z]\d+"
    r"|kappa\d|\{n\+2\}|\(n\+1\)|u\(n\)|O\(1\)|68HC11|walk[12]|popovic1991"
    r"|CC BY 4\.0|pi/2|1996|\(1991\)|\[table2\]")


def test_report_prose_types_no_numbers() -> None:
    """The report's fixed text (the literal parts of its f-strings) holds no number: every
    figure comes from a computation or from data/popovic1991.toml."""
    import ast

    src = (REPO / "src" / "kneectl" / "evaluation" / "popovic.py").read_text()
    tree = ast.parse(src)
    found = []
    for fn in ast.walk(tree):
        if not (isinstance(fn, ast.FunctionDef) and fn.name in ("popovic_report",
                                                                 "_stability_text")):
            continue
        specs = {id(v.format_spec) for v in ast.walk(fn)
                 if isinstance(v, ast.FormattedValue) and v.format_spec is not None}
        for node in ast.walk(fn):
            if isinstance(node, ast.JoinedStr) and id(node) not in specs:
                for part in node.values:
                    if isinstance(part, ast.Constant) and isinstance(part.value, str):
                        rest = _LABELS.sub("", part.value)
                        found += [rest[max(0, m.start() - 25):m.end() + 25]
                                  for m in re.finditer(r"\d", rest)]
    assert not found, found


def test_study_inputs_do_not_depend_on_the_last_bit(shared_data: Path) -> None:
    """The study's inputs on INPUT_GRID: every input moved by one ulp either way (what another
    CPU's vectorized arctan2 gives) rounds to the same grid value, so the chaotic saturated
    runs - and docs/popovic1991.md - reproduce on any machine."""
    import dataclasses

    import numpy as np

    from kneectl.datasets.gait_input import load_bmclab_cycle
    from kneectl.evaluation.popovic import quantize_motion

    d = shared_data / "bmclab-bmc-gait"
    raw = load_bmclab_cycle(d / "walk2.trc", d / "walk2.forces", h_s=0.005, use_cop=True,
                            lookahead_s=0.3)
    rng = np.random.default_rng(0)
    fields = ("phi_s", "phi_t", "dphi_s", "dphi_t", "ddphi_s", "ddphi_t", "inputs",
              "cop_foot_fraction")

    def ulp(a: np.ndarray) -> np.ndarray:
        toward = np.where(rng.random(a.shape) < 0.5, -np.inf, np.inf)
        return np.nextafter(a, toward)

    moved = dataclasses.replace(raw, **{f: ulp(getattr(raw, f)) for f in fields})
    a, b = quantize_motion(raw), quantize_motion(moved)
    for f in fields:
        assert not np.array_equal(getattr(raw, f), getattr(moved, f), equal_nan=True), f
        assert np.array_equal(getattr(a, f), getattr(b, f), equal_nan=True), f
