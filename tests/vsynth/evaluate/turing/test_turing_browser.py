"""End to end: Debian's Chromium (headless, via Playwright) answers every clip of a study.

Nothing is downloaded: Playwright's driver is inside its wheel and the browser is the
system's ``/usr/bin/chromium`` (``.ci/install-browser.sh`` installs both). Set
``VSYNTH_TURING_SCREENSHOT=/path.png`` to keep a screenshot of the page. The test skips
when the browser or driver is missing, unless ``VSYNTH_REQUIRE_BROWSER=1`` (CI), where that
is a failure.
"""

from __future__ import annotations

import os
import time

import pytest

from tests.browser import chromium_page
from vsynth.evaluate.turing import chi2_vs_chance, summarise, wilson_interval


@pytest.fixture
def page(tmp_path):
    yield from chromium_page(tmp_path / "chromium-profile", 800, 640)


def _plan(key: dict) -> str:
    """The answer the test gives: right on real and shape clips, wrong on separate,
    and on combined right for sentence s00 only."""
    if key["real"] or key["mode"] == "shape":
        correct = True
    elif key["mode"] == "separate":
        correct = False
    else:
        correct = key["sentence"] == "s00"
    return "real" if key["real"] == correct else "synthetic"


def _until(page, expr: str, timeout: float = 15.0) -> None:
    """Poll ``expr`` in the page until it is true (Playwright's wait_for_function evaluates
    strings in the page, which the page's Content-Security-Policy rightly forbids)."""
    end = time.monotonic() + timeout
    while not page.evaluate(expr):
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {expr}")
        time.sleep(0.02)


def _wait_answerable(page) -> str:
    _until(page, "!document.getElementById('real').disabled")
    return page.evaluate("document.getElementById('clip').dataset.clip")


def test_browser_answers_every_clip(page, server, study, tmp_path):
    page.goto(server.url + "/")
    assert page.title() == "Real or synthetic?"
    page.keyboard.press("Enter")  # start
    expected, played = {}, []
    n = len(study.order)
    for i in range(n):
        clip = _wait_answerable(page)
        assert page.inner_text("#count") == f"Clip {i + 1} of {n}"
        # the clip really played: decoded H.264 frames, run to the end
        state = page.evaluate("""(() => { const v = document.getElementById('clip');
            return [v.readyState, v.currentTime, v.duration, v.videoWidth, v.ended,
                    v.muted, v.controls]; })()""")
        played.append(state)
        assert state[0] >= 2 and state[1] > 0.3 and state[3] == 96 and state[4], state
        assert state[5] is True and state[6] is False  # muted, no controls
        if i == 1:  # Space replays the clip from the start
            page.keyboard.press("Space")
            _until(page, "!document.getElementById('clip').ended")
            _until(page, "document.getElementById('clip').ended")
        if i == 2:
            out = os.environ.get("VSYNTH_TURING_SCREENSHOT") or str(tmp_path / "page.png")
            page.screenshot(path=out)
        if i == 3:  # reloading keeps the viewer and the position
            page.reload()
            page.keyboard.press("Enter")
            assert _wait_answerable(page) == clip
            assert page.inner_text("#count") == f"Clip {i + 1} of {n}"
        answer = _plan(study.key[clip])
        expected[clip] = answer
        if i == 4:
            page.click("#real" if answer == "real" else "#synthetic")  # buttons work too
        else:
            page.keyboard.press("r" if answer == "real" else "s")
            page.keyboard.press("r")  # a second key press is ignored, not a second answer
        if i < n - 1:
            _until(page, f"document.getElementById('clip').dataset.clip !== '{clip}'")
    page.wait_for_selector("#done:not(.hidden)")
    assert "Thank you" in page.inner_text("#thanks")
    assert page.inner_text("#error") == ""

    # what the browser answered is what the store holds, once per clip
    rows = server.store.answers()
    assert {r["clip"]: r["answer"] for r in rows} == expected and len(rows) == n
    assert len({r["viewer"] for r in rows}) == 1
    assert [r["clip"] for r in rows] == study.viewer_order(rows[0]["viewer"])
    assert all(r["watched"] == 1 and r["elapsed_ms"] > 300 for r in rows)
    assert sum(r["replays"] for r in rows) == 1
    # and the report computes the right statistics from them (counted independently here)
    summary = summarise(rows, study.modes)
    for mode in study.modes:
        keys = [study.key[c] for c in expected if study.key[c]["real"]
                or study.key[c]["mode"] == mode]
        k = sum((_plan(x) == "real") == x["real"] for x in keys)
        d = summary["modes"][mode]
        assert (d["n"], d["correct"]) == (len(keys), k)
        assert d["chi2"] == pytest.approx((2 * k - len(keys)) ** 2 / len(keys))
        assert (d["chi2"], d["p"]) == pytest.approx(chi2_vs_chance(k, len(keys)))
        lo, hi = wilson_interval(k, len(keys))
        assert (d["ci_low"], d["ci_high"]) == pytest.approx((100 * lo, 100 * hi))
    assert summary["modes"]["shape"]["pct"] == 100
    assert summary["modes"]["separate"]["pct"] == 50
    assert summary["modes"]["combined"]["pct"] == 75
