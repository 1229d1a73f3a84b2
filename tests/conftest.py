from __future__ import annotations

import importlib.util
import os
import signal
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from types import ModuleType

import pytest

REPO = Path(__file__).resolve().parents[1]
# Where the shared data is: $KNEECTL_SHARED (the folder holding data/), else ../shared beside the
# checkout. .ci/run points it nowhere for a second pass, so that a test which needs the data
# without asking for it fails in CI rather than on a newcomer's fresh clone (issue 25).
SHARED = Path(os.environ.get("KNEECTL_SHARED") or REPO.parent / "shared")
SHARED_DATA = SHARED / "data"
FIXTURES = Path(__file__).resolve().parent / "fixtures"

# The commands the tests start and interrupt are a terminal's foreground commands: SIGINT not
# ignored. A suite started as a shell's background job (`make test &`, nohup) inherits SIGINT
# ignored, passes it on to every command it starts, and those then rightly ignore a Ctrl-C
# (kneectl keeps an ignored signal ignored): the signal tests had failed so, "flaky".
if (threading.current_thread() is threading.main_thread()
        and signal.getsignal(signal.SIGINT) is signal.SIG_IGN):
    signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip(f"shared data not found at {SHARED_DATA} (tests on ../shared/data skipped)")
    return SHARED_DATA


@pytest.fixture
def gaitndd_fixture() -> Path:
    return FIXTURES / "gaitndd" / "control1_30s.hea"


@pytest.fixture
def bench_module() -> Callable[[str], ModuleType]:
    """A loader of ``bench/<name>.py`` as a module (the benchmarks are scripts, not a package):
    the docs' sync tests call their ``render``."""
    def load(name: str) -> ModuleType:
        path = Path(__file__).resolve().parents[1] / "bench" / f"{name}.py"
        spec = importlib.util.spec_from_file_location(name, path)
        assert spec is not None and spec.loader is not None
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        return mod

    return load


@pytest.fixture(autouse=True)
def _signal_dispositions_restored() -> Iterator[None]:
    """Every test leaves SIGINT's and SIGTERM's handlers as it found them: a handler left
    behind (SIG_IGN above all, which children inherit across exec) changes what every later
    test in the same process - and every command it starts - does on a signal."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    yield
    after = {s: signal.getsignal(s) for s in before}
    changed = {signal.Signals(s).name: (before[s], after[s]) for s in before
               if after[s] != before[s]}
    for s, h in before.items():
        if h is not None:
            signal.signal(s, h)
    assert not changed, f"the test left signal handlers changed: {changed}"
