"""One-line errors for every ``kneectl`` command, present and future.

:func:`run_app` is the console entry point's body. It wraps every command's function of the
typer app with :func:`guard_callback` (so it sees the values typer converted), builds the click
command tree and maps every exception to one line on stderr:

==============================================  =========================================  ====
exception                                       printed                                    exit
==============================================  =========================================  ====
usage error, bad option value (click)           ``kneectl CMD: error: <click's message>``  2
bad option value caught by the guard            ``... Invalid value for '--out': ...``     2
:class:`~kneectl.errors.KneectlError`           ``kneectl: error: <message>``              2
``OSError`` naming a file                       ``kneectl: error: FILE: <reason>``         2
optional package missing (``_extras``)          ``kneectl: error: ... kneectl[EXTRA]``     2
Ctrl-C (SIGINT)                                 ``kneectl: interrupted (Ctrl-C)``          130
SIGTERM                                         ``kneectl: stopped by SIGTERM``            143
anything else (a bug)                           ``kneectl: internal error: ...``           1
==============================================  =========================================  ====

``KNEECTL_DEBUG=1`` prints the traceback before the line.

The guard checks the converted values of a command's parameters before the command runs, by
value and by the parameter's name, so a new command or option gets the checks without code:

* every ``float`` must be finite (``--mass nan``, ``--inject-nan-at inf`` are refused), every
  string non-empty;
* a ``Path`` parameter declared ``writable=True`` (typer's option) is an output: a folder
  when declared ``file_okay=False`` (then it must not be an existing file), else a file
  (then, with ``dir_okay=False``, click refuses an existing folder); either way its
  nearest existing parent must be a writable folder (tests/test_cli_errors.py checks that
  every ``--out``/``--doc`` is declared so);
* every other ``Path`` (inputs, ``--table``, ``--config``) must exist and, if a file, be
  readable (opened once to be sure); a folder when declared ``file_okay=False`` (``--data``);
* no output may overwrite an input (:func:`check_overwrite`): an output that is an input, or
  an input file in the output folder under a name kneectl writes (:data:`WRITTEN_NAMES`).

An ``OSError`` or ``UnicodeDecodeError`` escaping a command is attributed to the parameter whose
path it concerns, so "File exists" after a run still names ``--out``.

The click exception classes are found through ``typer.BadParameter``'s bases: typer releases up to
0.15 use the ``click`` package, newer ones vendor it as ``typer._click``; neither is imported by
name here.
"""

from __future__ import annotations

import atexit
import contextlib
import functools
import importlib
import math
import os
import signal
import sys
import tempfile
import threading
import traceback
from collections.abc import Callable
from enum import Enum
from pathlib import Path
from typing import Any

import typer

from kneectl._extras import missing_message
from kneectl._io import WRITTEN_NAMES  # every file name a kneectl command writes
from kneectl.errors import KneectlError, Terminated

DEBUG_ENV = "KNEECTL_DEBUG"
def _click_base(name: str) -> type[BaseException]:
    for cls in typer.BadParameter.__mro__:
        if cls.__name__ == name:
            return cls
    raise RuntimeError(f"typer.BadParameter has no base class {name}")  # pragma: no cover


ClickException = _click_base("ClickException")
UsageError = _click_base("UsageError")
BadParameter = typer.BadParameter


def _debug() -> bool:
    return os.environ.get(DEBUG_ENV, "") not in ("", "0")


def _hint(param: Any) -> str:
    opts = [o for o in (getattr(param, "opts", None) or []) if o.startswith("-")]
    if opts:
        return max(opts, key=len)  # the long form
    return str(getattr(param, "name", "argument")).upper()


def _bad(param: Any, msg: str) -> BaseException:
    return BadParameter(msg, param_hint=f"'{_hint(param)}'")


def _path_role(param: Any) -> tuple[bool, bool]:
    """``(writable, file_okay)`` as the command's option declares them (typer's ``writable``
    and ``file_okay`` options): on click's ``Path`` type (typer <= 0.2x with click) or on the
    parameter's typer info (later typer); ``(False, True)`` for another parameter."""
    for holder in (getattr(param, "type", None),
                   getattr(getattr(param, "type_descriptor", None), "parameter_info", None)):
        if holder is not None and hasattr(holder, "writable") and hasattr(holder, "file_okay"):
            return bool(holder.writable), bool(holder.file_okay)
    return False, True


def _is_output(param: Any) -> bool:
    """An output path: declared ``writable=True`` in the command's option."""
    return _path_role(param)[0]


def _wants_dir(param: Any) -> bool:
    """A folder: declared ``file_okay=False`` in the command's option."""
    return not _path_role(param)[1]


