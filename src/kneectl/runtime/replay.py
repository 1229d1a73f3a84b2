"""``kneectl replay DIR --out DIR2``: the controller of a run re-run on its logged inputs.

The controller is rebuilt from ``DIR/run.json`` (its configuration as it was, the same table),
a :class:`LogReplay` device serves the logged :class:`~kneectl.devices.device.SensorFrame` s one
per control period, and the supervisor is given the compute times it was given
(``supervised_compute_s``), so its overrun rule decides as it did. Every decision column
(:data:`~kneectl.runtime.log.DECISION_COLUMNS`:
portion, phase, set point, TG angle, feed-forward, torque, safe state, gait state) of the new
log is then compared with the old one bit for bit (NaN equal to NaN); ``DIR2/replay.json`` says
what differs, if anything.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from kneectl._io import atomic_write_bytes
from kneectl.devices.device import Command, Device, SensorFrame
from kneectl.errors import InputError
from kneectl.runtime.compose import controller_from_manifest, prm_tables_sha256
from kneectl.runtime.config import LoopConfig
from kneectl.runtime.log import DECISION_COLUMNS, INPUT_COLUMNS, read_log
from kneectl.runtime.session import run_session


class LogReplay(Device):
    """The logged sensor frames of a run, one per control period."""

    tag = "log-replay"

    def __init__(self, columns: dict[str, np.ndarray], rate_hz: float,
                 available: tuple[bool, bool, bool, bool], source: str,
                 aux_channels: frozenset[str] = frozenset()) -> None:
        super().__init__()
        c = columns
        self._frames = [
            SensorFrame(float(t), (float(p1), float(p2), float(p3), float(p4)), int(seq),
                        *(float(v) for v in rest))
            for t, p1, p2, p3, p4, seq, *rest in zip(*(c[n] for n in INPUT_COLUMNS),
                                                     strict=True)]
        self._rate = rate_hz
        self._available = available
        self._aux = aux_channels
        self._source = source
        self._i = 0

    @property
    def pressure_rate_hz(self) -> float:
        return self._rate

    @property
    def available(self) -> tuple[bool, bool, bool, bool]:
        return self._available

    @property
    def aux_channels(self) -> frozenset[str]:
        return self._aux

    @property
    def frames_total(self) -> int | None:
        return len(self._frames)

    @property
    def source(self) -> str:
        return self._source

    def read(self) -> SensorFrame:
        if self._i >= len(self._frames):
            raise EOFError("the log is over")
        f = self._frames[self._i]
        self._i += 1
        return f

    def write(self, command: Command) -> None:
        return None


def _same(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    if a.dtype.kind == "f":
        return np.asarray(a.view(np.int64) == b.view(np.int64))
    return np.asarray(a == b)


def replay_run(run_dir: Path, out: Path) -> dict[str, Any]:
    """Replay ``run_dir`` into ``out``; the comparison (also ``out/replay.json``)."""
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out}: exists and is not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"--out {out}: cannot create it ({exc.strerror or exc})") from None
    mpath = run_dir / "run.json"
    if not mpath.exists():
        raise InputError(f"{run_dir}: no run.json (not the output directory of kneectl run)")
    if out.resolve() == run_dir.resolve():
        raise InputError(f"--out {out}: must differ from the replayed run's directory")
    try:
        manifest = json.loads(mpath.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(f"{mpath}: not readable JSON ({exc})") from None
    try:
        old = read_log(run_dir)
    except (OSError, ValueError) as exc:
        raise InputError(f"{run_dir}: the log cannot be read ({exc})") from None
    cols = {n: old.column(n).to_numpy() for n in INPUT_COLUMNS + DECISION_COLUMNS
            + ("supervised_compute_s",)}
    ctrl = controller_from_manifest(manifest, str(mpath))
    av = manifest["available"]
    dev = LogReplay(cols, float(manifest["pressure_rate_hz"]),
                    (bool(av[0]), bool(av[1]), bool(av[2]), bool(av[3])), str(run_dir),
                    ctrl.aux_channels)
    loop = LoopConfig.model_validate(manifest.get("loop", {}))
    summary = run_session(ctrl, dev, out, manifest, None, False, loop,
                          compute_feed=[float(v) for v in cols["supervised_compute_s"]],
                          extra={"replay_of": str(run_dir)})
    new = read_log(out)
    n_old, n_new = old.num_rows, new.num_rows
    bad_cols = []
    bad = np.zeros(min(n_old, n_new), dtype=bool)
    for name in DECISION_COLUMNS:
        a = cols[name][:bad.size]
        b = new.column(name).to_numpy()[:bad.size]
        d = ~_same(a, b)
        if d.any():
            bad_cols.append(name)
            bad |= d
    first = int(np.argmax(bad)) if bad.any() else None
    # the PRM's rule tables are packaged files, not manifest values: a run made with others
    logged = manifest.get("prm_tables_sha256")
    now = prm_tables_sha256()
    changed = (sorted(k for k in now if logged.get(k) != now[k]) if isinstance(logged, dict)
               else None)
    rep = {"run": str(run_dir), "frames": n_new, "frames_logged": n_old,
           "prm_tables_changed": changed,
           "identical": not bad_cols and n_old == n_new,
           "mismatched_frames": int(bad.sum()) + abs(n_old - n_new),
           "mismatched_columns": bad_cols,
           "first_mismatch_t": None if first is None else float(cols["t"][first]),
           "faults": summary["faults"]}
    atomic_write_bytes(out / "replay.json", (json.dumps(rep, indent=2) + "\n").encode())
    return rep
