"""Fixtures of the browser tests: one real stack (``cspr core`` + the job service serving the built console) per
module and Debian's Chromium driven by Playwright (Python, its own driver; never ``playwright install``).

Screenshots go to ``out/screenshots/`` (test artifacts); ``make screenshots`` also refreshes the ones docs/console.md
shows in docs/img/ (tests/doc_screenshots.py).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest
from console_stack import ConsoleStack
from doc_screenshots import publish

CHROMIUM = os.environ.get("CSPR_TEST_CHROMIUM", "/usr/bin/chromium")
ROOT = Path(__file__).resolve().parents[2]
SHOTS = ROOT / "out" / "screenshots"
# Flags that keep a headless Chromium quiet on a closed network (no background connections, no QUIC).
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]

playwright_api = pytest.importorskip("playwright.sync_api")


# One Playwright (sync API) per module, closed with it: a second sync_playwright() started while one is alive
# fails ("Sync API inside the asyncio loop"), and the 3D view's browser test starts its own.
@pytest.fixture(scope="module")
def browser() -> Iterator[object]:
    if not Path(CHROMIUM).exists():
        pytest.fail(f"{CHROMIUM} is missing: make test installs Debian's chromium (apt-get install chromium)")
    with playwright_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield b
        b.close()


@pytest.fixture(scope="module")
def stack() -> Iterator[ConsoleStack]:
    st = ConsoleStack().start()
    try:
        yield st
    finally:
        st.stop()


class PageProblems:
    """Console errors and uncaught exceptions of a page. Chromium also logs every HTTP error answer as a console
    error ("Failed to load resource: ... 422"), and a refused connection while the service is down as "WebSocket
    connection to ... failed"; those are expected answers of the API (a refused job) or of the network, not faults
    of the page, and are kept apart."""

    def __init__(self, page: object) -> None:
        self.errors: list[str] = []
        self.http: list[str] = []
        page.on("console", self._console)  # type: ignore[attr-defined]
        page.on("pageerror", lambda exc: self.errors.append(f"uncaught: {exc}"))  # type: ignore[attr-defined]

    def _console(self, msg: object) -> None:
        if msg.type != "error":  # type: ignore[attr-defined]
            return
        text = msg.text  # type: ignore[attr-defined]
        network = text.startswith("Failed to load resource") or (
            text.startswith("WebSocket connection to") and "failed" in text
        )
        (self.http if network else self.errors).append(text)


@pytest.fixture
def new_page(browser: object) -> Iterator[object]:
    """new_page(width, height) -> (page, problems); asserts at teardown that the page logged no error."""
    made: list[tuple[object, object, PageProblems]] = []

    def make(width: int = 1280, height: int = 800) -> tuple[object, PageProblems]:
        ctx = browser.new_context(viewport={"width": width, "height": height})  # type: ignore[attr-defined]
        page = ctx.new_page()
        page.set_default_timeout(15_000)
        probs = PageProblems(page)
        made.append((ctx, page, probs))
        return page, probs

    yield make
    for ctx, _page, probs in made:
        ctx.close()  # type: ignore[attr-defined]
        assert probs.errors == [], f"console errors in the page: {probs.errors}"


def shot(page: object, name: str, doc: bool = False) -> Path:
    """Screenshot to out/screenshots/<name>.png (and docs/img/console-<name>.png when doc, on demand)."""
    SHOTS.mkdir(parents=True, exist_ok=True)
    path = SHOTS / f"{name}.png"
    page.screenshot(path=str(path), full_page=False)  # type: ignore[attr-defined]
    if doc:
        publish(path, f"console-{name}.png")
    return path
