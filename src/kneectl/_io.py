"""Output helpers shared by the commands: atomic writes, the files each command writes into
its output folder (one list: cleared before a run writes, checked against inputs by
:mod:`kneectl.cli._guard`) and the identity of a run that those files carry."""

from __future__ import annotations

import os
import time
import uuid
from pathlib import Path

RUN_OUTPUTS = ("run.json", "loop.arrows", "loop.parquet", "faults.jsonl", "summary.json",
               "loop.png", "report.html", "gait_cycle.png", "replay.json",
               # a MuJoCo run's (kneectl.evaluation.mujoco_peer, mujoco_outcomes)
               "truth.parquet", "peer.parquet", "snapshots.npz", "frames.png")
"""Every file ``kneectl run`` and ``kneectl replay`` may write into their output folder."""
RECOGNIZE_OUTPUTS = ("frames.parquet", "events.csv", "summary.json", "timeline.png",
                     "report.html", "gait_cycle.png")
"""Every file ``kneectl recognize`` may write into its output folder."""
RUN_FOLDER_OUTPUTS = tuple(dict.fromkeys((*RUN_OUTPUTS, *RECOGNIZE_OUTPUTS)))
"""What a run, a replay or a recognition clears before it writes: its own files and the
other's, since both write ``summary.json`` and ``report.html`` (a folder holds one run)."""
OTHER_OUTPUTS = ("trajectory.parquet", "trajectory.png", "evaluation.parquet", "summary.md",
                 "table.csv")
"""Files of the other commands (``trajectory``, ``evaluate``, ``study``)."""
WRITTEN_NAMES = frozenset((*RUN_FOLDER_OUTPUTS, *OTHER_OUTPUTS))
"""Every file name a kneectl command writes into its output folder."""


def _tmp_names(name: str) -> tuple[str, str]:
    """The temporary name of :func:`atomic_write_bytes` (and :func:`temporary_path`), and
    the one the runtime's writes used before they were one (cleared too)."""
    return f".{name}.tmp", f"{name}.tmp"


def temporary_path(path: Path) -> Path:
    """Where a file is written before it is renamed to ``path`` (hidden, beside it)."""
    return path.with_name(_tmp_names(path.name)[0])


def sync_file(path: Path) -> None:
    """Flush ``path``'s data to the disk (``fsync``), before it is renamed into place."""
    with open(path, "rb") as fh:
        os.fsync(fh.fileno())


def clear_outputs(folder: Path, names: tuple[str, ...] = RUN_FOLDER_OUTPUTS) -> None:
    """Remove ``names`` (and their temporary files) from ``folder``, before a run writes
    anything there: an interrupted run then leaves its own files only, never beside an
    earlier run's (other files stay)."""
    for name in names:
        for n in (name, *_tmp_names(name)):
            (folder / n).unlink(missing_ok=True)


def new_run_id() -> dict[str, str]:
    """The identity of a run, in its ``summary.json`` and ``run.json`` (and report.html):
    ``run_id`` (a random UUID's hex) and ``started_utc`` (ISO 8601, s)."""
    return {"run_id": uuid.uuid4().hex,
            "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file, ``fsync`` and a rename: a failed
    run never leaves a half-written file in place of the previous one (nor the temporary
    file), and a power cut after it returned leaves the new file, not an empty one (kneectl's
    one atomic writer: the run's log, manifest and summary and every report go through it)."""
    tmp = temporary_path(path)
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    sync_folder(path.parent)


def sync_folder(folder: Path) -> None:
    """Flush a folder's entries (a rename into it) to the disk; a filesystem that cannot sync
    a folder (some network and FUSE ones) is left as it is."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
