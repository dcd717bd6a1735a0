"""The web app's API: the whole flow, bad input refused with 4xx, answers survive a kill."""

from __future__ import annotations

import http.client
import json
import os
import signal
import socket
import sqlite3
import subprocess
import sys
import time
from pathlib import Path
from urllib.parse import urlsplit

import pytest

from vsynth.cli import EXIT_DATA, main
from vsynth.evaluate.turing import make_server
from vsynth.evaluate.turing.server import _Handler

REPO = Path(__file__).resolve().parents[4]


def request(url, method, path, body=None, headers=None, raw=None):
    """One request on a fresh connection: (status, decoded JSON or bytes, headers)."""
    u = urlsplit(url)
    c = http.client.HTTPConnection(u.hostname, u.port, timeout=10)
    h = dict(headers or {})
    data = raw if raw is not None else (None if body is None else json.dumps(body).encode())
    if data is not None and "Content-Type" not in h:
        h["Content-Type"] = "application/json"
    try:
        c.request(method, path, body=data, headers=h)
        r = c.getresponse()
        payload = r.read()
    finally:
        c.close()
    if r.getheader("Content-Type", "").startswith("application/json") and payload:
        payload = json.loads(payload)
    return r.status, payload, dict(r.getheaders())


def start(url):
    st, d, _ = request(url, "POST", "/api/start", {})
    assert st == 200
    return d["viewer"]


def test_full_flow(server, study):
    url = server.url
    st, page, hdr = request(url, "GET", "/")
    assert st == 200 and b"Real or synthetic?" in page
    assert "script-src 'sha256-" in hdr["Content-Security-Policy"]
    v = start(url)
    seen = []
    for i in range(8):
        st, d, _ = request(url, "POST", "/api/next", {"viewer": v})
        assert st == 200 and d["position"] == i and not d["done"] and d["total"] == 8
        st, blob, h = request(url, "GET", d["url"])
        assert st == 200 and h["Content-Type"] == "video/mp4"
        assert blob == study.clip_path(d["clip"]).read_bytes()
        st, r, _ = request(url, "POST", "/api/answer",
                           {"viewer": v, "clip": d["clip"], "answer": "real",
                            "elapsed_ms": 1234, "replays": 1, "watched": True})
        assert st == 200 and r["answered"] == i + 1
        seen.append(d["clip"])
    assert seen == study.viewer_order(v)
    st, d, _ = request(url, "POST", "/api/next", {"viewer": v})
    assert st == 200 and d["done"] and d["clip"] is None
    rows = server.store.answers()
    assert [r["clip"] for r in rows] == seen
    assert rows[0]["elapsed_ms"] == 1234 and rows[0]["replays"] == 1 and rows[0]["watched"] == 1
    assert all(r["answered_at"] >= r["shown_at"] for r in rows)
    # another viewer sees another (seeded) order
    w = start(url)
    assert w != v
    _, d, _ = request(url, "POST", "/api/next", {"viewer": w})
    assert d["clip"] == study.viewer_order(w)[0]


def test_range_requests(server, study):
    _, d, _ = request(server.url, "POST", "/api/next", {"viewer": start(server.url)})
    full = study.clip_path(d["clip"]).read_bytes()
    st, part, h = request(server.url, "GET", d["url"], headers={"Range": "bytes=10-19"})
    assert st == 206 and part == full[10:20]
    assert h["Content-Range"] == f"bytes 10-19/{len(full)}"
    st, part, _ = request(server.url, "GET", d["url"], headers={"Range": "bytes=-5"})
    assert st == 206 and part == full[-5:]
    st, _, _ = request(server.url, "GET", d["url"], headers={"Range": f"bytes={len(full)}-"})
    assert st == 416
    st, _, _ = request(server.url, "GET", d["url"], headers={"Range": "lines=1-2"})
    assert st == 416


def test_replayed_and_out_of_order_answers_are_refused(server, study):
    url, v = server.url, start(server.url)
    _, d, _ = request(url, "POST", "/api/next", {"viewer": v})
    body = {"viewer": v, "clip": d["clip"], "answer": "synthetic"}
    assert request(url, "POST", "/api/answer", body)[0] == 200
    st, r, _ = request(url, "POST", "/api/answer", body)  # the same request again
    assert st == 409 and "already been answered" in r["error"]
    st, r, _ = request(url, "POST", "/api/answer", {**body, "answer": "real"})
    assert st == 409 and "already been answered" in r["error"]
    later = study.viewer_order(v)[5]
    st, r, _ = request(url, "POST", "/api/answer", {**body, "clip": later})
    assert st == 409 and "not the viewer's current clip" in r["error"]
    st, r, _ = request(url, "POST", "/api/answer", {**body, "clip": "0" * 32})
    assert st == 404
    st, r, _ = request(url, "POST", "/api/answer", {**body, "viewer": "f" * 32})
    assert st == 403 and "unknown viewer" in r["error"]
    rows = server.store.answers()
    assert len(rows) == 1 and rows[0]["answer"] == "synthetic"  # the first answer stands


