"""The run's log, written while it runs: one row per control period, nothing lost on a stop.

Rows are buffered in a fixed block (``log_batch_rows`` x columns, float64) and handed to a writer
thread when the block is full or ``log_flush_s`` (<= 1 s) has passed; the thread appends the
batch to ``loop.arrows`` (an Arrow IPC stream: every complete batch stays readable even after a
hard kill - ``pyarrow.ipc.open_stream``) and flushes the file. :meth:`RunLog.close` drains the
queue and converts the stream to ``loop.parquet`` (row groups of :data:`ROW_GROUP_ROWS`, flat
memory; :func:`iter_log` reads them back one at a time); the stream is
then removed. Memory is flat: blocks are freed once written.

Columns (see :data:`COLUMNS`): the :class:`~kneectl.devices.device.SensorFrame` as read (``t``
in s from the start, the four raw pressures, ``pressure_seq``, knee angle/velocity in rad and
rad/s, moment, motor torque/current, ``grf_vertical_n``, thigh angle and rates), the controller's
decisions (``portion``, ``phase``, TG phase and cycle fraction, set point, TG angle,
feed-forward, torque, ``safe_state``), the period's timing (``compute_us``, ``late_us``,
``deadline_miss``; ``knee_true_rad``: a simulation's knee as it is after the period, for
analysis only; ``supervised_compute_s``: the compute time the supervisor's overrun rule was
given), ``safe_state`` (the supervisor's mode: ``ok`` while no hazard holds the knee, ``lock``,
``torque_off``, ``recovering``) and, for reading, ``knee_deg``, ``knee_desired_deg``,
``tg_knee_angle_deg`` and ``thigh_deg``. The knee torque is stored once, ``torque_nm``
(N·m, flexion positive; a ``knee_torque_flexion_nm`` copy of it was dropped, issue 22).
"""

from __future__ import annotations

import math
import os
import queue
import struct
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from kneectl._io import sync_file, sync_folder, temporary_path
from kneectl.devices.device import Command, SensorFrame
from kneectl.recognition.portion import Portion
from kneectl.runtime.safety import SAFE_MODE_LABELS

# (name, arrow type) of the numeric block, in row order
COLUMNS: tuple[tuple[str, str], ...] = (
    ("t", "f8"),
    ("pressure_1", "f8"), ("pressure_2", "f8"), ("pressure_3", "f8"), ("pressure_4", "f8"),
    ("pressure_seq", "i8"),
    ("knee_angle_rad", "f8"), ("knee_velocity_rad_s", "f8"), ("knee_moment_nm", "f8"),
    ("motor_torque_nm", "f8"), ("motor_current_a", "f8"), ("grf_vertical_n", "f8"),
    ("thigh_angle_rad", "f8"), ("gyro_thigh_rad_s", "f8"), ("gyro_shank_sound_rad_s", "f8"),
    ("pressure_t", "f8"), ("supervised_compute_s", "f8"),
    ("torque_nm", "f8"), ("setpoint_rad", "f8"), ("tg_angle_rad", "f8"),
    ("feedforward_nm", "f8"), ("safe", "b"), ("safe_mode", "i1"), ("brake", "b"),
    ("portion_code", "i1"), ("phase", "i8"), ("tg_phase", "i4"), ("cycle_fraction", "f8"),
    ("stride_s", "f8"), ("walking", "b"), ("contact", "b"), ("contact_other", "b"),
    ("cadence_steps_per_min", "f8"), ("gait_seq", "i8"), ("engaged", "b"),
    ("compute_us", "f8"), ("late_us", "f8"), ("deadline_miss", "b"),
    ("knee_true_rad", "f8"),
)
NAMES = tuple(c for c, _ in COLUMNS)
INPUT_COLUMNS = NAMES[:16]  # the SensorFrame's fields, in its order
DECISION_COLUMNS = ("torque_nm", "setpoint_rad", "tg_angle_rad", "feedforward_nm", "safe",
                    "safe_mode", "brake",
                    "portion_code", "phase", "tg_phase", "cycle_fraction", "stride_s", "walking",
                    "contact", "contact_other", "cadence_steps_per_min", "gait_seq", "engaged")