def _nearest_existing(p: Path) -> Path:
    q = p.absolute()
    while not q.exists() and q != q.parent:
        q = q.parent
    return q


def check_output(param: Any, p: Path, as_dir: bool) -> None:
    """Refuse an output path that cannot be written (before anything runs)."""
    if p.is_symlink() and not p.exists():  # dangling, or a loop
        try:
            target = os.readlink(p)
        except OSError:
            target = "?"
        raise _bad(param, f"{p} is a broken symbolic link (to {target})")
    if as_dir and p.exists() and not p.is_dir():
        raise _bad(param, f"{p} exists and is not a folder")
    if not as_dir and p.is_dir():
        raise _bad(param, f"{p} is a folder, expected a file name")
    anc = _nearest_existing(p if as_dir else p.parent)
    if anc != p.absolute() or not as_dir:
        if not anc.is_dir():
            raise _bad(param, f"{p}: {anc} is a file, not a folder")
        if not _can_write_in(anc):
            raise _bad(param, f"{p}: folder {anc} is not writable")
    elif not _can_write_in(p):
        raise _bad(param, f"folder {p} is not writable")


def _can_write_in(folder: Path) -> bool:
    """Whether a file can be created in ``folder``: the permission bits, then a real try (an
    unnamed temporary file, gone when closed), because root passes ``os.access`` on folders it
    cannot write (/sys, a read-only mount) - without the try such an --out failed only after
    the work, or after reading the data."""
    if not os.access(folder, os.W_OK | os.X_OK):
        return False
    try:
        with tempfile.TemporaryFile(dir=folder):
            return True
    except OSError:
        return False


def check_input(param: Any, p: Path, as_dir: bool = False) -> None:
    """Refuse an input path that does not exist or cannot be read."""
    if any(ch in str(p) for ch in "*?["):
        return  # a glob pattern: the command expands it
    if not p.exists():
        raise _bad(param, f"{p}: no such {'folder' if as_dir else 'file'}")
    if as_dir and not p.is_dir():
        raise _bad(param, f"{p} is not a folder")
    if p.is_file():
        try:
            with p.open("rb") as fh:
                fh.read(1)
        except OSError as exc:
            raise _bad(param, f"{p}: cannot read ({exc.strerror or exc})") from None


def check_value(param: Any, value: Any) -> None:
    """The guard's checks of one converted parameter value (see the module docstring)."""
    values = value if isinstance(value, list | tuple) else [value]
    for v in values:
        if isinstance(v, float) and not math.isfinite(v):
            raise _bad(param, f"{v} is not a finite number")
        if isinstance(v, str) and not isinstance(v, Enum) and not v.strip():
            raise _bad(param, "empty value")
        if isinstance(v, Path):
            if _is_output(param):
                check_output(param, v, _wants_dir(param))
            else:
                check_input(param, v, as_dir=_wants_dir(param))




def _resolved(p: Path) -> Path:
    try:
        return p.resolve()
    except (OSError, RuntimeError):  # a symlink loop
        return p.absolute()


def check_overwrite(params: dict[str, Any], kwargs: dict[str, Any]) -> None:
    """Refuse outputs that would overwrite an input: an output file that is an input file,
    an output folder that is an input folder, or an input file in the output folder under a
    name the command writes (``recognize out/frames.parquet -o out``)."""
    outs: list[tuple[str, Path, bool]] = []
    ins: list[tuple[str, Path]] = []
    for name, v in kwargs.items():
        param = params.get(name, _Param(name))
        for item in v if isinstance(v, list | tuple) else [v]:
            if not isinstance(item, Path) or any(ch in str(item) for ch in "*?["):
                continue
            if _is_output(param):
                outs.append((name, item, _wants_dir(param)))
            elif item.exists():
                ins.append((name, item))
    for oname, o, as_dir in outs:
        ro = _resolved(o)
        for iname, i in ins:
            ri = _resolved(i)
            hint = _hint(params.get(iname, _Param(iname)))
            if ri == ro:
                clash = f"{o} is also the input {hint}"
            elif as_dir and ri.is_file() and ri.parent == ro and ri.name in WRITTEN_NAMES:
                clash = (f"the input {i} ({hint}) is in it under a name kneectl writes: an "
                         "output would overwrite the input")
            else:
                continue
            raise _bad(params.get(oname, _Param(oname)), clash + "; choose another output")


