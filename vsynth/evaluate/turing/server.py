"""The viewers' web app: standard library only (``http.server`` and ``sqlite3``).

Routes
------
``GET /``
    The page (:mod:`._page`).
``GET /clips/<32 hex digits>.mp4``
    A clip of the study, by id (byte ranges supported); nothing else on disk is served.
``POST /api/start`` ``{}``
    A new anonymous viewer: ``{"viewer": id, "total": n}``.
``POST /api/next`` ``{"viewer": id}``
    ``{"done": bool, "position": i, "total": n, "clip": id, "url": "/clips/<id>.mp4"}``.
``POST /api/answer`` ``{"viewer", "clip", "answer", "elapsed_ms", "replays", "watched"}``
    Records one answer: 200 ``{"ok": true, "answered": k, "total": n}``; 409 for a clip
    already answered (a replayed request) or not current; 400 for malformed input.

Bad input gets a 4xx JSON reply ``{"error": message}``, never a 500.
"""

from __future__ import annotations

import ipaddress
import json
import logging
import os
import re
import socket
import sys
from http import HTTPStatus
from pathlib import Path
from urllib.parse import urlsplit

from vsynth.httpserve import BoundedHTTPServer, DeadlineHandler

from ._page import PAGE_CSP, PAGE_HTML
from .store import ANSWERS, AnswerStore, StoreError
from .study import CLIP_ID_RE, Study, load_study

__all__ = ["MAX_BODY", "MAX_VIEWERS", "MAX_CONNECTIONS", "TuringServer", "make_server", "serve"]

log = logging.getLogger("vsynth.turing.server")

MAX_BODY = 4096
MAX_VIEWERS = 10000
#: Connections served at once (a viewer's browser opens a few).
MAX_CONNECTIONS = 64
_CLIP_PATH = re.compile(r"/clips/([0-9a-f]{32})\.mp4")
_VIEWER_RE = re.compile(r"[0-9a-f]{32}")
_RANGE = re.compile(r"bytes=(\d*)-(\d*)")
_FIELDS = {
    "/api/start": {},
    "/api/next": {"viewer": (str, True)},
    "/api/answer": {"viewer": (str, True), "clip": (str, True), "answer": (str, True),
                    "elapsed_ms": (int, False), "replays": (int, False),
                    "watched": (bool, False)},
}
_INT_RANGE = {"elapsed_ms": (0, 24 * 3600 * 1000), "replays": (0, 10000)}


class ApiError(Exception):
    """A refused request: HTTP status and a message for the viewer."""

    def __init__(self, status: int, message: str):
        super().__init__(message)
        self.status, self.message = status, message


def _validate(route: str, body: object) -> dict:
    """Check a decoded JSON body against the route's fields; return it."""
    if not isinstance(body, dict):
        raise ApiError(400, "the request body must be a JSON object")
    spec = _FIELDS[route]
    unknown = sorted(set(body) - set(spec))
    if unknown:
        raise ApiError(400, f"unknown fields: {', '.join(map(str, unknown))[:200]}")
    for name, (typ, required) in spec.items():
        if name not in body:
            if required:
                raise ApiError(400, f"missing field {name!r}")
            continue
        v = body[name]
        # bool is an int in Python: refuse it where an int is wanted, and vice versa
        if not isinstance(v, typ) or (typ is int and isinstance(v, bool)):
            raise ApiError(400, f"field {name!r} must be of type {typ.__name__}")
        if typ is int:
            lo, hi = _INT_RANGE[name]
            if not lo <= v <= hi:
                raise ApiError(400, f"field {name!r} must be within [{lo}, {hi}]")
    if "viewer" in spec and not _VIEWER_RE.fullmatch(body["viewer"]):
        raise ApiError(400, "field 'viewer' must be a viewer id (32 hex digits)")
    if "clip" in spec and not CLIP_ID_RE.fullmatch(body["clip"]):
        raise ApiError(400, "field 'clip' must be a clip id (32 hex digits)")
    if "answer" in spec and body["answer"] not in ANSWERS:
        raise ApiError(400, "field 'answer' must be 'real' or 'synthetic'")
    return body