_NCOL = len(COLUMNS)
# one row packed straight into the block's bytes (:meth:`RunLog.record`): ~1.7 us against ~4 us
# for building :func:`row`'s tuple and assigning it to a NumPy row (every value goes through
# the same C double conversion, so the bytes are the same)
_ROW = struct.Struct(f"{_NCOL}d")
_PORTION_NAMES = [p.name for p in sorted(Portion, key=int)]
_MODES = SAFE_MODE_LABELS


def row(frame: SensorFrame, cmd: Command, compute_s: float, late_s: float, miss: bool,
        supervised_compute_s: float, knee_true_rad: float = math.nan) -> tuple[float, ...]:
    """One period's log row (the order of :data:`COLUMNS`)."""
    p = frame.pressures
    g = cmd.gait
    return (frame.t, p[0], p[1], p[2], p[3], frame.pressure_seq, frame.knee_angle_rad,
            frame.knee_velocity_rad_s, frame.knee_moment_nm, frame.motor_torque_nm,
            frame.motor_current_a, frame.grf_vertical_n, frame.thigh_angle_rad,
            frame.gyro_thigh_rad_s, frame.gyro_shank_sound_rad_s, frame.pressure_t,
            supervised_compute_s,
            cmd.torque_nm, cmd.setpoint_rad, cmd.tg_angle_rad, cmd.feedforward_nm,
            cmd.safe_state, cmd.safe_mode, cmd.brake, g.portion, g.phase, g.tg_phase,
            g.cycle_fraction, g.stride_s, g.walking, g.contact, g.contact_other,
            g.cadence_steps_per_min, g.seq,
            g.engaged, compute_s * 1e6, late_s * 1e6, miss, knee_true_rad)


def _table(block: np.ndarray) -> Any:
    import pyarrow as pa

    cols: dict[str, Any] = {}
    for j, (name, kind) in enumerate(COLUMNS):
        v = block[:, j]
        if kind == "b":
            cols[name] = v != 0.0
        elif kind.startswith("i"):
            cols[name] = v.astype({"i1": np.int8, "i4": np.int32, "i8": np.int64}[kind])
        else:
            cols[name] = v
    code = block[:, NAMES.index("portion_code")].astype(np.int64)
    cols["portion"] = pa.array(np.array(_PORTION_NAMES, dtype=object)[code].tolist(),
                               pa.string())
    mode = block[:, NAMES.index("safe_mode")].astype(np.int64)
    cols["safe_state"] = pa.array(np.array(_MODES, dtype=object)[mode].tolist(), pa.string())
    cols["knee_deg"] = np.degrees(block[:, NAMES.index("knee_angle_rad")])
    cols["knee_desired_deg"] = np.degrees(block[:, NAMES.index("setpoint_rad")])
    cols["tg_knee_angle_deg"] = np.degrees(block[:, NAMES.index("tg_angle_rad")])
    cols["thigh_deg"] = np.degrees(block[:, NAMES.index("thigh_angle_rad")])
    return pa.table(cols)


def _write_options() -> Any:
    import pyarrow as pa

    return pa.ipc.IpcWriteOptions(compression="zstd" if pa.Codec.is_available("zstd") else None)


class TailState:
    """Where :meth:`RunLog.tail` last read: the block object and its first row index."""

    __slots__ = ("block", "start")

    def __init__(self, block: np.ndarray, start: int) -> None:
        self.block = block
        self.start = start


