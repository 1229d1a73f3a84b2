"""``kneectl evaluate``: many recordings at once, in parallel with Dask.

Every recording found (folders searched recursively, globs expanded) is one task: the PRM over
the recording (``mode="recognize"``), plus the Trajectory Generator (``"trajectory"``) or the
closed loop (``"loop"``: walking leg where the file has both feet's total force, else the knee
rig). Each task returns one row; a failing file gives a row with its one-line error, never
stops the others. Rows go to one Parquet table (:func:`write_evaluation`).

Scheduling: ``workers=0`` runs the tasks in this process one after the other; otherwise a Dask
``LocalCluster`` of ``workers`` single-threaded processes (the PRM holds the GIL: threads would
not help), or an existing cluster given by its scheduler address. Tasks are independent and
read their file themselves, so nothing but a path goes to a worker and one row comes back: on a
cluster the files must be visible to every worker at the same path (a shared file system).
"""

from __future__ import annotations

import contextlib
import glob
import json
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from kneectl.errors import InputError, KneectlError
from kneectl.evaluation.references import score_columns

if TYPE_CHECKING:
    from kneectl.runtime.loop import StopRequest

MODES = ("recognize", "trajectory", "loop")
SUFFIXES = (".txt", ".hea", ".csv", ".parquet", ".pq", ".c3d")
LOOP_COLUMNS = ("buckled", "knee_max_flexion_under_load_deg",
                "knee_max_flexion_while_flexing_under_load_deg",
                "knee_held_flexed_under_load_s", "swings",
                "knee_swing_peak_flexion_median_deg")


def _wfdb_signals_present(hea: Path) -> bool:
    try:
        lines = [ln for ln in hea.read_text(errors="replace").splitlines()
                 if ln.strip() and not ln.startswith("#")]
    except OSError:
        return False
    files = {ln.split()[0] for ln in lines[1:] if ln.split()}
    return bool(files) and all((hea.parent / f).exists() for f in files)


def _is_recording(f: Path) -> bool:
    from kneectl.sensing.sources import detect_format

    if f.suffix.lower() == ".hea":
        return _wfdb_signals_present(f)
    try:
        fmt = detect_format(f)
        if fmt == "csv":  # a frame table: its header names the time column
            with f.open("rb") as fh:
                head = fh.readline().decode("utf-8", "replace").strip().split(",")
            return bool({"t", "t_s", "t_ms"} & {h.strip() for h in head})
        if fmt == "parquet":
            import pyarrow.parquet as pq

            names = set(pq.read_schema(f).names)
            return bool({"t", "t_s", "t_ms"} & names)
    except (KneectlError, OSError, ValueError):
        return False
    except Exception:  # pyarrow's errors on a file that is not Parquet
        return False
    return True


def scan_recordings(paths: Iterable[str | Path]) -> tuple[list[Path], list[tuple[Path, str]]]:
    """The recordings named by ``paths`` (files, folders searched recursively, globs) and every
    file skipped with its reason. A file named explicitly is always included (it fails in its
    row if it cannot be read); in folders only files kneectl recognizes as recordings are
    taken: a file with a recording's suffix (:data:`SUFFIXES`) that is not one (a WFDB header
    without its signal files, a README.txt) is skipped and named; other files (a WFDB record's
    .dat, a .ts annotation) are not candidates."""
    found: dict[Path, None] = {}
    skipped: dict[Path, str] = {}
    for raw in paths:
        s = str(raw)
        if any(ch in s for ch in "*?["):
            matches = [Path(m) for m in sorted(glob.glob(s, recursive=True))]
            if not matches:
                raise InputError(f"{s}: the pattern matches no file")
            cands = [m for m in matches if m.is_file()]
            explicit = False
        else:
            p = Path(s)
            if not p.exists():
                raise InputError(f"{p}: no such file or folder")
            explicit = p.is_file()
            cands = [p] if explicit else sorted(q for q in p.rglob("*") if q.is_file())
        for f in cands:
            if explicit or (f.suffix.lower() in SUFFIXES and _is_recording(f)):
                found[f] = None
            elif f.suffix.lower() in SUFFIXES:
                skipped[f] = SKIP_REASON_HEA if f.suffix.lower() == ".hea" else SKIP_REASON
    return list(found), [(f, r) for f, r in skipped.items() if f not in found]


