"""The bounded threading HTTP server the Turing server and the live view share."""

from __future__ import annotations

import socket
import threading
import time
import urllib.error
import urllib.request
from http.server import BaseHTTPRequestHandler

import pytest

from vsynth.evaluate.turing.server import MAX_CONNECTIONS, TuringServer
from vsynth.httpserve import BoundedHTTPServer


class _Hello(BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"

    def do_GET(self):
        self.send_response(200)
        self.send_header("Content-Length", "2")
        self.end_headers()
        self.wfile.write(b"ok")

    def log_message(self, *a):
        pass


def test_connections_beyond_the_limit_get_503_and_slots_come_back():
    srv = type("S", (BoundedHTTPServer,), {"max_connections": 3})(("127.0.0.1", 0), _Hello)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    url = f"http://127.0.0.1:{srv.server_address[1]}/"
    idle = [socket.create_connection(srv.server_address) for _ in range(3)]  # hold every slot
    try:
        time.sleep(0.2)
        with pytest.raises(urllib.error.HTTPError) as e:
            urllib.request.urlopen(url, timeout=5)
        assert e.value.code == 503 and srv.refused == 1
    finally:
        for s in idle:
            s.close()
    time.sleep(0.2)
    assert urllib.request.urlopen(url, timeout=5).read() == b"ok"
    srv.shutdown()
    srv.server_close()


def test_the_turing_server_is_bounded():
    assert issubclass(TuringServer, BoundedHTTPServer)
    assert TuringServer.max_connections == MAX_CONNECTIONS <= 256
