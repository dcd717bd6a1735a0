"""``http://HOST:PORT/``: a live page of the received face and the link's state.

The receiver's frames go to a small HTTP server (bound to 127.0.0.1 unless HOST says
otherwise, e.g. ``http://0.0.0.0:8080/``; at most :data:`MAX_CLIENTS` connections at once,
each request's headers within 5 s, a slow one's slot given to a new connection, and
503 only when every slot is serving a request: :mod:`vsynth.httpserve`):

==================  ===================================================================
``/``               the page: the face, and beside it link state, bit rate, loss and
                    concealment (``/live.js`` draws it; no inline script, a strict CSP)
``/frame?after=N``  the next frame after display number N as JPEG (waits up to 2 s);
                    headers ``X-Frame`` (display number) and ``X-Camera-Ms`` (the camera
                    time of a decoded frame)
``/stream``         every frame as it is rendered, on one response: a line
                    ``NUMBER CAMERA_MS LENGTH`` then LENGTH bytes of JPEG (a slow reader
                    gets the newest frame, never a backlog)
``/shown?n=N``      the page reports frame N on screen: the server measures the
                    camera-to-display latency from it
``/state``          JSON: the receiver's state and counters, and the live view's own
==================  ===================================================================

Frames are JPEG-encoded only when a page asks for them, so an unwatched live view costs
nothing but a reference to the last frame.
"""

from __future__ import annotations

import collections
import json
import logging
import select
import socket
import threading
import time
from pathlib import Path
from urllib.parse import parse_qs, urlsplit

import cv2
import numpy as np

from firmware_host.receive.sink import FrameSink, OutputFormat
from firmware_host.urls import DeviceURL
from vsynth.httpserve import BoundedHTTPServer, DeadlineHandler

__all__ = ["LiveView", "parse_http_url", "MAX_CLIENTS", "live_state"]

log = logging.getLogger(__name__)

#: Connections served at once (a page holds one or two).
MAX_CLIENTS = 8
_MASK = 0xFFFFFFFF

_PAGE = """<!doctype html>
<html><head><meta charset="utf-8"><title>vsynth: live</title>
<style>body{font-family:sans-serif;background:#111;color:#eee;display:flex;gap:1em;
margin:1em}#face{background:#000;max-width:75vw}table td{padding:.2em .6em}
.bad{color:#f66}</style></head>
<body><img id="face" alt="the received face">
<table id="state"><tr><td>link</td><td id="link">-</td></tr>
<tr><td>bit rate</td><td id="bitrate">-</td></tr>
<tr><td>lost frames</td><td id="loss">-</td></tr>
<tr><td>concealment</td><td id="conceal">-</td></tr>
<tr><td>frames shown</td><td id="shown">0</td></tr></table>
<script src="/live.js"></script></body></html>
"""

_SCRIPT = """"use strict";
// Frames arrive on one long response (/stream): each is a line "number camera_ms length"
// and that many JPEG bytes. The newest complete frame is shown once the previous one is
// on screen; "/shown" reports what is on screen (the server measures latency from it).
window.liveSeen = new Set();
window.liveErrors = 0;
const img = document.getElementById("face");
let pending = null, busy = false;
function show() {
  if (busy || pending === null) return;
  const [n, blob] = pending;
  pending = null;
  busy = true;
  const url = URL.createObjectURL(blob);
  img.onload = () => {
    URL.revokeObjectURL(url);
    busy = false;
    window.liveSeen.add(n);
    document.getElementById("shown").textContent = window.liveSeen.size;
    fetch("/shown?n=" + n, {cache: "no-store"}).catch(e => {});
    show();
  };
  img.onerror = () => { busy = false; window.liveErrors += 1; show(); };
  img.src = url;
}
function concat(a, b) {
  const c = new Uint8Array(a.length + b.length);
  c.set(a);
  c.set(b, a.length);
  return c;
}
async function stream() {
  const r = await fetch("/stream", {cache: "no-store"});
  if (r.status !== 200) throw new Error("stream: HTTP " + r.status);
  const reader = r.body.getReader();
  let buf = new Uint8Array(0);
  for (;;) {
    const {value, done} = await reader.read();
    if (done) return;
    buf = concat(buf, value);
    for (;;) {
      const nl = buf.indexOf(10);
      if (nl < 0) break;
      const [n, cam, len] = new TextDecoder().decode(buf.subarray(0, nl)).split(" ");
      const size = parseInt(len, 10);
      if (buf.length < nl + 1 + size) break;
      pending = [parseInt(n, 10), new Blob([buf.slice(nl + 1, nl + 1 + size)],
                                            {type: "image/jpeg"})];
      buf = buf.slice(nl + 1 + size);
      show();
    }
  }
}
function run() {
  stream().catch(e => { window.liveErrors += 1; }).finally(() => setTimeout(run, 500));
}
function state() {
  fetch("/state", {cache: "no-store"}).then(r => r.json()).then(s => {
    const link = document.getElementById("link");
    link.textContent = s.state;
    link.className = s.state === "good" ? "" : "bad";
    document.getElementById("bitrate").textContent = Math.round(s.bitrate_bps) + " bit/s";
    document.getElementById("loss").textContent = s.lost_frames + " (" +
      (100 * s.loss_ratio).toFixed(1) + " %)";
    document.getElementById("conceal").textContent = s.concealment + " (" +
      s.concealed + " frames)";
  }).catch(e => {}).finally(() => setTimeout(state, 500));
}
run();
state();
"""


