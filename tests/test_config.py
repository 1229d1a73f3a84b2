from __future__ import annotations

from pathlib import Path

import pytest

from kneectl._config import package_data_path
from kneectl.errors import ConfigError
from kneectl.recognition.config import load_prm_config
from kneectl.recognition.portion import load_portion_table
from kneectl.sensing.layouts import load_layouts


def test_packaged_configs_load() -> None:
    cfg = load_prm_config()
    assert cfg.preprocess.raw_filter.cutoff_hz == 2.0  # Table 8
    assert cfg.preprocess.derivative_filter.damping == 0.7
    assert load_portion_table().initial == "STA"
    assert "gaitpdb" in load_layouts().layouts


def test_bad_field_names_file_and_field(tmp_path: Path) -> None:
    text = package_data_path("prm.toml").read_text().replace("damping = 0.680", 'damping = "x"')
    p = tmp_path / "prm.toml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=r"prm.toml: field 'preprocess.raw_filter.damping'"):
        load_prm_config(p)


def test_unknown_field_rejected(tmp_path: Path) -> None:
    text = package_data_path("prm.toml").read_text() + "\n[extra]\nx = 1\n"
    p = tmp_path / "prm.toml"
    p.write_text(text)
    with pytest.raises(ConfigError, match="field 'extra'"):
        load_prm_config(p)


def test_bad_toml_syntax(tmp_path: Path) -> None:
    p = tmp_path / "prm.toml"
    p.write_text("prosthetic_side = \n")
    with pytest.raises(ConfigError, match="prm.toml: not valid TOML"):
        load_prm_config(p)


def test_unknown_event_in_portion_rule(tmp_path: Path) -> None:
    p = tmp_path / "portions.toml"
    p.write_text('[[rules]]\nfrom = "STA"\nto = "BTW"\nwhen = ["NOPE"]\n')
    with pytest.raises(ConfigError, match=r"portions.toml: field 'rules.0.when'"):
        load_portion_table(p)


def test_safety_and_regulator_configs_load_and_match_defaults() -> None:
    from kneectl.regulation.pid import load_regulator_config
    from kneectl.runtime.safety import (
        HAZARDS,
        SafeStateConfig,
        SafetyLimits,
        SafetyThresholds,
        load_safety_config,
    )

    c = load_safety_config()
    # the code's defaults are the file's (usable without a file; this keeps them equal)
    assert c.limits == SafetyLimits() and c.safe_state == SafeStateConfig()
    assert c.thresholds == SafetyThresholds()
    assert tuple(c.hazards) == HAZARDS
    assert load_regulator_config().output_limit_nm == 80.0


def test_safety_config_errors_name_the_file_and_field(tmp_path: Path) -> None:
    from kneectl.runtime.safety import load_safety_config

    src = (Path(__file__).parents[1] / "src/kneectl/data/safety.toml").read_text()
    bad = tmp_path / "safety.toml"
    bad.write_text(src.replace('action = "torque_off"', 'action = "pray"'))
    with pytest.raises(ConfigError, match=r"safety.toml: field 'hazards.actuator_disagreement"):
        load_safety_config(bad)
    bad.write_text(src.replace("{pressure_max}", "{pressure_maxx}"))
    with pytest.raises(ConfigError, match="unknown placeholder"):
        load_safety_config(bad)
    bad.write_text(src.replace("[hazards.command_invalid]", "[hazards.command_invalidd]"))
    with pytest.raises(ConfigError, match="missing"):
        load_safety_config(bad)


def test_tg_config_loads_matches_generator_and_names_bad_fields(tmp_path: Path) -> None:
    import inspect

    from kneectl.trajectory.config import load_tg_config
    from kneectl.trajectory.generator import TrajectoryGenerator

    g = load_tg_config().gate
    defaults = inspect.signature(TrajectoryGenerator.__init__).parameters
    assert g.stance_fraction == defaults["stance_fraction"].default
    assert g.terminal_stance_fraction == defaults["terminal_stance_fraction"].default
    assert g.landing_fraction == defaults["landing_fraction"].default
    assert g.max_cadence_change_per_step == defaults["max_cadence_change_per_step"].default
    assert g.landing_load == defaults["landing_load"].default
    assert g.toe_off_load == defaults["toe_off_load"].default
    assert (g.cadence_min_steps_per_min, g.cadence_max_steps_per_min) == \
        defaults["cadence_range_steps_per_min"].default
    bad = tmp_path / "tg.toml"
    bad.write_text("[gate]\nstance_fraction = 1.5\n")
    with pytest.raises(ConfigError, match=r"tg.toml: field 'gate.stance_fraction'"):
        load_tg_config(bad)
    bad.write_text("[gate]\nterminal_stance_fraction = 0.7\n")
    with pytest.raises(ConfigError, match="tg.toml"):
        load_tg_config(bad)


@pytest.mark.parametrize(("edit", "field"), [
    (("cutoff_hz = 2.0", "cutoff_hz = nan"), "preprocess.raw_filter.cutoff_hz"),
    (("damping = 0.680", "damping = -1.0"), "preprocess.raw_filter.damping"),
    (("zero_percentile = 1.0", "zero_percentile = 150.0"), "calibration.zero_percentile"),
    (("zv_fr = 0.02 ", "zv_fr = inf "), "preprocess.thresholds.zv_fr"),
    (("min_swing_s = 0.25", "min_swing_s = -5"), "gait_events.min_swing_s"),
    (("forward_shift_frames = 7", "forward_shift_frames = 100000"),
     "preprocess.raw_filter.forward_shift_frames"),
])
def test_prm_values_out_of_range_name_the_field(tmp_path: Path, edit: tuple[str, str],
                                                field: str) -> None:
    """Values that broke a run with an 'internal error' or, worse, silently disabled a rule
    (an infinite zero-value threshold: the PRM never saw a loaded sensor) are refused on
    load, naming the file and the field (red team F7)."""
    text = package_data_path("prm.toml").read_text()
    assert edit[0] in text
    p = tmp_path / "prm.toml"
    p.write_text(text.replace(edit[0], edit[1], 1))
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")) as e:
        load_prm_config(p)
    assert str(p) in str(e.value)


def test_a_cut_off_above_nyquist_is_a_config_error() -> None:
    from kneectl.sensing.filters import FilterParams, filter_coefficients

    with pytest.raises(ConfigError, match=r"preprocess\.raw_filter\.cutoff_hz.*Nyquist"):
        filter_coefficients(FilterParams(cutoff_hz=80.0, damping=0.7), 100.0,
                            "preprocess.raw_filter.cutoff_hz")