class _Handler(DeadlineHandler):
    server: TuringServer
    protocol_version = "HTTP/1.1"
    server_version = "vsynth-turing"
    sys_version = ""
    timeout = 30  # seconds a connection may stay silent

    def log_message(self, fmt, *args):  # to logging, not stderr
        log.debug("%s %s", self.address_string(), fmt % args)

    # -- replies ---------------------------------------------------------------------------
    def _headers(self, status: int, ctype: str, length: int, extra: dict | None = None):
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(length))
        self.send_header("X-Content-Type-Options", "nosniff")
        self.send_header("Referrer-Policy", "no-referrer")
        self.send_header("Cache-Control", "no-store")
        for k, v in (extra or {}).items():
            self.send_header(k, v)
        self.end_headers()

    def _json(self, status: int, obj: dict) -> None:
        data = json.dumps(obj).encode()
        self._headers(status, "application/json; charset=utf-8", len(data))
        if self.command != "HEAD":
            self.wfile.write(data)

    def _error(self, status: int, message: str) -> None:
        self._json(status, {"error": message})

    def send_error(self, code, message=None, explain=None):
        """Errors of ``http.server`` itself (bad request line, headers too long) as JSON."""
        self.close_connection = True
        try:
            phrase = HTTPStatus(code).phrase
        except ValueError:
            phrase = "error"
        self._error(code, message or phrase)

    def _guard(self, fn) -> None:
        try:
            fn()
        except ApiError as e:
            self._error(e.status, e.message)
        except StoreError as e:
            self._error(e.status, e.message)
        except (BrokenPipeError, ConnectionResetError, TimeoutError):
            self.close_connection = True
        except Exception:  # a bug, not bad input: log it, keep serving
            log.exception("internal error on %s %s", self.command, self.path)
            self.close_connection = True
            try:
                self._error(500, "internal server error")
            except OSError:
                pass

    # -- methods ---------------------------------------------------------------------------
    def do_GET(self):
        self._guard(self._get)

    def do_HEAD(self):
        self._guard(self._get)

    def do_POST(self):
        self._guard(self._post)

    def _refuse_method(self):
        self.close_connection = True
        self._error(405, f"method {self.command} is not allowed")

    do_PUT = do_DELETE = do_PATCH = do_OPTIONS = _refuse_method

    def _get(self) -> None:
        path = urlsplit(self.path).path
        if path == "/":
            self._headers(200, "text/html; charset=utf-8", len(PAGE_HTML),
                          {"Content-Security-Policy": PAGE_CSP})
            if self.command != "HEAD":
                self.wfile.write(PAGE_HTML)
            return
        m = _CLIP_PATH.fullmatch(path)
        if not m:
            raise ApiError(404, "not found")
        try:
            file = self.server.study.clip_path(m.group(1))
        except KeyError:
            raise ApiError(404, "no such clip") from None
        self._send_file(file)

    def _send_file(self, file: Path) -> None:
        try:
            f = open(file, "rb")
        except OSError:
            raise ApiError(404, "clip file is missing") from None
        with f:
            size = os.fstat(f.fileno()).st_size
            start, end, status = 0, size - 1, 200
            rng = self.headers.get("Range")
            if rng:
                m = _RANGE.fullmatch(rng.strip())
                if not m or (not m.group(1) and not m.group(2)):
                    raise ApiError(416, "unsupported Range header")
                if m.group(1):
                    start = int(m.group(1))
                    end = min(int(m.group(2)), size - 1) if m.group(2) else size - 1
                else:  # suffix range: the last N bytes
                    start = max(0, size - int(m.group(2)))
                if start >= size or start > end:
                    self._headers(416, "application/json", 0,
                                  {"Content-Range": f"bytes */{size}"})
                    return
                status = 206
            extra = {"Accept-Ranges": "bytes"}
            if status == 206:
                extra["Content-Range"] = f"bytes {start}-{end}/{size}"
            self._headers(status, "video/mp4", end - start + 1, extra)
            if self.command == "HEAD":
                return
            f.seek(start)
            left = end - start + 1
            while left > 0:
                chunk = f.read(min(65536, left))
                if not chunk:
                    break
                self.wfile.write(chunk)
                left -= len(chunk)

    def _read_body(self) -> object:
        if "chunked" in self.headers.get("Transfer-Encoding", "").lower():
            self.close_connection = True
            raise ApiError(411, "chunked bodies are not accepted; send Content-Length")
        length = self.headers.get("Content-Length")
        if length is None or not length.strip().isdigit():
            self.close_connection = True
            raise ApiError(411, "a Content-Length header is required")
        n = int(length)
        if n > MAX_BODY:
            self.close_connection = True  # do not read it
            raise ApiError(413, f"request body too large (at most {MAX_BODY} bytes)")
        ctype = self.headers.get("Content-Type", "").split(";")[0].strip().lower()
        self.server.arm(self.connection)           # the body is due as the headers were
        try:
            raw = self.rfile.read(n)
        finally:
            self.server.disarm(self.connection)
        if len(raw) != n:
            self.close_connection = True
            raise ApiError(400, "request body shorter than its Content-Length")
        if ctype != "application/json":
            raise ApiError(415, "the request body must be application/json")
        try:
            return json.loads(raw.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError, RecursionError):
            raise ApiError(400, "the request body is not valid JSON") from None

    def _post(self) -> None:
        path = urlsplit(self.path).path
        if path not in _FIELDS:
            self.close_connection = True
            raise ApiError(404, "not found")
        body = _validate(path, self._read_body())
        store, study = self.server.store, self.server.study
        total = len(study.order)
        if path == "/api/start":
            self._json(200, {"viewer": store.new_viewer(limit=self.server.max_viewers),
                             "total": total})
        elif path == "/api/next":
            pos, clip = store.next_clip(body["viewer"])
            self._json(200, {"done": clip is None, "position": pos, "total": total,
                             "clip": clip, "url": f"/clips/{clip}.mp4" if clip else None})
        else:
            k = store.record(body["viewer"], body["clip"], body["answer"],
                             elapsed_ms=body.get("elapsed_ms"), replays=body.get("replays"),
                             watched=body.get("watched"))
            self._json(200, {"ok": True, "answered": k, "total": total, "done": k >= total})