SKIP_REASON_HEA = "a WFDB header without its signal files"
SKIP_REASON = "not a recording"


def skip_notes(skipped: list[tuple[Path, str]]) -> list[str]:
    """The skipped files counted by kind (``"21 .txt files that are not recordings"``)."""
    counts: dict[str, int] = {}
    for f, reason in skipped:
        kind = ("WFDB headers without their signal files" if reason == SKIP_REASON_HEA
                else f"{f.suffix.lower()} files that are not recordings")
        counts[kind] = counts.get(kind, 0) + 1
    return [f"{n} {k}" for k, n in sorted(counts.items())]


def find_recordings(paths: Iterable[str | Path]) -> tuple[list[Path], list[str]]:
    """:func:`scan_recordings` with the skipped files counted by kind (:func:`skip_notes`)."""
    files, skipped = scan_recordings(paths)
    return files, skip_notes(skipped)


def _r(v: Any, nd: int = 3) -> float | None:
    if v is None:
        return None
    v = float(v)
    return None if not np.isfinite(v) else round(v, nd)


def evaluate_one(path: str, mode: str = "recognize", nan_policy: str = "hold",
                 time_unit: str = "s", mass_kg: float | None = None,
                 side: str | None = None) -> dict[str, Any]:
    """One recording's row (see the module docstring); never raises. ``mass_kg``, ``side``:
    the body mass and prosthetic side of the trajectory and loop modes (default: the file's
    mass or 70 kg, prm.toml's side)."""
    t0 = time.perf_counter()
    row: dict[str, Any] = {"path": str(path), "ok": False, "error": None}
    try:
        from kneectl.apps.plots import stride_stats
        from kneectl.apps.recognize import summary
        from kneectl.runtime.recognition import run_recognition

        run = run_recognition(path, nan_policy="error" if nan_policy == "error" else "hold",
                              time_unit=time_unit)
        s = summary(run)
        st = stride_stats(run)
        row.update({
            "format": s["format"], "layout": s["layout"], "duration_s": s["duration_s"],
            "sampling_rate_hz": s["sampling_rate_hz"],
            "cadence_steps_per_min": s["cadence_steps_per_min"],
            "heel_strikes_left": s["strides"]["left"]["heel_strikes"],
            "heel_strikes_right": s["strides"]["right"]["heel_strikes"],
            "toe_offs_left": s["toe_offs"]["left"], "toe_offs_right": s["toe_offs"]["right"],
            "strides_left": st["left"]["stride"]["n"], "strides_right": st["right"]["stride"]["n"],
            "stride_time_left_s": st["left"]["stride"]["mean_s"],
            "stride_time_right_s": st["right"]["stride"]["mean_s"],
            "stance_time_left_s": st["left"]["stance"]["mean_s"],
            "stance_time_right_s": st["right"]["stance"]["mean_s"],
            "stride_symmetry_index_percent": st["symmetry_index_percent"]["stride"],
            "stance_symmetry_index_percent": st["symmetry_index_percent"]["stance"],
            "calibration": s["calibration"]["method"],
            "seconds_per_portion": json.dumps(s["seconds_per_portion"]),
            "unavailable_events": len(s["unavailable_events"]),
            "warnings": " | ".join(s["warnings"]),
        })
        row.update(score_columns(Path(path), run))
        if mode == "trajectory":
            from kneectl.apps.trajectory import run_trajectory

            tr = run_trajectory(Path(path), None, side or run.config.prosthetic_side, None,
                                None, time_unit=time_unit)
            a = tr.out["knee_angle_deg"]
            row["tg_knee_angle_range_deg"] = _r(np.nanmax(a) - np.nanmin(a), 2)
        elif mode == "loop":
            from kneectl.evaluation.closed_loop import run_closed_loop
            from kneectl.recognition.config import load_prm_config

            ch = run.recording.channels
            leg = "walking" if {"L_total", "R_total"} <= set(ch) else "rig"
            prm = load_prm_config()
            if side is not None:
                prm = prm.model_copy(update={"prosthetic_side": side})
            _, ls = run_closed_loop(Path(path), mass_kg, None, leg=leg, prm=prm,
                                    time_unit=time_unit,
                                    nan_policy="error" if nan_policy == "error" else "hold")
            row.update({"loop_leg": leg, "prosthetic_side": ls.get("prosthetic_side"),
                        "body_mass_kg": ls.get("body_mass_kg"),
                        "knee_rms_error_deg": ls["knee_rms_error_deg"],
                        "faults": len(ls["faults"]), "safe_state_s": ls["safe_state_s"],
                        **{k: ls[k] for k in LOOP_COLUMNS}})
        row["ok"] = True
    except KneectlError as exc:
        row["error"] = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    except Exception as exc:  # a bug on one file must not stop the others: recorded
        msg = str(exc).splitlines()[0] if str(exc) else ""
        row["error"] = f"internal error: {type(exc).__name__}: {msg}"
    row["wall_s"] = round(time.perf_counter() - t0, 3)
    return row