class RunLog:
    """Incremental log of a run in ``out_dir`` (see the module docstring).

    Parameters
    ----------
    out_dir : Path
    batch_rows : int
        Rows per block.
    flush_s : float
        Longest time (s, wall clock) a row waits before it is written.
    """

    def __init__(self, out_dir: Path, batch_rows: int = 1000, flush_s: float = 0.5) -> None:
        import pyarrow as pa  # fail now, not in the writer thread

        # the first block's work once here, before the loop, into memory: pyarrow's lazy
        # imports and the codec's set-up held the interpreter for tens of ms in the writer
        # thread at the first flush, and a real-time loop missed its deadlines meanwhile
        # (loop_overrun at 0.5 s of every --realtime run)
        warm = _table(np.zeros((1, _NCOL)))
        with pa.ipc.new_stream(pa.BufferOutputStream(), warm.schema,
                               options=_write_options()) as w:
            w.write_table(warm)

        self.dir = out_dir
        self.stream_path = out_dir / "loop.arrows"
        self.parquet_path = out_dir / "loop.parquet"
        self.batch_rows = batch_rows
        self.flush_s = flush_s
        self.rows = 0
        self._block = np.empty((batch_rows, _NCOL))
        self._bytes = self._block.data.cast("B")
        self._n = 0
        # the row index of the block's first row, and a generation count that a flush makes
        # odd while it swaps the block and even again after: :meth:`tail` reads the block
        # from another thread without a lock (the loop pays two additions per flush)
        self._block_start = 0
        self._gen = 0
        self._last_block: tuple[np.ndarray, int, int] | None = None
        self._last_flush = time.perf_counter()
        # bounded: when the disk falls behind (a --fast run makes rows faster than they can be
        # written), the loop waits for it instead of holding the log in memory
        self._q: queue.Queue[np.ndarray | None] = queue.Queue(maxsize=4)
        self._error: BaseException | None = None
        self._sink: Any = None
        self._writer: Any = None
        self._thread = threading.Thread(target=self._work, name="kneectl-log", daemon=True)
        self._thread.start()
        self._closed = False

    def append(self, values: tuple[float, ...], now: float) -> None:
        """Add one row; ``now`` is the loop's clock (s) for the flush interval."""
        n = self._n
        self._block[n] = values
        self._n = n = n + 1
        self.rows += 1
        if n == self.batch_rows or now - self._last_flush >= self.flush_s:
            self.flush(now)

    def record(self, frame: SensorFrame, cmd: Command, compute_s: float, late_s: float,
               miss: bool, supervised_compute_s: float, knee_true_rad: float,
               now: float) -> None:
        """Add one period's row (the values of :func:`row`, packed straight into the block
        without building the tuple; the per-period call of the loop); ``now`` as for
        :meth:`append`."""
        n = self._n
        _ROW.pack_into(self._bytes, n * _ROW.size, frame[0], *frame[1], *frame[2:],
                       supervised_compute_s, *cmd[1:6], cmd[8], cmd[7], *cmd[6],
                       compute_s * 1e6, late_s * 1e6, miss, knee_true_rad)
        self._n = n = n + 1
        self.rows += 1
        if n == self.batch_rows or now - self._last_flush >= self.flush_s:
            self.flush(now)

    def flush(self, now: float | None = None) -> None:
        """Hand the buffered rows to the writer thread."""
        if self._error is not None:
            raise OSError(f"{self.stream_path}: writing the log failed: {self._error}")
        if self._n:
            self._gen += 1
            self._q.put(self._block[:self._n])
            self._last_block = (self._block, self._block_start, self._n)
            self._block_start += self._n
            self._n = 0
            self._block = np.empty((self.batch_rows, _NCOL))
            self._bytes = self._block.data.cast("B")
            self._gen += 1
        self._last_flush = time.perf_counter() if now is None else now

    def tail(self, since: int, previous: TailState | None = None
             ) -> tuple[int, np.ndarray, TailState | None]:
        """The rows from row index ``since`` on that are still in memory, read from another
        thread while the loop runs (a live view: :mod:`kneectl.dashboard`).

        Returns ``(first, rows, state)``: the index of the first row returned (> ``since``
        when rows were flushed before they were read: a gap), a copy of the rows (the order
        of :data:`COLUMNS`) and the state to pass as ``previous`` next time. With
        ``previous``, the rows of the block that a single flush handed to the writer since
        the last call are returned too, so a reader polling faster than the log flushes
        sees every row. No lock: the loop thread only writes a row before it counts it, and
        the block swap of :meth:`flush` is bracketed by a generation count (a seqlock).
        """
        for _ in range(100):
            g = self._gen
            if g & 1:
                time.sleep(0)
                continue
            block, start, n, last = self._block, self._block_start, self._n, self._last_block
            if self._gen == g:
                break
        else:  # pragma: no cover - a flush cannot take 100 switches
            return since, np.empty((0, _NCOL)), previous
        parts = []
        first = max(since, start)
        if (since < start and previous is not None and last is not None
                and last[0] is previous.block and since >= last[1]):
            # the block read last time was flushed since, and it was the only one: its rest
            parts.append(last[0][since - last[1]:last[2]])
            first = since
        parts.append(block[first - start if first >= start else 0:n])
        rows = parts[0].copy() if len(parts) == 1 else np.concatenate(parts)
        return first, rows, TailState(block, start)

    def _work(self) -> None:
        import pyarrow as pa

        while True:
            block = self._q.get()
            if block is None:
                return
            if self._error is not None:
                continue
            try:
                table = _table(block)
                if self._writer is None:
                    self._sink = pa.OSFile(str(self.stream_path), "wb")
                    self._writer = pa.ipc.new_stream(self._sink, table.schema,
                                                     options=_write_options())
                self._writer.write_table(table)
                self._sink.flush()
            except BaseException as exc:  # reported by the next flush/close
                self._error = exc

    def close(self) -> Path | None:
        """Write what is buffered, stop the thread, convert to ``loop.parquet``."""
        if self._closed:
            return self.parquet_path if self.parquet_path.exists() else None
        self._closed = True
        try:
            self.flush()
        finally:
            self._q.put(None)
            self._thread.join()
        if self._writer is not None:
            self._writer.close()
            self._sink.close()
        if self._error is not None:
            raise OSError(f"{self.stream_path}: writing the log failed: {self._error}")
        if self._writer is None:
            return None
        return self._convert()

    def _convert(self) -> Path:
        import pyarrow as pa
        import pyarrow.parquet as pq

        tmp = temporary_path(self.parquet_path)
        with pa.OSFile(str(self.stream_path)) as src:  # not mapped: its pages were RSS
            reader = pa.ipc.open_stream(src)
            with pq.ParquetWriter(str(tmp), reader.schema) as w:
                # row groups of ROW_GROUP_ROWS periods: one per stream batch (a second at
                # most) made an hour's file 3 600+ row groups whose metadata alone is read
                # whole; the readers (:func:`iter_log`) take one group at a time
                pending: list[Any] = []
                n = 0
                for batch in reader:
                    pending.append(batch)
                    n += batch.num_rows
                    if n >= ROW_GROUP_ROWS:
                        w.write_table(pa.Table.from_batches(pending), row_group_size=n)
                        pending, n = [], 0
                if pending:
                    w.write_table(pa.Table.from_batches(pending), row_group_size=n)
        sync_file(tmp)  # on the disk before it replaces anything (as atomic_write_bytes)
        os.replace(tmp, self.parquet_path)
        sync_folder(self.parquet_path.parent)
        self.stream_path.unlink()
        return self.parquet_path