def _owner(params: dict[str, Any], kwargs: dict[str, Any], filename: str) -> Any | None:
    """The parameter whose path value is ``filename`` or one of its parents."""
    try:
        f = Path(filename).absolute()
    except (TypeError, ValueError):
        return None
    for name, v in kwargs.items():
        for item in v if isinstance(v, list | tuple) else [v]:
            if isinstance(item, Path):
                a = item.absolute()
                if f == a or a in f.parents or (f in a.parents
                                                and _is_output(params.get(name))):
                    return params.get(name)
    return None


def _undecodable(kwargs: dict[str, Any]) -> Path | None:
    for v in kwargs.values():
        for item in v if isinstance(v, list | tuple) else [v]:
            if isinstance(item, Path) and item.is_file():
                try:
                    item.read_bytes()[: 1 << 22].decode("utf-8")
                except UnicodeDecodeError as exc:
                    if exc.start < (1 << 22) - 4:
                        return item
                except OSError:
                    continue
    return None


def _current_params() -> list[Any]:
    """The click parameters of the command being invoked (click's context, vendored or not)."""
    pkg = BadParameter.__module__.rsplit(".", 1)[0]
    try:
        ctx = importlib.import_module(pkg + ".globals").get_current_context(silent=True)
    except (ImportError, AttributeError):  # pragma: no cover - click's API since 7.0
        return []
    return list(getattr(getattr(ctx, "command", None), "params", None) or [])


