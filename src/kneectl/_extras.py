"""Which extra of ``pyproject.toml`` brings each optional package (imports nothing optional).

``pip install kneectl`` gives the core: numpy, pydantic, typer, rich and pyarrow - the
``kneectl`` command and every run's log. The rest comes with an extra (``kneectl[plots]``...).
A command that meets a missing optional package says, in one line, which extra brings it
(:func:`missing_message`, used by :mod:`kneectl.cli._guard`); ``kneectl run`` writes its log and
summary without ``kneectl[plots]`` and names the extra for the figures it could not draw.

:data:`OPTIONAL` is also what ``tests/test_packaging.py`` checks against ``pyproject.toml``:
every third-party top-level import of ``src/kneectl`` is a core dependency or listed here with
the extra that declares it.
"""

from __future__ import annotations

import importlib.util

# core dependencies: top-level module -> distribution
CORE: dict[str, str] = {
    "numpy": "numpy",
    "pydantic": "pydantic",
    "typer": "typer",
    "rich": "rich",
    "pyarrow": "pyarrow",
}

# optional packages: top-level module -> (distribution, extra, what kneectl uses it for)
OPTIONAL: dict[str, tuple[str, str, str]] = {
    "matplotlib": ("matplotlib", "plots", "the figures: loop.png, timeline.png, report.html"),
    "wfdb": ("wfdb", "io", "reading WFDB records (.hea)"),
    "ezc3d": ("ezc3d", "io", "reading C3D trials"),
    "xlrd": ("xlrd", "io", "reading the Excel normative tables"),
    "scipy": ("scipy", "analysis", "the studies and the TG table build"),
    "numba": ("numba", "analysis", "the batch PRM's compiled fast path"),
    "dask": ("dask", "parallel", "kneectl evaluate on Dask workers"),
    "distributed": ("distributed", "parallel", "kneectl evaluate on Dask workers"),
    "pylsl": ("pylsl", "lsl", "--device lsl"),
    "opensourceleg": ("opensourceleg", "osl", "--device osl"),
    "mujoco": ("mujoco", "mujoco", "--device mujoco"),
    "myo_sim": ("myo-sim", "mujoco", "--device mujoco"),
    "starlette": ("starlette", "dashboard", "the live dashboard (--dashboard)"),
    "uvicorn": ("uvicorn", "dashboard", "the live dashboard (--dashboard)"),
}


def have(module: str) -> bool:
    """Whether the top-level ``module`` can be imported (without importing it)."""
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


def install_hint(module: str) -> str:
    """``pip install 'kneectl[EXTRA]'`` for an optional ``module`` (its name if unknown)."""
    top = module.split(".")[0]
    if top in OPTIONAL:
        return f"pip install 'kneectl[{OPTIONAL[top][1]}]'"
    return f"pip install {top}"


def missing_message(exc: ImportError) -> str | None:
    """One line for a missing optional package (None when ``exc`` is not about one)."""
    name = getattr(exc, "name", None)
    if not isinstance(exc, ModuleNotFoundError) or not name:
        return None
    top = name.split(".")[0]
    if top not in OPTIONAL:
        return None
    dist, _extra, purpose = OPTIONAL[top]
    return f"{dist} is not installed (needed for {purpose}): {install_hint(top)}"
