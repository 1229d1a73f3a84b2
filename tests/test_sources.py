from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from kneectl.errors import InputError
from kneectl.resources import sample_path
from kneectl.sensing.recording import Recording
from kneectl.sensing.sources import detect_format, read_recording


def test_reads_bundled_gaitpdb_sample() -> None:
    rec = read_recording(sample_path())
    assert rec.source_format == "gaitpdb"
    assert rec.sampling_rate_hz == pytest.approx(100.0)
    assert rec.n_frames == 4000
    # columns 18/19 are the sums of 2-9 / 10-17 in the source files
    left = sum(rec.channel(f"L{i}") for i in range(1, 9))
    np.testing.assert_allclose(left, rec.channel("L_total"), atol=0.02)


def test_reads_wfdb_fixture(gaitndd_fixture: Path) -> None:
    rec = read_recording(gaitndd_fixture)
    assert rec.source_format == "wfdb"
    assert rec.sampling_rate_hz == 300.0
    assert rec.n_frames == 9000
    assert set(rec.channels) == {"left-foot", "right-foot"}
    assert rec.channel("left-foot")[0] == pytest.approx(503 / 3000)


def test_csv_and_parquet_roundtrip(tmp_path: Path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    rec = read_recording(sample_path())
    cols = {"t": rec.t, "fr1": rec.channel("L1"), "fr2": rec.channel("L6") + rec.channel("L7"),
            "fr3": rec.channel("R1"), "fr4": rec.channel("R6") + rec.channel("R7")}
    csv = tmp_path / "frames.csv"
    with csv.open("w") as fh:
        fh.write(",".join(cols) + "\n")
        for row in zip(*cols.values(), strict=True):
            fh.write(",".join(repr(float(v)) for v in row) + "\n")
    pq.write_table(pa.table(cols), tmp_path / "frames.parquet")
    for path in (csv, tmp_path / "frames.parquet"):
        got = read_recording(path)
        assert got.n_frames == rec.n_frames
        np.testing.assert_array_equal(got.channel("fr3"), rec.channel("R1"))


def _write_lines(path: Path, lines: list[str]) -> Path:
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture
def sample_lines() -> list[str]:
    return sample_path().read_text().splitlines()


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="no such file"):
        read_recording(tmp_path / "nope.txt")


def test_unknown_format(tmp_path: Path) -> None:
    p = tmp_path / "x.bin"
    p.write_bytes(b"\x00\x01")
    with pytest.raises(InputError, match="unknown format"):
        detect_format(p)


def test_truncated_gaitpdb(tmp_path: Path, sample_lines: list[str]) -> None:
    lines = sample_lines[:1000]
    lines[-1] = "\t".join(lines[-1].split()[:7])
    p = _write_lines(tmp_path / "trunc.txt", lines)
    with pytest.raises(InputError, match=r"trunc.txt: last line \(truncated file\?\)"):
        read_recording(p, "gaitpdb")


def test_nan_sample(tmp_path: Path, sample_lines: list[str]) -> None:
    lines = sample_lines[:1000]
    parts = lines[500].split()
    parts[3] = "nan"
    lines[500] = "\t".join(parts)
    p = _write_lines(tmp_path / "nan.txt", lines)
    with pytest.raises(InputError, match=r"channel 'L3' has a non-finite sample at frame 500"):
        read_recording(p, "gaitpdb")
    rec = read_recording(p, "gaitpdb", nan_policy="hold")
    assert rec.meta["repaired_samples"] == "1"
    assert rec.channel("L3")[500] == rec.channel("L3")[499]


def test_too_short(tmp_path: Path, sample_lines: list[str]) -> None:
    p = _write_lines(tmp_path / "short.txt", sample_lines[:50])
    with pytest.raises(InputError, match="recording too short"):
        read_recording(p, "gaitpdb")


def test_truncated_wfdb(tmp_path: Path, gaitndd_fixture: Path) -> None:
    for suffix in (".hea", ".let", ".rit"):
        src = gaitndd_fixture.with_suffix(suffix)
        data = src.read_bytes()
        if suffix == ".let":
            data = data[:3000]
        (tmp_path / src.name).write_bytes(data)
    # the file's size against its header (wfdb's own message was a numpy broadcast)
    with pytest.raises(InputError, match=r"control1_30s.hea: signal file control1_30s.let has "
                                         r"3000 bytes, .* need \d+ \(truncated\?\)"):
        read_recording(tmp_path / gaitndd_fixture.name)


