"""docs/stress.md is rendered from docs/stress.json, which the code reproduces."""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np

from kneectl.evaluation.stress import RECORDS, VARIANTS, make_variant, run_variant
from kneectl.reports.stress import load_runs, render_stress

DOCS = Path(__file__).resolve().parents[1] / "docs"


def test_stress_doc_is_rendered_from_its_results() -> None:
    runs = load_runs(DOCS / "stress.json")
    assert {(r.record, r.variant) for r in runs} == {(r, v) for r in RECORDS for v in VARIANTS}
    assert (DOCS / "stress.md").read_text(encoding="utf-8") == render_stress(runs)


def test_variants_alter_what_they_say() -> None:
    t = np.arange(4000) / 100.0
    a = np.zeros((4000, 19))
    a[:, 0] = t
    a[:, 1:17] = 100.0 + 50.0 * np.sin(t)[:, None]
    a[:, 17] = a[:, 1:9].sum(axis=1)
    a[:, 18] = a[:, 9:17].sum(axis=1)
    fast = make_variant(a, "fast20")
    assert fast.shape[0] == 3200 and fast[1, 0] == 0.01
    x3 = make_variant(a, "prosthetic_x3")
    assert np.allclose(x3[:, 9:17], 3 * a[:, 9:17]) and np.allclose(x3[:, 1:9], a[:, 1:9])
    # the world's forces (the totals) stay the recorded ones for the insole variants
    assert np.array_equal(x3[:, 17:19], a[:, 17:19])
    sp = make_variant(a, "spike")
    assert sp[3000, 9] == 1e30 and (sp[:, 9] == 1e30).sum() == 1
    n5 = make_variant(a, "noise5")
    sd = (n5[:, 1:17] - a[:, 1:17]).std()
    assert 0.03 * 150 < sd < 0.07 * 150
    assert np.array_equal(n5[:, 17:19], a[:, 17:19])


def test_one_stress_run_is_reproduced(shared_data: Path) -> None:
    """The cached results are what the code computes (one variant re-run, ~20 s)."""
    want = {(r.record, r.variant): r for r in load_runs(DOCS / "stress.json")}
    with tempfile.TemporaryDirectory() as d:
        got = run_variant(shared_data / "physionet-gaitpdb", "GaCo02_01", "spike", Path(d))
    ref = want[("GaCo02_01", "spike")]
    for k, v in ref.as_dict().items():
        g = got.as_dict()[k]
        if isinstance(v, float) and math.isnan(v):
            assert isinstance(g, float) and math.isnan(g), k
        else:
            assert g == v, (k, g, v)