ROW_GROUP_ROWS = 65536
"""Control periods per row group of ``loop.parquet`` (about 24 MB of the log's columns): what
a reader of the log holds at a time (:func:`iter_log`)."""


def iter_log(out_dir: Path, columns: list[str] | tuple[str, ...]
             ) -> Iterator[dict[str, np.ndarray]]:
    """The log of a run (as :func:`read_log`: ``loop.parquet``, else what ``loop.arrows``
    holds) in chunks of consecutive rows, ``columns`` only, as NumPy arrays: bounded memory
    whatever the run's length (a row group of ``loop.parquet`` or a batch of the stream at a
    time; an older log's small row groups are read :data:`ROW_GROUP_ROWS` rows at a time)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols = list(columns)

    def arrays(batch: Any) -> dict[str, np.ndarray]:
        return {n: batch.column(n).to_numpy(zero_copy_only=False) for n in cols}

    if (out_dir / "loop.parquet").exists():
        # pre_buffer off: it had read every row group ahead (the whole file in memory)
        f = pq.ParquetFile(out_dir / "loop.parquet", pre_buffer=False)
        try:
            for batch in f.iter_batches(batch_size=ROW_GROUP_ROWS, columns=cols,
                                        use_threads=False):
                yield arrays(batch)
        finally:
            f.close()
        return
    with pa.OSFile(str(out_dir / "loop.arrows")) as src:
        reader = pa.ipc.open_stream(src)
        while True:
            try:
                b = reader.read_next_batch()
            except StopIteration:
                return
            except (pa.ArrowInvalid, OSError):
                return  # a batch cut short by a hard kill: everything before it is kept
            yield arrays(b.select(cols))


def read_log(out_dir: Path) -> Any:
    """The log of a run as a pyarrow Table: ``loop.parquet``, or what the stream holds of an
    interrupted one (``loop.arrows``)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    if (out_dir / "loop.parquet").exists():
        return pq.read_table(out_dir / "loop.parquet")
    batches = []
    with pa.OSFile(str(out_dir / "loop.arrows")) as src:
        reader = pa.ipc.open_stream(src)
        schema = reader.schema
        try:
            for b in reader:
                batches.append(b)
        except (pa.ArrowInvalid, OSError):
            pass  # a batch cut short by a hard kill: everything before it is kept
    return pa.Table.from_batches(batches, schema)