def evaluate(files: list[Path], mode: str = "recognize", workers: int = 2,
             scheduler: str | None = None,
             progress: Callable[[dict[str, Any]], None] | None = None,
             nan_policy: str = "hold", time_unit: str = "s", mass_kg: float | None = None,
             side: str | None = None, stop: StopRequest | None = None) -> list[dict[str, Any]]:
    """Rows for ``files`` in their order (see the module docstring for scheduling).

    On a cluster, SIGINT and SIGTERM (main thread) only set a flag while the cluster starts,
    runs and stops: the pending tasks are cancelled, the client and the local cluster closed and
    every worker process reaped (:func:`_shutdown`) before ``KeyboardInterrupt`` (SIGINT) or
    :class:`~kneectl.errors.Terminated` (SIGTERM) is raised - never in the middle of Dask's own
    start or shutdown, which left tracebacks and orphaned workers (issue 21). Serially a signal
    interrupts at once (nothing to clean up) unless ``stop`` is given.

    ``stop``: a flag the caller's own signal handlers set (``kneectl evaluate`` holds them over
    the whole command, :func:`kneectl.runtime.session.stop_on_signals`): once it is set no
    further file is started, no cluster started, and the same exception is raised; serially
    the file being evaluated ends first (its closed loop, ``--mode loop``, stops at its next
    period), and its row is dropped."""
    if mode not in MODES:
        raise InputError(f"unknown mode '{mode}' (known: {', '.join(MODES)})")
    rows: dict[str, dict[str, Any]] = {}
    if workers == 0 and scheduler is None:
        for f in files:
            if stop is not None and stop.reason:
                stop.raise_as_signal()
            rows[str(f)] = evaluate_one(str(f), mode, nan_policy, time_unit, mass_kg, side)
            if progress is not None:
                progress(rows[str(f)])
        if stop is not None and stop.reason:
            stop.raise_as_signal()
        return [rows[str(f)] for f in files]
    if stop is not None and stop.reason:  # before Dask is even imported
        stop.raise_as_signal()
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise InputError("parallel evaluation needs dask and distributed (pip install "
                         "'kneectl[parallel]'), or use --workers 0") from None
    import logging
    import warnings

    from kneectl.runtime.loop import StopRequest
    from kneectl.runtime.session import stop_on_signals

    if stop is None:
        stop = StopRequest()
    cluster = None
    client = None
    futures: dict[Any, str] = {}
    with stop_on_signals(stop), _quiet_distributed():
        try:
            if scheduler is not None:
                check_scheduler(scheduler, stop=stop)
                try:
                    client = Client(scheduler, timeout=f"{CONNECT_TIMEOUT_S:g}s")
                except Exception as exc:
                    msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
                    raise InputError(f"--scheduler {scheduler}: cannot connect ({msg})") from None
            elif not stop.reason:
                with warnings.catch_warnings():  # "port 8787 in use": no dashboard is wanted
                    warnings.simplefilter("ignore")
                    # CRITICAL: a worker's failure is its row's error; at shutdown the workers
                    # log the scheduler's closed connection (CommClosedError) as an ERROR
                    cluster = LocalCluster(n_workers=workers, threads_per_worker=1,
                                           processes=True, dashboard_address=None,
                                           silence_logs=logging.CRITICAL,
                                           preload=[__name__])
            if cluster is not None and not stop.reason:
                client = Client(cluster)
            if client is not None and not stop.reason:
                futures = {client.submit(evaluate_one, str(f), mode, nan_policy, time_unit,
                                         mass_kg, side, pure=False): str(f) for f in files}
            pending = dict(futures)
            while pending and not stop.reason:
                done = [fut for fut in pending if fut.done()]
                if not done:
                    time.sleep(POLL_S)
                    continue
                for fut in done:
                    p = pending.pop(fut)
                    try:
                        row = fut.result()
                    except Exception as exc:  # the worker died (memory, signal): that file fails
                        row = {"path": p, "ok": False,
                               "error": f"worker failed: {type(exc).__name__}: {exc}"}
                    rows[p] = row
                    if progress is not None:
                        progress(row)
        finally:
            _shutdown(client, cluster, [f for f in futures if not f.done()])
    if stop.reason:
        stop.raise_as_signal()
    return [rows[str(f)] for f in files]