@pytest.mark.parametrize(("text", "message"), [
    ("", "the WFDB header is empty"), ("# only a comment\n", "the WFDB header is empty"),
    ("rec\n",
     "the WFDB header's record line 'rec' needs a record name and a signal count"),
    ("rec 2 300 9000\nrec.let 212 3000 12 0 0 0 0 left\n",
     "the WFDB header declares 2 signals but describes 1"),
])
def test_malformed_wfdb_header(tmp_path: Path, text: str, message: str) -> None:
    """An empty .hea had given "list index out of range" (issue 21, item 10)."""
    p = tmp_path / "rec.hea"
    p.write_text(text)
    with pytest.raises(InputError, match=f"rec.hea: {message}"):
        read_recording(p)


def test_gaitpdb_time_in_milliseconds_is_refused(tmp_path: Path,
                                                 sample_lines: list[str]) -> None:
    """gaitpdb time in ms had been blamed on prm.toml's filter cut-off (issue 21, item 10)."""
    lines = []
    for ln in sample_lines[:1000]:
        parts = ln.split()
        parts[0] = repr(float(parts[0]) * 1000.0)
        lines.append("\t".join(parts))
    p = _write_lines(tmp_path / "ms.txt", lines)
    with pytest.raises(InputError, match=r"ms.txt: column 'time \(column 1\)' steps by 10 per "
                                         r"frame, which is not seconds"):
        read_recording(p, "gaitpdb")


@pytest.mark.parametrize(("value", "hint"), [(1e30, False), (60.0, True), (-5.0, True)])
def test_an_implausible_knee_angle_is_refused(tmp_path: Path, value: float, hint: bool) -> None:
    """A 1e30 knee_angle column had been ignored without a word (issue 21, item 10); one in
    degrees is named as such."""
    t = np.arange(1000) * 0.01
    p = _frames_csv(tmp_path / "k.csv", t)
    lines = p.read_text().splitlines()
    lines[0] += ",knee_angle"
    for i in range(1, len(lines)):
        lines[i] += "," + (repr(value) if i > 300 else "0.1")
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=r"k.csv: channel 'knee_angle' is .* rad at frame 300 "
                                         r"\(t = 3.0000 s; 700 in all\), outside the -0.7 to "
                                         r"2.7 rad") as e:
        read_recording(p)
    assert ("in degrees?" in str(e.value)) is hint
    lines = [ln.rsplit(",", 1)[0] + ",0.5" if i else ln for i, ln in enumerate(lines)]
    p.write_text("\n".join(lines) + "\n")
    assert read_recording(p).channel("knee_angle")[500] == 0.5  # a plausible one is read


def _frames_csv(path: Path, t: np.ndarray, header_t: str = "t") -> Path:
    rec = read_recording(sample_path())
    n = t.size
    cols = {header_t: t, "fr1": rec.channel("L1")[:n], "fr2": rec.channel("L6")[:n],
            "fr3": rec.channel("R1")[:n], "fr4": rec.channel("R6")[:n]}
    with path.open("w") as fh:
        fh.write(",".join(cols) + "\n")
        for row in zip(*cols.values(), strict=True):
            fh.write(",".join(repr(float(v)) for v in row) + "\n")
    return path


def test_time_column_in_milliseconds_is_refused_with_a_hint(tmp_path: Path) -> None:
    ms = _frames_csv(tmp_path / "ms.csv", np.arange(1000) * 10.0)
    with pytest.raises(InputError, match=r"column 't' steps by 10 per frame, which looks like "
                                         r"milliseconds \(a 100 Hz recording\); pass "
                                         r"--time-unit ms"):
        read_recording(ms)
    rec = read_recording(ms, time_unit="ms")
    assert rec.sampling_rate_hz == pytest.approx(100.0) and rec.t[-1] == pytest.approx(9.99)
    named = _frames_csv(tmp_path / "named.csv", np.arange(1000) * 10.0, header_t="t_ms")
    assert read_recording(named).sampling_rate_hz == pytest.approx(100.0)
    samples = _frames_csv(tmp_path / "n.csv", np.arange(1000, dtype=float))
    with pytest.raises(InputError, match="looks like sample numbers"):
        read_recording(samples)
    # seconds at 100 Hz are accepted as they are
    assert read_recording(_frames_csv(tmp_path / "s.csv", np.arange(1000) / 100.0)).n_frames \
        == 1000
    with pytest.raises(InputError, match="--time-unit applies to CSV/Parquet"):
        read_recording(sample_path(), time_unit="ms")