BAD_BODIES = [
    (b"{not json", 400, "not valid JSON"),
    (b"\xff\xfe", 400, "not valid JSON"),
    (b"[1, 2]", 400, "JSON object"),
    (b'"real"', 400, "JSON object"),
    (b"null", 400, "JSON object"),
    (b'{"viewer": 5, "clip": "x", "answer": "real"}', 400, "type str"),
    (b'{"clip": "x", "answer": "real"}', 400, "missing field 'viewer'"),
    (b'{"viewer": "V", "clip": "C", "answer": "maybe"}', 400, "'real' or 'synthetic'"),
    (b'{"viewer": "V", "clip": "C", "answer": "real", "extra": 1}', 400, "unknown fields"),
    (b'{"viewer": "V", "clip": "C", "answer": "real", "elapsed_ms": true}', 400, "type int"),
    (b'{"viewer": "V", "clip": "C", "answer": "real", "elapsed_ms": -1}', 400, "within"),
    (b'{"viewer": "V", "clip": "C", "answer": "real", "elapsed_ms": 1e3}', 400, "type int"),
    (b'{"viewer": "V", "clip": "C", "answer": "real", "replays": 99999999999}', 400,
     "within"),
    (b'{"viewer": "V", "clip": "C", "answer": "real", "watched": 1}', 400, "type bool"),
    (b'{"viewer": "../../key.json", "clip": "C", "answer": "real"}', 400, "viewer id"),
    (b'{"viewer": "V", "clip": "../key", "answer": "real"}', 400, "clip id"),
    (b"[" * 100000, 413, "too large"),
    (b"[" * 4000, 400, ""),
]


def test_malformed_requests_get_4xx_and_the_server_lives(server, study, caplog, monkeypatch):
    url, v = server.url, start(server.url)
    _, d, _ = request(url, "POST", "/api/next", {"viewer": v})
    for raw, status, msg in BAD_BODIES:
        raw = raw.replace(b'"V"', f'"{v}"'.encode()).replace(b'"C"', f'"{d["clip"]}"'.encode())
        st, r, _ = request(url, "POST", "/api/answer", raw=raw)
        assert st == status, (raw[:60], st, r)
        assert msg in r["error"], (raw[:60], r)
    # wrong content type, missing length, wrong routes and methods, path traversal
    st, r, _ = request(url, "POST", "/api/answer", raw=b"{}",
                       headers={"Content-Type": "text/plain"})
    assert st == 415
    st, r, _ = request(url, "POST", "/api/next", headers={"Content-Length": "abc"}, raw=b"")
    assert st == 411
    for path in ["/key.json", "/clips/../key.json", "/clips/%2e%2e/key.json",
                 f"/clips/{d['clip']}", f"/clips/{d['clip'].upper()}.mp4", "/manifest.json",
                 "/answers.sqlite", "/clips/" + "a" * 32 + ".mp4", "//etc/passwd"]:
        st, r, _ = request(url, "GET", path)
        assert st == 404, path
        assert b"vsynth-turing-key" not in json.dumps(r).encode()
    assert request(url, "POST", "/api/nope", {})[0] == 404
    assert request(url, "POST", "/api/start", {"viewer": v})[0] == 400
    server.max_viewers = 1
    st, r, _ = request(url, "POST", "/api/start", {})
    assert st == 503 and "already has 1 viewers" in r["error"]
    assert request(url, "DELETE", "/")[0] == 405
    assert request(url, "PUT", "/api/answer", {})[0] == 405
    # garbage request lines and headers
    u = urlsplit(url)
    for junk, want in [(b"\x00\x01GARBAGE\r\n\r\n", b"error"),
                       (b"GET / HTTP/x\r\n\r\n", b"Bad request version"),
                       (b"GET / HTTP/1.1\r\n" + b"X: y\r\n" * 200 + b"\r\n", b"HTTP/1.1 431"),
                       (b"GET /" + b"a" * 70000 + b" HTTP/1.1\r\n\r\n", b"HTTP/1.1 414")]:
        with socket.create_connection((u.hostname, u.port), timeout=5) as s:
            s.sendall(junk)
            reply = s.recv(4096)
        assert want in reply, (junk[:30], reply[:100])
    # a body that never arrives: the connection times out and is closed, no 500
    monkeypatch.setattr(_Handler, "timeout", 0.3)
    with socket.create_connection((u.hostname, u.port), timeout=5) as s:
        s.sendall(b"POST /api/answer HTTP/1.1\r\nContent-Type: application/json\r\n"
                  b"Content-Length: 100\r\n\r\n{\"viewer\"")
        assert s.recv(4096) == b""  # closed without a reply
    # still serving, nothing recorded, no internal error logged
    assert request(url, "POST", "/api/next", {"viewer": v})[1]["clip"] == d["clip"]
    assert server.store.answers() == []
    assert "internal error" not in caplog.text