def parse_http_url(url: str) -> tuple[str, int]:
    """``(host, port)`` of ``http://HOST:PORT/`` (an empty HOST is 127.0.0.1)."""
    u = urlsplit(url)
    if u.scheme != "http":
        raise ValueError(f"live view URL {url!r}: must start with http://")
    if u.query or u.path not in ("", "/"):
        raise ValueError(f"live view URL {url!r}: only http://HOST:PORT/ (no path or "
                         "options)")
    try:
        port = u.port
    except ValueError:
        raise ValueError(f"live view URL {url!r}: bad port") from None
    if port is None:
        raise ValueError(f"live view URL {url!r} needs a port, e.g. http://127.0.0.1:8080/")
    return u.hostname or "127.0.0.1", port


def live_state(pipe, bitrate_bps: float = 0.0) -> dict:
    """What the page shows beside the face, from a :class:`ReceivePipeline`."""
    if pipe is None:
        return {"state": "starting", "bitrate_bps": 0.0, "lost_frames": 0, "loss_ratio": 0.0,
                "concealment": "", "concealed": 0}
    states = pipe.states
    state = states[-1] if states else "starting"
    rx = pipe.depacketiser.stats
    pb = pipe.playout_stats()
    got = pipe.stats["frames_received"]
    lost = rx.get("lost_frames", 0)
    return {"state": state, "remote_status": pipe.remote_status,
            "bitrate_bps": bitrate_bps,
            "frames_received": got, "lost_frames": lost,
            "loss_ratio": lost / max(1, got + lost),
            "concealment": state if state in ("interpolated", "held", "decaying") else "none",
            "concealed": pb["interpolated"] + pb["held"] + pb["decaying"]}


class _Server(BoundedHTTPServer):
    max_connections = MAX_CLIENTS

    def __init__(self, addr, view: LiveView) -> None:
        self.view = view
        self.address_family = _family(addr[0])
        super().__init__(addr, _Handler)


def _family(host: str) -> int:
    return socket.AF_INET6 if ":" in host else socket.AF_INET


def check_listen(url: str) -> tuple[str, int]:
    """``(host, port)`` of a live view URL whose port can be listened on now (bound and
    released again, as the start would bind it); ValueError naming the URL otherwise."""
    host, port = parse_http_url(url)
    s = socket.socket(_family(host), socket.SOCK_STREAM)
    try:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)   # as the server does
        s.bind((host, port))
    except OSError as e:
        raise ValueError(f"live view {url}: cannot listen on {host}:{port}: "
                         f"{e.strerror or e}") from None
    finally:
        s.close()
    return host, port


class _Handler(DeadlineHandler):
    protocol_version = "HTTP/1.1"
    timeout = 30

    def log_message(self, fmt, *args):      # the journal is not an access log
        log.debug("%s %s", self.client_address[0], fmt % args)

    def _send(self, code: int, ctype: str, body: bytes, headers: dict | None = None) -> None:
        self.send_response(code)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.send_header("Content-Security-Policy",
                         "default-src 'self'; img-src 'self' blob:; style-src 'unsafe-inline'")
        for k, v in (headers or {}).items():
            self.send_header(k, v)
        self.end_headers()
        self.wfile.write(body)

    def _stream(self, view: LiveView) -> None:
        self.close_connection = True
        self.send_response(200)
        self.send_header("Content-Type", "application/octet-stream")
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.send_header("Connection", "close")
        self.end_headers()
        after = 0
        while not view.closed:
            got = view.next_jpeg(after, 0.5)
            if got is None or got[0] == after:
                if self._gone():
                    return                  # no frames to write: notice a closed client
                continue
            after, cam, jpeg = got
            try:
                self.wfile.write(f"{after} {'' if cam is None else cam} {len(jpeg)}\n"
                                 .encode() + jpeg)
                self.wfile.flush()
            except OSError:
                return

    def _gone(self) -> bool:
        """Whether the client closed its end (nothing was written to find out)."""
        try:
            if not select.select([self.connection], [], [], 0)[0]:
                return False
            return not self.connection.recv(1, socket.MSG_PEEK)
        except OSError:
            return True

    def do_GET(self):
        view: LiveView = self.server.view
        u = urlsplit(self.path)
        q = parse_qs(u.query)
        if u.path == "/":
            return self._send(200, "text/html; charset=utf-8", _PAGE.encode())
        if u.path == "/live.js":
            return self._send(200, "text/javascript; charset=utf-8", _SCRIPT.encode())
        if u.path == "/state":
            body = json.dumps({**view.state(), "view": view.summary()}).encode()
            return self._send(200, "application/json", body)
        if u.path == "/stream":
            return self._stream(view)
        if u.path == "/shown":
            try:
                view.shown(int(q.get("n", ["0"])[0]))
            except ValueError:
                return self._send(400, "text/plain", b"n is an integer\n")
            return self._send(204, "text/plain", b"")
        if u.path == "/frame":
            try:
                after = int(q.get("after", ["0"])[0])
            except ValueError:
                return self._send(400, "text/plain", b"after is an integer\n")
            got = view.next_jpeg(after, 2.0)
            if got is None:
                return self._send(503, "text/plain", b"no frame yet\n")
            n, cam_ms, jpeg = got
            return self._send(200, "image/jpeg", jpeg, {
                "X-Frame": str(n), "X-Camera-Ms": "" if cam_ms is None else str(cam_ms)})
        return self._send(404, "text/plain", b"not found\n")


