"""Headless Chromium for the browser tests (the Turing page, the receiver's live view).

Nothing is downloaded: Playwright's driver is inside its wheel and the browser is the
system's ``/usr/bin/chromium`` (``.ci/install-browser.sh`` installs both). A missing browser
or driver skips the test, unless ``VSYNTH_REQUIRE_BROWSER=1`` (CI), where it fails.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterator
from pathlib import Path

import pytest

CHROMIUM = os.environ.get("VSYNTH_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync",
        "--disable-extensions", "--mute-audio"]


def missing(what: str):
    """Skip (or, under VSYNTH_REQUIRE_BROWSER=1, fail) for want of ``what``."""
    msg = f"headless browser test needs {what} (run .ci/install-browser.sh)"
    if os.environ.get("VSYNTH_REQUIRE_BROWSER") == "1":
        pytest.fail(msg + "; VSYNTH_REQUIRE_BROWSER=1 makes this a failure")
    pytest.skip(msg)


def chromium_page(profile: Path, width: int, height: int) -> Iterator:
    """Yield one Playwright page of a fresh headless Chromium (profile folder ``profile``)."""
    if not Path(CHROMIUM).is_file():
        missing(f"Chromium at {CHROMIUM}")
    try:
        from playwright import sync_api
    except ImportError:
        missing("the playwright package")
    with sync_api.sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(
            str(profile), executable_path=CHROMIUM, headless=True, args=ARGS,
            viewport={"width": width, "height": height})
        try:
            pg = ctx.new_page()
            pg.set_default_timeout(15000)
            yield pg
        finally:
            ctx.close()