def nan_to_none(v: float) -> float | None:
    return None if isinstance(v, float) and math.isnan(v) else v


class Thinned:
    """Every ``every``-th row of a stream of column chunks, plus its last row: at most
    ``capacity + 1`` rows held whatever the stream's length (``every`` = 1, 2, 4, ...: doubled
    whenever more than ``capacity`` rows would be held, keeping every other held row). A
    stream of ``capacity`` rows or fewer is kept whole; for the plots of a run read back from
    its log (:func:`iter_log`)."""

    def __init__(self, capacity: int) -> None:
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, not {capacity}")
        self.capacity = capacity
        self.every = 1
        self.rows = 0  # rows seen
        self._held = 0
        self._parts: dict[str, list[np.ndarray]] = {}
        self._last: dict[str, np.ndarray] = {}

    def add(self, cols: dict[str, np.ndarray]) -> None:
        """The next rows (the same columns every time; equal lengths)."""
        if not self._parts:
            self._parts = {k: [] for k in cols}
        m = len(next(iter(cols.values()))) if cols else 0
        if not m:
            return
        first = (-self.rows) % self.every
        for k, v in cols.items():
            self._parts[k].append(np.array(v[first::self.every]))
        self._last = {k: np.array(v[-1:]) for k, v in cols.items()}
        self._held += len(range(first, m, self.every))
        self.rows += m
        while self._held > self.capacity:
            # the held rows are the multiples of ``every``: every other one is a multiple of
            # twice that
            for k, parts in self._parts.items():
                self._parts[k] = [np.concatenate(parts)[::2]]
            self._held = (self._held + 1) // 2
            self.every *= 2

    def arrays(self, names: tuple[str, ...] | list[str] = ()) -> dict[str, np.ndarray]:
        """The rows held, the stream's last one included (``names``: the columns when none
        were added)."""
        if not self._parts:
            return {k: np.empty(0) for k in names}
        out = {k: np.concatenate(v) for k, v in self._parts.items()}
        if self.rows and (self.rows - 1) % self.every:
            out = {k: np.concatenate((v, self._last[k])) for k, v in out.items()}
        return out