class _Param:
    """Stand-in for a parameter click did not report (its name as ``--name``)."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.opts = ["--" + name.replace("_", "-")]
        self.help = ""


class Interrupted(Exception):  # noqa: N818 - a Ctrl-C, not an error
    """Ctrl-C (or SIGTERM) in a command (typer would turn the KeyboardInterrupt into a silent
    exit 130)."""

    def __init__(self, sigterm: bool = False) -> None:
        super().__init__()
        self.sigterm = sigterm


def _on_sigterm(_signum: int, _frame: object) -> None:
    raise Terminated()


def guard_callback(callback: Callable[..., Any]) -> Callable[..., Any]:
    """``callback`` (a command's Python function, called with the values typer converted) with
    its keyword values checked first and file errors attributed to their option."""
    if getattr(callback, "_kneectl_guarded", False):
        return callback

    @functools.wraps(callback)
    def guarded(*args: Any, **kwargs: Any) -> Any:
        by_name = {str(p.name): p for p in _current_params() if getattr(p, "name", None)}
        for name, value in kwargs.items():
            if value is not None:
                check_value(by_name.get(name, _Param(name)), value)
        check_overwrite(by_name, kwargs)
        try:
            return callback(*args, **kwargs)
        except KeyboardInterrupt as exc:
            raise Interrupted(isinstance(exc, Terminated)) from exc
        except OSError as exc:
            if exc.filename is None:
                raise
            owner = _owner(by_name, kwargs, str(exc.filename))
            reason = exc.strerror or type(exc).__name__
            if owner is not None:
                raise _bad(owner, f"{exc.filename}: {reason}") from exc
            raise KneectlError(f"{exc.filename}: {reason}") from exc
        except UnicodeDecodeError as exc:
            culprit = _undecodable(kwargs)
            where = f"{culprit}: " if culprit is not None else ""
            raise KneectlError(f"{where}not a text file (byte {exc.start} is not UTF-8)") from exc

    guarded._kneectl_guarded = True  # type: ignore[attr-defined]
    return guarded


def guard_app(app: typer.Typer) -> None:
    """Guard every command of ``app`` and its sub-apps (idempotent)."""
    for info in app.registered_commands:
        if info.callback is not None:
            info.callback = guard_callback(info.callback)
    for group in app.registered_groups:
        if group.typer_instance is not None:
            guard_app(group.typer_instance)


def build_command(app: typer.Typer) -> Any:
    """The click command tree of ``app``, every command guarded (see the module docstring)."""
    guard_app(app)
    return typer.main.get_command(app)


def _fail(line: str, code: int) -> int:
    if _debug():
        traceback.print_exc()
    print(line, file=sys.stderr)
    return code


def _one_line(text: str) -> str:
    lines = [ln.strip() for ln in str(text).splitlines() if ln.strip()]
    return " ".join(lines) if len(lines) <= 3 else lines[0]


INTERRUPTED = "{prog}: interrupted (Ctrl-C)"
TERMINATED = "{prog}: stopped by SIGTERM"


def run_app(app: typer.Typer, argv: list[str] | None = None, prog: str = "kneectl") -> int:
    """Run ``app`` on ``argv``; the exit status (errors printed as one line, see module)."""
    if threading.current_thread() is not threading.main_thread():
        return _run_app(app, argv, prog)
    # a run's control loop replaces this with its own (stop at the period, keep the log)
    old = signal.signal(signal.SIGTERM, _on_sigterm)
    status: int | None = None
    try:
        status = _run_app(app, argv, prog)
    finally:
        try:
            signal.signal(signal.SIGTERM, old)
        except Terminated:
            # a SIGTERM as the command returned (its handler runs here): the outputs are
            # written and the status decided, as for exit_with - not a traceback and exit 1
            if status is None:
                raise
    assert status is not None
    return status


def exit_with(code: int) -> None:
    """End the process with ``code``, the finished command's status. A SIGINT or SIGTERM
    from here on (while the interpreter shuts down: atexit handlers, threads joined) changes
    nothing - the outputs are written and the status decided - so it ends the process at once
    with that status, instead of a KeyboardInterrupt traceback and exit 0, or a silent -15
    (issue 21)."""
    def now(_signum: int, _frame: object) -> None:
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(OSError, ValueError):
                stream.flush()
        os._exit(code)

    def ignore() -> None:
        # the interpreter's last steps, after the atexit calls: its signal module's teardown
        # puts the default action back, and a signal then ended the process as -15 / -2
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, signal.SIG_IGN)

    if threading.current_thread() is threading.main_thread():
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, now)
        atexit.register(ignore)
    sys.exit(code)


def _empty_arg(args: list[str]) -> str | None:
    """The option (or "an argument") given an empty string: click turns ``--out ''`` into
    the path ``.``, the current folder, where the command would then write (issue 21)."""
    for i, a in enumerate(args):
        if a == "--":
            return None
        if a == "" or (a.startswith("--") and a.endswith("=")):
            if a:
                return a[:-1]
            before = args[i - 1] if i > 0 else ""
            return before if before.startswith("-") else "an argument"
    return None


def _run_app(app: typer.Typer, argv: list[str] | None, prog: str) -> int:
    args = sys.argv[1:] if argv is None else argv
    empty = _empty_arg(list(args))
    if empty is not None:
        return _fail(f"{prog}: error: {empty}: empty value", 2)
    try:
        cmd = build_command(app)
        rv = cmd.main(args=args, prog_name=prog, standalone_mode=False)
        return rv if isinstance(rv, int) else 0
    except KneectlError as exc:
        return _fail(f"{prog}: error: {_one_line(str(exc))}", 2)
    except UsageError as exc:
        ctx = getattr(exc, "ctx", None)
        if type(exc).__name__ == "NoArgsIsHelpError":
            text = str(getattr(exc, "message", "") or "")
            if text.strip():  # typer's rich formatter prints the help itself, returning ""
                print(text)
            return 2  # a bare 'kneectl' or 'kneectl table': its help, click's exit status
        where = getattr(ctx, "command_path", None) or prog
        fmt = getattr(exc, "format_message", None)
        msg = fmt() if callable(fmt) else str(exc)
        return _fail(f"{where}: error: {_one_line(msg)} (see '{where} --help')", 2)
    except ClickException as exc:
        fmt = getattr(exc, "format_message", None)
        msg = fmt() if callable(fmt) else str(exc)
        return _fail(f"{prog}: error: {_one_line(msg)}", 2)
    except Interrupted as exc:
        if exc.sigterm:
            return _fail(TERMINATED.format(prog=prog), 143)
        return _fail(INTERRUPTED.format(prog=prog), 130)
    except typer.Exit as exc:
        return int(getattr(exc, "exit_code", 0) or 0)
    except typer.Abort:
        return _fail(f"{prog}: aborted", 130)
    except Terminated:
        return _fail(TERMINATED.format(prog=prog), 143)
    except KeyboardInterrupt:
        return _fail(INTERRUPTED.format(prog=prog), 130)
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except OSError as exc:
        if exc.filename is not None:
            return _fail(f"{prog}: error: {exc.filename}: {exc.strerror or exc}", 2)
        return _fail(f"{prog}: internal error: {type(exc).__name__}: {_one_line(str(exc))} "
                     f"(set {DEBUG_ENV}=1 for the traceback)", 1)
    except ModuleNotFoundError as exc:
        missing = missing_message(exc)
        if missing is not None:  # an extra not installed: say which one brings it
            return _fail(f"{prog}: error: {missing}", 2)
        return _fail(f"{prog}: internal error: {type(exc).__name__}: {_one_line(str(exc))} "
                     f"(set {DEBUG_ENV}=1 for the traceback)", 1)
    except Exception as exc:
        msg = _one_line(str(exc)) if str(exc) else ""
        return _fail(f"{prog}: internal error: {type(exc).__name__}: {msg} "
                     f"(set {DEBUG_ENV}=1 for the traceback)", 1)
