"""A threading HTTP server with a bounded number of connections and request deadlines.

:class:`BoundedHTTPServer` serves each connection in its own (daemon) thread, as
:class:`http.server.ThreadingHTTPServer` does, but at most ``max_connections`` at once, and
slow clients cannot hold them:

* a request's line and headers must arrive within ``header_timeout`` seconds in all (not
  per read), and a kept-alive connection may wait that long for its next request; a
  connection past its deadline is shut down by a reaper thread;
* when every slot is taken, a new connection takes the slot of the connection that has
  been sending its headers the longest (a slow client, as a genuine one sends them in
  one go) and is served; only when every slot is serving a request (say, a long
  ``/stream``) is it answered ``503 Service Unavailable`` and closed at once.

Handlers derive from :class:`DeadlineHandler`, which tells the server when a request's
headers are in; a handler reading a body calls :meth:`BoundedHTTPServer.arm` before and
:meth:`BoundedHTTPServer.disarm` after.
"""

from __future__ import annotations

import socket
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

__all__ = ["BoundedHTTPServer", "DeadlineHandler"]

_BUSY = (b"HTTP/1.1 503 Service Unavailable\r\nContent-Length: 0\r\nRetry-After: 1\r\n"
         b"Connection: close\r\n\r\n")


class DeadlineHandler(BaseHTTPRequestHandler):
    """A request handler whose request line and headers must arrive by a deadline (and
    whose idle kept-alive connection is closed after it)."""

    def handle_one_request(self):
        self.server.arm(self.connection)
        try:
            super().handle_one_request()
        finally:
            self.server.disarm(self.connection)

    def parse_request(self):
        ok = super().parse_request()
        self.server.disarm(self.connection)      # headers in: the request is served
        return ok


class BoundedHTTPServer(ThreadingHTTPServer):
    """``ThreadingHTTPServer`` serving at most :attr:`max_connections` connections, each
    request's headers within :attr:`header_timeout` s (see the module docstring).

    Attributes
    ----------
    refused : int
        Connections answered 503 because every slot was serving a request.
    timed_out : int
        Connections shut down because their headers (or next request) were late.
    evicted : int
        Slow connections whose slot went to a new connection.
    """

    daemon_threads = True
    allow_reuse_address = True
    max_connections = 32
    header_timeout = 5.0

    def __init__(self, address, handler, bind_and_activate: bool = True) -> None:
        self._slots = threading.BoundedSemaphore(self.max_connections)
        self.refused = self.timed_out = self.evicted = 0
        self._armed: dict[socket.socket, tuple[float, float]] = {}   # sock: (since, due)
        self._lock = threading.Lock()
        self._closing = threading.Event()
        super().__init__(address, handler, bind_and_activate)
        self._reaper = threading.Thread(target=self._reap, name="http-deadlines", daemon=True)
        self._reaper.start()

    # ---- deadlines -----------------------------------------------------------------------
    def arm(self, sock: socket.socket) -> None:
        """``sock`` must send what it owes (headers, a body) within :attr:`header_timeout`."""
        now = time.monotonic()
        with self._lock:
            self._armed[sock] = (now, now + self.header_timeout)

    def disarm(self, sock: socket.socket) -> None:
        """``sock`` sent it: no deadline."""
        with self._lock:
            self._armed.pop(sock, None)

    def _cut(self, sock: socket.socket) -> None:
        try:
            sock.shutdown(socket.SHUT_RDWR)      # its handler's read returns: slot freed
        except OSError:
            pass

    def _reap(self) -> None:
        while not self._closing.wait(0.2):
            now = time.monotonic()
            with self._lock:
                late = [s for s, (_, due) in self._armed.items() if due <= now]
                for s in late:
                    del self._armed[s]
            for s in late:
                self.timed_out += 1
                self._cut(s)

    def _evict_slowest(self) -> bool:
        """Shut down the connection sending its headers the longest; False if none is."""
        with self._lock:
            if not self._armed:
                return False
            sock = min(self._armed, key=lambda s: self._armed[s][0])
            del self._armed[sock]
        self.evicted += 1
        self._cut(sock)
        return True

    # ---- slots ---------------------------------------------------------------------------
    def process_request(self, request, client_address):
        got = self._slots.acquire(blocking=False)
        if not got and self._evict_slowest():
            got = self._slots.acquire(timeout=1.0)
        if not got:
            self.refused += 1
            try:
                request.sendall(_BUSY)
            except OSError:
                pass
            self.shutdown_request(request)
            return
        try:
            super().process_request(request, client_address)
        except BaseException:
            self._slots.release()
            raise

    def process_request_thread(self, request, client_address):
        try:
            super().process_request_thread(request, client_address)
        finally:
            self.disarm(request)
            self._slots.release()

    def server_close(self):
        self._closing.set()
        super().server_close()
