"""A threading HTTP server with a bounded number of connections.

:class:`BoundedHTTPServer` serves each connection in its own (daemon) thread, as
:class:`http.server.ThreadingHTTPServer` does, but at most ``max_connections`` at once: a
connection beyond that is answered ``503 Service Unavailable`` and closed at once, so a
flood of clients can neither exhaust threads nor starve the ones being served.
"""

from __future__ import annotations

import threading
from http.server import ThreadingHTTPServer

__all__ = ["BoundedHTTPServer"]

_BUSY = (b"HTTP/1.1 503 Service Unavailable\r\nContent-Length: 0\r\nRetry-After: 1\r\n"
         b"Connection: close\r\n\r\n")


class BoundedHTTPServer(ThreadingHTTPServer):
    """``ThreadingHTTPServer`` serving at most :attr:`max_connections` connections.

    Attributes
    ----------
    refused : int
        Connections answered 503 because every slot was taken.
    """

    daemon_threads = True
    allow_reuse_address = True
    max_connections = 32

    def __init__(self, address, handler, bind_and_activate: bool = True) -> None:
        self._slots = threading.BoundedSemaphore(self.max_connections)
        self.refused = 0
        super().__init__(address, handler, bind_and_activate)

    def process_request(self, request, client_address):
        if not self._slots.acquire(blocking=False):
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
            self._slots.release()
