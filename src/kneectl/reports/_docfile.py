"""Writing a generated document: its results as ``<stem>.json`` and their rendering as
``<stem>.md`` side by side (the sync tests re-render the Markdown from the JSON)."""

from __future__ import annotations

import json
import platform
from collections.abc import Callable
from pathlib import Path
from typing import Any


def write_doc(docs: Path, stem: str, res: dict[str, Any],
              render: Callable[[dict[str, Any]], str]) -> dict[str, Any]:
    """Write ``docs/<stem>.json`` (``res``) and ``docs/<stem>.md`` (``render(res)``); return
    ``res``."""
    docs.mkdir(parents=True, exist_ok=True)
    (docs / f"{stem}.json").write_text(json.dumps(res, indent=1) + "\n")
    (docs / f"{stem}.md").write_text(render(res))
    return res


def cpu_model() -> str:
    """The processor's model name (``/proc/cpuinfo``), for the machine line of a measured
    document."""
    try:
        for ln in Path("/proc/cpuinfo").read_text().splitlines():
            if ln.startswith("model name"):
                return ln.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown cpu"