def test_server_refuses_a_study_with_missing_clips(study, caplog):
    victim = study.order[0]
    (study.path / "clips" / f"{victim}.mp4").unlink()
    with pytest.raises(Exception, match=f"missing or empty: clips/{victim}.mp4"):
        make_server(study.path, "127.0.0.1", 0)
    assert main(["turing", "serve", str(study.path), "--port", "0"]) == EXIT_DATA
    assert "clips are missing" in caplog.text


def test_answers_survive_a_kill(study):
    """SIGKILL the server right after answers were acknowledged: none is lost."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    p = subprocess.Popen([sys.executable, "-m", "vsynth.cli", "turing", "serve",
                          str(study.path), "--port", "0"], cwd=REPO, env=env,
                         stderr=subprocess.PIPE, text=True)
    try:
        url = None
        t_end = time.monotonic() + 30
        while url is None and time.monotonic() < t_end:
            line = p.stderr.readline()
            if "serving study" in line:
                url = line.split(" at ")[1].split()[0].rstrip("/")
            elif not line and p.poll() is not None:
                break
        assert url, "server did not start"
        v = start(url)
        for _ in range(5):
            _, d, _ = request(url, "POST", "/api/next", {"viewer": v})
            assert request(url, "POST", "/api/answer",
                           {"viewer": v, "clip": d["clip"], "answer": "real"})[0] == 200
        p.send_signal(signal.SIGKILL)
        p.wait(10)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(10)
        p.stderr.close()
    with sqlite3.connect(study.path / "answers.sqlite") as c:
        assert c.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        assert c.execute("SELECT COUNT(*) FROM answers").fetchone()[0] == 5


def test_concurrent_viewers_and_racing_duplicates(server, study):
    """Viewers answering at once all get recorded; a duplicate racing its original loses."""
    from concurrent.futures import ThreadPoolExecutor

    url = server.url

    def one_viewer(_):
        v = start(url)
        codes = []
        for _ in range(len(study.order)):
            _, d, _ = request(url, "POST", "/api/next", {"viewer": v})
            body = {"viewer": v, "clip": d["clip"], "answer": "real"}
            with ThreadPoolExecutor(2) as ex:  # the same answer sent twice at once
                codes.append(sorted(f.result()[0] for f in
                                    [ex.submit(request, url, "POST", "/api/answer", body)
                                     for _ in range(2)]))
        return codes

    with ThreadPoolExecutor(6) as ex:
        results = list(ex.map(one_viewer, range(6)))
    assert all(c == [200, 409] for codes in results for c in codes)
    rows = server.store.answers()
    assert len(rows) == 6 * len(study.order)
    assert len({(r["viewer"], r["clip"]) for r in rows}) == len(rows)


def test_server_refuses_a_foreign_or_corrupt_answer_database(study, tmp_path):
    from turing_clips import sentence_clips

    from vsynth.errors import FormatError
    from vsynth.evaluate.turing import write_study

    (study.path / "answers.sqlite").write_bytes(b"this is not a database" * 100)
    with pytest.raises(FormatError, match="not a usable answer database"):
        make_server(study.path, "127.0.0.1", 0)
    other = write_study(tmp_path / "other", sentence_clips(1), seed=1)
    srv = make_server(other.path, "127.0.0.1", 0)
    srv.server_close()
    (study.path / "answers.sqlite").unlink()
    (other.path / "answers.sqlite").rename(study.path / "answers.sqlite")
    with pytest.raises(FormatError, match="holds answers of study"):
        make_server(study.path, "127.0.0.1", 0)