def test_recognize_time_unit_option(tmp_path: Path) -> None:
    from kneectl.cli._guard import run_app
    from kneectl.cli.app import app

    ms = _frames_csv(tmp_path / "ms.csv", np.arange(1500) * 10.0)
    assert run_app(app, ["recognize", str(ms), "--out", str(tmp_path / "a"), "--no-plot"]) == 2
    assert run_app(app, ["recognize", str(ms), "--time-unit", "ms", "--out",
                         str(tmp_path / "b"), "--no-plot"]) == 0


def test_parquet_with_nan_floats_is_held_not_crashing(tmp_path: Path) -> None:
    """A frame table whose NaNs are float NaNs (not nulls) is read zero-copy, read-only:
    the default hold repairs a copy (red-team: 'assignment destination is read-only')."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    t = np.arange(500) / 100.0
    cols = {"t": t}
    for j in range(1, 5):
        x = np.abs(np.sin(2 * np.pi * t + j)) * 100.0
        x[37 + j] = np.nan
        cols[f"fr{j}"] = x
    p = tmp_path / "frames.parquet"
    pq.write_table(pa.table(cols), p)
    rec = read_recording(p, nan_policy="hold")
    assert all(np.isfinite(rec.channels[f"fr{j}"]).all() for j in range(1, 5))
    assert rec.meta.get("repaired_samples") == "4"


def test_validate_repairs_a_new_recording_never_the_frozen_one() -> None:
    t = np.arange(400) / 100.0
    x = np.ones(400)
    x[[0, 10, 11]] = np.nan
    y = np.arange(400.0)
    rec = Recording(Path("mem.txt"), t, 100.0, {"fr1": x, "fr2": y}, "csv", {"record": "m"})
    out = rec.validate(nan_policy="hold")
    assert out is not rec
    assert np.isnan(rec.channels["fr1"][[0, 10, 11]]).all()       # the input is untouched
    assert rec.meta == {"record": "m"}
    assert np.array_equal(out.channels["fr1"], np.ones(400))
    assert out.channels["fr2"] is y                                # unrepaired: not copied
    assert list(out.channels) == ["fr1", "fr2"]
    assert out.meta == {"record": "m", "repaired_first": "channel 'fr1' frame 0 (t = 0.0000 s)",
                        "repaired_samples": "3"}
    clean = Recording(Path("mem.txt"), t, 100.0, {"fr2": y}, "csv")
    assert clean.validate(nan_policy="hold") is clean


def _csv_file(path: Path, sep: str = ",", scale: float = 1.0, bad: str | None = None) -> Path:
    t = np.arange(0.0, 5.0, 0.01)
    rows = [sep.join(["t", "fr1", "fr2", "fr3", "fr4"])]
    for k, x in enumerate(t):
        # every sensor changes (a constant one is refused as dead by the calibration)
        v = [f"{x * scale:.6f}", f"{1 + np.sin(6 * x):.4f}", f"{1 + 0.5 * np.sin(6 * x + 1):.4f}",
             f"{1 + np.cos(6 * x):.4f}", f"{1 + 0.5 * np.cos(6 * x + 1):.4f}"]
        if bad is not None and k == 10:
            v[2] = bad
        rows.append(sep.join(v))
    path.write_text("\n".join(rows) + "\n")
    return path


def test_csv_messages_name_the_column_and_the_separator(tmp_path: Path) -> None:
    from kneectl.sensing.sources import read_csv

    with pytest.raises(InputError, match=r"line 12, column 'fr2': 'abc' is not a number"):
        read_csv(_csv_file(tmp_path / "a.csv", bad="abc"))
    with pytest.raises(InputError, match="columns separated by semicolons"):
        read_csv(_csv_file(tmp_path / "b.csv", sep=";"))


def test_time_unit_ms_for_trajectory_and_evaluate(tmp_path: Path) -> None:
    # the millisecond hint says "pass --time-unit ms": trajectory and evaluate take it too
    from kneectl.apps.evaluate import evaluate_one
    from kneectl.cli._guard import run_app
    from kneectl.cli.app import app

    f = _csv_file(tmp_path / "ms.csv", scale=1000.0)
    assert not evaluate_one(str(f))["ok"]
    assert evaluate_one(str(f), time_unit="ms")["ok"]
    assert run_app(app, ["trajectory", str(f), "--out", str(tmp_path / "o")]) == 2
    assert run_app(app, ["trajectory", str(f), "--time-unit", "ms", "--out",
                         str(tmp_path / "o")]) == 0
    # and kneectl run, which the hint sends there too (the rig: a CSV has no foot forces)
    assert run_app(app, ["run", str(f), "--leg", "rig", "--out", str(tmp_path / "r")]) == 2
    assert run_app(app, ["run", str(f), "--leg", "rig", "--time-unit", "ms", "--out",
                         str(tmp_path / "r2")]) == 0