class LiveView(FrameSink):
    """The ``http://`` output (see the module docstring).

    Parameters
    ----------
    url : str
        ``http://HOST:PORT/`` (port 0: any free port, see :attr:`address`).
    quality : int
        JPEG quality.
    """

    FORM = "http://HOST:PORT/"

    @classmethod
    def check(cls, url: DeviceURL, deep: bool = False) -> None:
        """The URL's port can be listened on (as at start)."""
        check_listen(url.url)

    @classmethod
    def from_url(cls, url: DeviceURL, fmt: OutputFormat) -> LiveView:
        return cls(url.url)

    def __init__(self, url: str, quality: int = 80) -> None:
        super().__init__()
        host, port = parse_http_url(url)
        self.quality = quality
        self._cv = threading.Condition()
        self._n = 0
        self._frame: np.ndarray | None = None
        self._cam_ms: dict[int, int] = {}
        self._jpeg: tuple[int, bytes] | None = None
        self._pipe = None
        self.closed = False
        self.latency_ms: collections.deque[float] = collections.deque(maxlen=4096)
        self._bytes: collections.deque[tuple[float, int]] = collections.deque(maxlen=64)
        self.stats = {"served": 0, "encoded": 0}
        try:
            self._srv = _Server((host, port), self)
        except OSError as e:
            raise ValueError(f"live view {url}: cannot listen on {host}:{port}: "
                             f"{e.strerror or e}") from None
        self.address = self._srv.server_address[:2]
        self._t = threading.Thread(target=self._srv.serve_forever, name="live-view",
                                   daemon=True)
        self._t.start()
        log.info("live view on http://%s:%d/", *self.address)

    def attach(self, pipe) -> None:
        """Show ``pipe``'s state (a
        :class:`~firmware_host.receive.pipeline.ReceivePipeline`) beside the face."""
        self._pipe = pipe

    def state(self) -> dict:
        """:func:`live_state`, with the link's bit rate over the last seconds."""
        now = time.monotonic()
        got = self._pipe.stats.get("bytes_received", 0) if self._pipe is not None else 0
        with self._cv:
            self._bytes.append((now, got))
            while len(self._bytes) > 2 and now - self._bytes[0][0] > 5.0:
                self._bytes.popleft()
            (t0, b0) = self._bytes[0]
        rate = 8 * (got - b0) / (now - t0) if now - t0 > 0.2 else 0.0
        return live_state(self._pipe, rate)

    def write(self, frame: np.ndarray) -> None:
        src = getattr(self._pipe, "shown_source", None)
        with self._cv:
            self._n += 1
            self._frame = frame
            if src is not None:
                self._cam_ms[self._n] = int(src[1])
                while len(self._cam_ms) > 256:
                    del self._cam_ms[min(self._cam_ms)]
            self._cv.notify_all()
        self.last = frame
        self.n_frames += 1

    def next_jpeg(self, after: int, timeout: float) -> tuple[int, int | None, bytes] | None:
        """``(number, camera ms, jpeg)`` of the newest frame after ``after``."""
        end = time.monotonic() + timeout
        with self._cv:
            while self._n <= after or self._frame is None:
                left = end - time.monotonic()
                if left <= 0 or (self._frame is not None and after > self._n):
                    break           # a page from before a restart: send what there is
                self._cv.wait(left)
            if self._frame is None:
                return None
            n, frame, cam = self._n, self._frame, self._cam_ms.get(self._n)
            cached = self._jpeg
        if cached is not None and cached[0] == n:
            jpeg = cached[1]
        else:
            ok, buf = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, self.quality])
            jpeg = buf.tobytes()
            self._jpeg = (n, jpeg)
            self.stats["encoded"] += 1
        self.stats["served"] += 1
        return n, cam, jpeg

    def shown(self, n: int) -> None:
        """A page reports frame ``n`` on screen: camera-to-display latency."""
        with self._cv:
            cam = self._cam_ms.get(n)
        if cam is not None:
            lat = ((int(time.monotonic() * 1000) & _MASK) - cam) & _MASK
            if lat < 2**31:
                self.latency_ms.append(float(lat))

    def summary(self) -> dict:
        s = {**self.stats, "frames": self.n_frames, "refused": self._srv.refused}
        if self.latency_ms:
            s["latency_ms_p50"] = float(np.percentile(list(self.latency_ms), 50))
        return s

    def close(self) -> Path | None:
        self.closed = True
        self._srv.shutdown()
        self._srv.server_close()
        return None
