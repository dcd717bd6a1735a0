#!/usr/bin/env python3
"""Benchmark the receiver's live page in headless Chromium.

``vsynth-capture`` on the mock camera (GRID clips from ``--data DIR``, 720x576, 25 fps)
sends over UDP on loopback (authenticated, a fresh key file) to ``vsynth-receive
--output http://127.0.0.1:PORT/``; Debian's Chromium (through Playwright, nothing
downloaded) opens the page once frames flow and watches it for ``--seconds`` (5). The last
line printed is JSON::

    {"seconds": 5, "frames_seen": ..., "latency_ms_p50": ..., "page_errors": 0, ...}

``frames_seen`` distinct frames the page displayed in the window (25 fps: at most
``25 * seconds``); ``latency_ms_p50`` the camera timestamp of a decoded frame to the page
reporting it on screen (measured by the receiver's live view, one host, one clock);
``page_errors`` script errors plus failed frame requests; ``frames_rendered`` the frames
the receiver output in the window (what the page could have shown).
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
import shutil
import socket
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from appliance import _model, _spawn  # noqa: E402  (the same model and process set-up)

CHROMIUM = os.environ.get("VSYNTH_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--mute-audio"]


def free_port(kind=socket.SOCK_DGRAM) -> int:
    s = socket.socket(socket.AF_INET, kind)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def key_file(folder: Path) -> Path:
    """A fresh HMAC key file (hex, mode 0600) for both daemons."""
    p = folder / "link.key"
    p.write_text(secrets.token_hex(32) + "\n")
    p.chmod(0o600)
    return p


def _state(url: str) -> dict:
    return json.loads(urllib.request.urlopen(url + "state", timeout=5).read())


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", required=True, help="the shared data folder (with grid_s1/)")
    p.add_argument("--seconds", type=float, default=5.0)
    p.add_argument("--model", help="face model (default: the bundled speaker)")
    a = p.parse_args(argv)
    clips = Path(a.data) / "grid_s1"
    if not (clips / "video").is_dir():
        print(f"no GRID clips under {clips}", file=sys.stderr)
        return 2
    from playwright import sync_api

    tmp = Path(tempfile.mkdtemp(prefix="vsynth-live-"))
    model = _model(a, tmp)
    key = key_file(tmp)
    port, http = free_port(), free_port(socket.SOCK_STREAM)
    url = f"http://127.0.0.1:{http}/"
    cfg = tmp / "link.toml"
    cfg.write_text(f'[link]\nkey_file = "{key}"\n')
    rx = _spawn("firmware_host.receive", ["-c", str(cfg), "--link", f"udp://@:{port}",
                                          "--model", str(model), "--output", url],
                tmp / "rx.log")
    tx = _spawn("firmware_host.capture",
                ["-c", str(cfg), "--camera", f"mock://?clips={clips}&n=2&width=720&height=576"
                 "&fps=25", "--link", f"udp://127.0.0.1:{port}", "--model", str(model)],
                tmp / "tx.log")
    errors: list[str] = []
    try:
        deadline = time.monotonic() + 180
        while True:                     # until decoded frames are shown
            try:
                if _state(url)["state"] == "good":
                    break
            except OSError:
                pass
            if time.monotonic() > deadline or rx.poll() is not None or tx.poll() is not None:
                print((tmp / "rx.log").read_text()[-2000:], file=sys.stderr)
                raise SystemExit("the pipeline did not start")
            time.sleep(0.2)
        with sync_api.sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
            page = browser.new_page(viewport={"width": 1100, "height": 640})
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(url)
            while not page.evaluate("window.liveSeen && window.liveSeen.size > 0"):
                time.sleep(0.05)
            n0, f0 = page.evaluate("window.liveSeen.size"), _state(url)["view"]["frames"]
            time.sleep(a.seconds)
            n1, f1 = page.evaluate("window.liveSeen.size"), _state(url)["view"]["frames"]
            failed = page.evaluate("window.liveErrors")
            shown = page.evaluate("document.getElementById('link').textContent")
            browser.close()
        view = _state(url)
    finally:
        for proc in (tx, rx):
            proc.terminate()
        for proc in (tx, rx):
            proc.wait(30)
    print(json.dumps({"seconds": a.seconds, "frames_seen": n1 - n0,
                      "latency_ms_p50": view["view"].get("latency_ms_p50"),
                      "page_errors": len(errors) + failed, "link_shown": shown,
                      "bitrate_bps": round(view["bitrate_bps"]),
                      "frames_rendered": f1 - f0, "frames_served": view["view"]["served"]}))
    shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