class TuringServer(BoundedHTTPServer):
    """A threading HTTP server holding one study and its answer store; at most
    :data:`MAX_CONNECTIONS` connections are served at once (more get 503)."""

    request_queue_size = 64
    max_connections = MAX_CONNECTIONS
    max_viewers = MAX_VIEWERS

    def __init__(self, address, study: Study, store: AnswerStore):
        self.study, self.store = study, store
        super().__init__(address, _Handler)

    def server_close(self):
        super().server_close()
        self.store.close()

    def handle_error(self, request, client_address):  # pragma: no cover - logged only
        log.debug("connection error from %s", client_address, exc_info=True)


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def make_server(study_dir: str | os.PathLike, host: str = "127.0.0.1",
                port: int = 8000) -> TuringServer:
    """Check the study, open its answer store and bind (port 0 picks a free port)."""
    study = load_study(study_dir)
    store = AnswerStore(study)
    if not _is_loopback(host):
        log.warning("binding to %s: the study is reachable from other machines", host)
    cls = TuringServer
    if ":" in host:
        cls = type("TuringServer6", (TuringServer,), {"address_family": socket.AF_INET6})
    return cls((host, port), study, store)


def serve(study_dir: str | os.PathLike, host: str = "127.0.0.1", port: int = 8000) -> None:
    """Serve a study until interrupted."""
    srv = make_server(study_dir, host, port)
    h, p = srv.server_address[:2]
    # Always shown (not a log line that -q or the default level would hide): the address.
    print(f"serving study {srv.study.study_id} ({len(srv.study.order)} clips) at "
          f"http://{f'[{h}]' if ':' in h else h}:{p}/ ; answers in {srv.store.path}",
          file=sys.stderr, flush=True)
    try:
        srv.serve_forever()
    finally:
        srv.server_close()