POLL_S = 0.05
CLOSE_TIMEOUT_S = 20.0


@contextlib.contextmanager
def _quiet_distributed() -> Iterator[None]:
    """distributed's loggers in this process held at CRITICAL from the cluster's start until it
    is shut down. ``LocalCluster(silence_logs=...)`` lowers only its handlers' levels, and only
    while the cluster is open: a signal to the whole process group killed the workers, the
    scheduler's send to one of them then logged ``Batched Comm Closed`` with a
    ``CommClosedError`` traceback at INFO during the shutdown (seen under load, 1 run in ~20).
    A worker's failure is its row's error; nothing of distributed's is the user's to read."""
    import logging

    # the package's logger and every child given a level of its own (dask's logging config
    # sets some, e.g. distributed.client); the others inherit
    names = ["distributed", *(n for n, lg in logging.root.manager.loggerDict.items()
                              if n.startswith("distributed.") and isinstance(lg, logging.Logger)
                              and lg.level != logging.NOTSET)]
    old = {n: logging.getLogger(n).level for n in names}
    for n in names:
        logging.getLogger(n).setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        for n, level in old.items():
            logging.getLogger(n).setLevel(level)


def dask_setup(worker: Any) -> None:
    """Worker preload (``LocalCluster(preload=[this module])``): a worker ignores SIGINT. A
    Ctrl-C in a terminal reaches the whole process group; the parent then stops the cluster
    itself, and workers dying of KeyboardInterrupt mid-task only printed tracebacks."""
    import signal
    import threading

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def _shutdown(client: Any, cluster: Any, pending: list[Any]) -> None:
    """Cancel ``pending``, close ``client`` and ``cluster`` and reap every child process this
    process started (worker processes, multiprocessing's resource tracker): a child left to
    exit after its parent becomes a defunct process where init does not reap orphans."""
    import contextlib
    import multiprocessing

    if client is not None:
        if pending:
            with contextlib.suppress(Exception):
                client.cancel(pending, force=True)
        with contextlib.suppress(Exception):
            client.close(timeout=CLOSE_TIMEOUT_S)
    if cluster is not None:
        with contextlib.suppress(Exception):
            cluster.close(timeout=CLOSE_TIMEOUT_S)
    deadline = time.monotonic() + CLOSE_TIMEOUT_S
    for proc in multiprocessing.active_children():  # joins the finished ones (no zombie)
        proc.join(max(0.0, deadline - time.monotonic()))
        if proc.is_alive():
            proc.terminate()
            proc.join(5.0)
        if proc.is_alive():
            proc.kill()
            proc.join(5.0)
    with contextlib.suppress(Exception):  # restarted on demand by the next cluster
        from multiprocessing import resource_tracker

        resource_tracker._resource_tracker._stop()  # type: ignore[attr-defined]


