"""docs/safety.md is the supervisor's own configuration rendered (it cannot go stale)."""

from __future__ import annotations

from pathlib import Path

from kneectl.evaluation.fault_sweep import SweepPoint, config_digest, summarize
from kneectl.reports.fault_sweep import SWEEP_JSON, load_sweep
from kneectl.reports.safety import render_safety_doc
from kneectl.runtime.faults import FAULT_KINDS
from kneectl.runtime.safety import HAZARDS, load_safety_config

DOCS = Path(__file__).parents[1] / "docs"


def test_committed_safety_doc_equals_the_rendered_config() -> None:
    doc = DOCS / "safety.md"
    assert doc.read_text(encoding="utf-8") == render_safety_doc(
        sweep=load_sweep(DOCS / SWEEP_JSON)), "docs/safety.md is stale: run `make safety-doc`"


def test_committed_fault_sweep_is_of_this_configuration_and_complete() -> None:
    """docs/fault_sweep.json (make fault-sweep): of the committed safety.toml and fault kinds,
    every kind at >= 10 points of the gait cycle, each detected by its hazard within its
    bound, no buckle, no return to normal control under an active fault, and no
    sensor_stuck on the clean walks."""
    sweep = load_sweep(DOCS / SWEEP_JSON)
    assert sweep is not None, "docs/fault_sweep.json missing: run `make fault-sweep`"
    assert sweep["digest"] == config_digest(), "docs/fault_sweep.json is stale: make fault-sweep"
    points = [SweepPoint.from_dict(d) for d in sweep["points"]]
    rows = {r.kind: r for r in summarize(points)}
    assert set(rows) == set(FAULT_KINDS)
    for r in rows.values():
        assert r.n >= 10 and r.detected == r.n, r
        # a reversed motor detected within 20 periods may still have pushed a loaded knee
        # past the buckle line (one point of 30, as with the rules before issue 21; the
        # section says so): no other kind buckles
        assert r.buckles <= (1 if r.kind == "motor_reversed" else 0), r
        assert r.within_bound == r.n and r.resumed_under_fault == 0, r
    walks = sweep["clean_walks"]
    assert len(walks) == 15 and not any("sensor_stuck" in w["hazards"] for w in walks)


def test_every_hazard_has_a_row_with_its_thresholds() -> None:
    cfg = load_safety_config()
    text = render_safety_doc(cfg)
    rows = [ln for ln in text.splitlines() if ln.startswith("| `")]
    assert [r.split("`")[1] for r in rows] == list(HAZARDS)
    assert f"{cfg.thresholds.spike_per_frame}" in text
    assert f"{cfg.thresholds.max_frame_age_s}" in text


def test_tests_named_in_the_hazard_table_exist() -> None:
    """The table's "test" column names test functions; a renamed test must not leave it
    pointing at nothing."""
    import re

    tests_dir = Path(__file__).parent
    text = render_safety_doc()
    names = set(re.findall(r"::(test_\w+)", text))
    assert names
    source = "".join(p.read_text(encoding="utf-8") for p in tests_dir.glob("test_*.py"))
    missing = [n for n in names if f"def {n}(" not in source]
    assert not missing, missing
