"""report.html in a headless browser (issue 23 item 3): no console error, every image loads,
the gait-cycle figure is there. Debian's chromium through playwright; skipped without them."""

from __future__ import annotations

import importlib.util
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from kneectl.cli._guard import run_app
from kneectl.cli.app import app

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run",
                 "--disable-quic"]


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    if importlib.util.find_spec("playwright") is None:
        pytest.skip("playwright is not installed (pip install 'kneectl[dev]')")
    if not CHROMIUM.is_file():
        pytest.skip(f"no chromium at {CHROMIUM} (Debian: apt-get install chromium)")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            yield b
        finally:
            b.close()


def _open(browser: Any, doc: Path) -> tuple[Any, list[str]]:
    page = browser.new_page()
    errors: list[str] = []
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.on("requestfailed", lambda r: errors.append(f"request failed: {r.url}"))
    page.goto(doc.resolve().as_uri(), wait_until="load")
    return page, errors


def test_run_report_in_the_browser(browser: Any, tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert run_app(app, ["run", "--fast", "--duration", "20", "--out", str(out)]) == 0
    page, errors = _open(browser, out / "report.html")
    imgs = page.eval_on_selector_all(
        "img", "els => els.map(e => [e.alt, e.complete, e.naturalWidth])")
    assert imgs and all(ok and w > 0 for _, ok, w in imgs), imgs
    alts = [a for a, _, _ in imgs]
    assert "Gait cycle: knee angle, torque and moment per % gait cycle" in alts
    heads = page.eval_on_selector_all("h2", "els => els.map(e => e.textContent)")
    assert heads.index("Gait cycle: knee angle, torque and moment per % gait cycle") < \
        heads.index("The whole run")
    assert errors == []
    page.close()