CONNECT_TIMEOUT_S = 10.0
SCHEMES = ("tcp", "tls", "inproc", "ucx", "ws", "wss")


def check_scheduler(address: str, timeout_s: float = CONNECT_TIMEOUT_S,
                    stop: StopRequest | None = None) -> dict[str, Any]:
    """The identity of the Dask scheduler at ``address``, or a one-line :class:`InputError`:
    a malformed address, nothing answering within ``timeout_s`` (a silent peer would make
    ``Client`` wait for ever), or a peer that is not a Dask scheduler (an HTTP server's reply
    read as a Dask frame). ``stop``: once set (a signal while waiting), the wait ends within
    :data:`POLL_S` with its exception (``KeyboardInterrupt`` / ``Terminated``)."""
    import asyncio
    import re

    if address.startswith("inproc://"):  # this process's own cluster: nothing to probe
        return {"type": "Scheduler", "address": address}
    m = re.fullmatch(r"(?:(?P<scheme>[a-z]+)://)?(?P<host>\[[^\]]+\]|[^:/\s]+)(?::(?P<port>\d+))?",
                     address.strip())
    if m is None or m["scheme"] not in (None, *SCHEMES) or m["port"] is None:
        raise InputError(f"--scheduler {address}: not a Dask scheduler address "
                         f"(SCHEME://HOST:PORT, e.g. tcp://10.0.0.5:8786; schemes: "
                         f"{', '.join(SCHEMES)})")

    async def identity() -> Any:
        from distributed.core import rpc

        r = rpc(address, timeout=timeout_s / 2)
        try:
            return await r.identity()
        finally:
            await r.close_rpc()

    stopped = object()

    async def watched() -> Any:
        task = asyncio.ensure_future(identity())
        while not task.done():
            if stop is not None and stop.reason:
                task.cancel()
                with contextlib.suppress(BaseException):
                    await task
                return stopped
            await asyncio.wait({task}, timeout=POLL_S)
        return task.result()

    try:
        ident = asyncio.run(asyncio.wait_for(watched(), timeout_s))
    except (TimeoutError, OSError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else f"no answer in {timeout_s:g} s"
        raise InputError(f"--scheduler {address}: cannot connect ({msg})") from None
    except Exception as exc:  # a peer speaking another protocol: garbage frames (MemoryError)
        raise InputError(f"--scheduler {address}: the peer is not a Dask scheduler "
                         f"({type(exc).__name__})") from None
    if ident is stopped:
        assert stop is not None
        stop.raise_as_signal()
    if not isinstance(ident, dict) or ident.get("type") != "Scheduler":
        raise InputError(f"--scheduler {address}: the peer is not a Dask scheduler "
                         f"(identity {str(ident)[:60]})")
    return ident


def evaluation_table(rows: list[dict[str, Any]]) -> Any:
    """The rows as a pyarrow table (every column present in every row; None where absent)."""
    import pyarrow as pa

    cols: dict[str, None] = {}
    for r in rows:
        for k in r:
            cols.setdefault(k, None)
    table = pa.table({k: [r.get(k) for r in rows] for k in cols})
    meta = {b"kneectl.units": b"s, steps/min, deg, % (symmetry index); seconds_per_portion "
                              b"is JSON {portion: s}"}
    return table.replace_schema_metadata(meta)


LENGTH_CLASSES = ((15.0, "trial < 15 s"), (60.0, "15 s-1 min"), (180.0, "1-3 min"),
                  (600.0, "3-10 min"), (float("inf"), "> 10 min"))


def dataset_of(path: Path, root: Path) -> str:
    """The dataset folder of ``path``: its first folder below ``root`` (the files' common
    folder), else ``root`` itself; a PhysioNet ``raw`` folder stands for its parent."""
    rel = path.relative_to(root).parts
    folder = root / rel[0] if len(rel) > 1 else root
    return folder.parent.name if folder.name.lower() == "raw" else folder.name


def kind_of(row: dict[str, Any]) -> str:
    """A row's kind: format, length class (:data:`LENGTH_CLASSES`) and trial type (a file name's
    leading word before ``_``, biomechZoo's ``Turn_``/``Straight_``/``Static_``)."""
    import re

    dur = row.get("duration_s")
    m = re.match(r"([A-Za-z]+)_", Path(str(row["path"])).name)
    if dur is None or row.get("format") is None:
        return ", ".join(["not read"] + ([m[1]] if m else []))
    length = next(lab for lim, lab in LENGTH_CLASSES if dur < lim)
    return ", ".join([str(row["format"]), length] + ([m[1]] if m else []))


def groups(rows: list[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    """Rows by group ``dataset / kind`` (one summary line each), in first-seen order."""
    import os

    paths = [Path(str(r["path"])).resolve() for r in rows]
    if not paths:
        return {}
    root = Path(os.path.commonpath([p.parent for p in paths]))
    out: dict[str, list[dict[str, Any]]] = {}
    for r, p in zip(rows, paths, strict=True):
        out.setdefault(f"{dataset_of(p, root)} / {kind_of(r)}", []).append(r)
    return out


def group_scores(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """A group's pooled figures (:func:`kneectl.evaluation.events.pool` over its scored rows'
    matches), its worst record by recall and its cadence range."""
    from kneectl.evaluation.events import pool, worst
    from kneectl.evaluation.references import match_from_json

    ok = [r for r in rows if r.get("ok")]
    cad = [float(r["cadence_steps_per_min"]) for r in ok
           if r.get("cadence_steps_per_min") is not None]
    g: dict[str, Any] = {"recordings": len(rows), "ok": len(ok), "cadence": cad}
    scored = [r for r in ok if r.get("strike_match")]
    g["scored"] = len(scored)
    if not scored:
        return g
    name = {id(r): Path(str(r["path"])).stem for r in scored}
    prm = [m for r in scored if (m := match_from_json(r["strike_match"], name[id(r)]))]
    base = [m for r in scored if (m := match_from_json(r["baseline_match"], name[id(r)]))]
    g["references"] = sorted({str(r["reference"]) for r in scored})
    g["prm"], g["baseline"] = pool(prm), pool(base)
    scorable = [m for m in prm if m.n_reference and m.n_detected]
    g["worst"] = worst(scorable, "recall") if scorable else None
    err = [float(r["cadence_error_steps_per_min"]) for r in scored
           if r.get("cadence_error_steps_per_min") is not None]
    g["cadence_error"] = err
    return g


def _pct(x: float) -> str:
    return "-" if x != x else f"{100 * x:.2f} %"


def _ms(x: float) -> str:
    return "-" if x != x else f"{1000 * x:.1f}"


def group_lines(rows: list[dict[str, Any]]) -> list[str]:
    """One Markdown table row per group (see :func:`groups`)."""
    out = ["| group | recordings (ok) | scored | reference | PRM recall | PRM precision | "
           "median abs dt (ms) | worst record (recall) | baseline recall / precision | "
           "cadence (steps/min), median (range) | cadence error, median abs / largest abs "
           "(steps/min) |", "|" + "---|" * 11]
    for key, rs in groups(rows).items():
        g = group_scores(rs)
        cad = g["cadence"]
        cad_txt = (f"{np.median(cad):.1f} ({min(cad):.1f}-{max(cad):.1f})" if cad else "-")
        if not g["scored"]:
            out.append(f"| {key} | {g['recordings']} ({g['ok']}) | 0 | - | - | - | - | - | - | "
                       f"{cad_txt} | - |")
            continue
        p, b, w = g["prm"], g["baseline"], g["worst"]
        err = np.abs(g["cadence_error"])
        err_txt = f"{np.median(err):.2f} / {np.max(err):.2f}" if err.size else "-"
        w_txt = f"{w.record} ({_pct(w.recall)})" if w is not None else "-"
        out.append(
            f"| {key} | {g['recordings']} ({g['ok']}) | {g['scored']} | "
            f"{', '.join(g['references'])} | {_pct(p.recall)} | {_pct(p.precision)} | "
            f"{_ms(p.median_abs_dt_s)} | {w_txt} | {_pct(b.recall)} / {_pct(b.precision)} | "
            f"{cad_txt} | {err_txt} |")
    return out


def loop_group_lines(rows: list[dict[str, Any]]) -> list[str]:
    """The loop mode's figures, one Markdown table row per group."""
    out = ["| group | runs | buckled | largest flexion while flexing under load (deg), record "
           "| largest flexion under load (deg) | swing peak flexion, median of the runs' "
           "medians (range) (deg) | knee RMS error, median (deg) |", "|" + "---|" * 7]

    def vals(rs: list[dict[str, Any]], k: str) -> list[tuple[float, dict[str, Any]]]:
        return [(float(r[k]), r) for r in rs if r.get(k) is not None]

    for key, rs in groups(rows).items():
        ok = [r for r in rs if r.get("ok")]
        if not ok:
            continue
        flex = vals(ok, "knee_max_flexion_while_flexing_under_load_deg")
        under = vals(ok, "knee_max_flexion_under_load_deg")
        swing = [v for v, _ in vals(ok, "knee_swing_peak_flexion_median_deg")]
        rms = [v for v, _ in vals(ok, "knee_rms_error_deg")]
        fw = max(flex, key=lambda x: x[0]) if flex else None
        out.append(
            f"| {key} | {len(ok)} | {sum(bool(r.get('buckled')) for r in ok)} | "
            + (f"{fw[0]:.1f}, {Path(str(fw[1]['path'])).stem}" if fw else "-") + " | "
            + (f"{max(v for v, _ in under):.1f}" if under else "-") + " | "
            + (f"{np.median(swing):.1f} ({min(swing):.1f}-{max(swing):.1f})" if swing else "-")
            + " | " + (f"{np.median(rms):.2f}" if rms else "-") + " |")
    return out


def record_lines(rows: list[dict[str, Any]]) -> list[str]:
    """One Markdown table row per scored record."""
    out = ["| record | reference | reference strikes | recall | precision | median abs dt (ms) "
           "| cadence error (steps/min) | baseline recall / precision |", "|" + "---|" * 8]
    for r in rows:
        if not r.get("strike_match"):
            continue
        ind = "" if r.get("reference_independent") else " (PRM input)"

        def f(k: str, spec: str = ".2f", scale: float = 1.0, r: dict[str, Any] = r) -> str:
            v = r.get(k)
            return "-" if v is None else format(scale * float(v), spec)

        out.append(f"| {Path(str(r['path'])).name} | {r['reference']}{ind} | "
                   f"{r['reference_strikes']} | {f('recall', '.2f', 100)} % | "
                   f"{f('precision', '.2f', 100)} % | {f('median_abs_dt_ms', '.1f')} | "
                   f"{f('cadence_error_steps_per_min', '+.2f')} | "
                   f"{f('baseline_recall', '.2f', 100)} % / "
                   f"{f('baseline_precision', '.2f', 100)} % |")
    return out


def score_text(rows: list[dict[str, Any]]) -> list[str]:
    """The terminal's lines: each scored record, then each group's pooled figures."""
    out = []
    for r in rows:
        if not r.get("strike_match"):
            continue

        def pc(k: str, r: dict[str, Any] = r) -> str:
            return "-" if r.get(k) is None else f"{100 * float(r[k]):.2f} %"

        err = r.get("cadence_error_steps_per_min")
        dt = r.get("median_abs_dt_ms")
        out.append(f"{Path(str(r['path'])).name}: recall {pc('recall')}, precision "
                   f"{pc('precision')}, median |dt| {'-' if dt is None else f'{dt:.1f}'} ms, "
                   f"cadence error {'-' if err is None else f'{err:+.2f}'} steps/min "
                   f"({r['reference']}{'' if r.get('reference_independent') else ', PRM input'}"
                   f"; baseline {pc('baseline_recall')} / {pc('baseline_precision')})")
    for key, rs in groups(rows).items():
        g = group_scores(rs)
        if not g["scored"]:
            continue
        p, b, w = g["prm"], g["baseline"], g["worst"]
        out.append(f"{key}: {g['scored']} scored, pooled recall {_pct(p.recall)}, precision "
                   f"{_pct(p.precision)}, median |dt| {_ms(p.median_abs_dt_s)} ms; worst "
                   + (f"{w.record} ({_pct(w.recall)})" if w is not None else "-")
                   + f"; baseline {_pct(b.recall)} / {_pct(b.precision)}")
    return out


def summary_markdown(rows: list[dict[str, Any]], skipped: list[str], mode: str,
                     wall_s: float, workers: int, scheduler: str | None,
                     skipped_files: list[tuple[Path, str]] | None = None) -> str:
    from kneectl.evaluation.prm_tuning import BASELINE_THRESHOLD, MATCH_S

    ok = [r for r in rows if r.get("ok")]
    bad = [r for r in rows if not r.get("ok")]
    where = f"scheduler {scheduler}" if scheduler else (
        "serial (this process)" if workers == 0 else f"local Dask cluster, {workers} workers")
    lines = [f"# kneectl evaluate ({mode})", "",
             f"{len(rows)} recordings, {len(ok)} ok, {len(bad)} failed; {wall_s:.1f} s wall "
             f"time, {where}.", ""]
    if skipped:
        lines += [f"Skipped in folders: {', '.join(skipped)}.", ""]
    if skipped_files:
        lines += ["## Skipped", "", "| file | reason |", "|---|---|"]
        lines += [f"| {f} | {reason} |" for f, reason in skipped_files] + [""]
    if ok:
        lines += [
            "## By group", "",
            "Groups: dataset folder / format, length, trial type. Heel strikes matched "
            f"one-to-one within {1000 * MATCH_S:.0f} ms (`kneectl.evaluation.events`, as in "
            "docs/validation.md) against the reference each file carries "
            "(`kneectl.evaluation.references`); pooled over the group's scored records. "
            "Baseline: a fixed threshold on the normalized heel pressure "
            f"({BASELINE_THRESHOLD:g} of the standing total) on the same records and feet. "
            "Cadence error: the PRM's cadence minus the reference's.", ""]
        lines += group_lines(rows) + [""]
        rec = record_lines(rows)
        if len(rec) > 2:
            lines += ["## Scored records", ""] + rec + [""]
    by_fmt: dict[str, int] = {}
    for r in ok:
        by_fmt[str(r.get("format"))] = by_fmt.get(str(r.get("format")), 0) + 1
    if by_fmt:
        lines += ["| format | recordings |", "|---|---|"]
        lines += [f"| {k} | {v} |" for k, v in sorted(by_fmt.items())] + [""]
    if mode == "loop" and ok:
        from kneectl.evaluation.closed_loop import buckle_criterion

        n_b = sum(bool(r.get("buckled")) for r in ok)
        lines += ["## Closed loop by group", "",
                  f"{n_b} of {len(ok)} runs buckled (a buckle: {buckle_criterion()}).", ""]
        lines += loop_group_lines(rows) + [""]
    if bad:
        lines += ["## Failed", "", "| recording | error |", "|---|---|"]
        lines += [f"| {r['path']} | {str(r.get('error')).replace('|', '/')} |" for r in bad]
        lines.append("")
    return "\n".join(lines)


def write_evaluation(rows: list[dict[str, Any]], summary_md: str, out: Path) -> list[Path]:
    import io

    import pyarrow.parquet as pq

    from kneectl._io import atomic_write_bytes

    out.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    pq.write_table(evaluation_table(rows), buf)
    atomic_write_bytes(out / "evaluation.parquet", buf.getvalue())
    atomic_write_bytes(out / "summary.md", summary_md.encode())
    return [out / "evaluation.parquet", out / "summary.md"]
