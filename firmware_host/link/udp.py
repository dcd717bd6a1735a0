"""UDP links: one packet per datagram, no framing.

* ``udp://HOST:PORT`` -- send to HOST:PORT (the capture box); replies come back to the
  same socket, and only datagrams from HOST:PORT are taken (others are counted in
  ``stats["foreign"]``): a sender hears only its configured peer.
* ``udp://@:PORT`` (all interfaces) or ``udp://BIND_ADDR:PORT?listen=1`` (one address) --
  bind and receive (the receiver); ``send`` replies to the address set by
  :meth:`UdpLink.set_peer`, which the receiver calls only for a packet that verified under
  its session: a datagram from anywhere else never becomes the reply address
  (:meth:`UdpLink.send_to` answers a source without adopting it).

Options: ``listen`` (0), ``bind`` (a sender's local address, ``ADDR`` or ``ADDR:PORT``;
default any), ``max_packet`` (1024; bigger datagrams are dropped), ``repeat`` (1; 2 sends
every datagram twice, for lossy paths; receivers drop the duplicates).
"""

from __future__ import annotations

import select
import socket

from firmware_host.link.base import Link, LinkError
from firmware_host.urls import DeviceURL, Spec
from vsynth.codec import MAX_PACKET

__all__ = ["UdpLink"]


class UdpLink(Link):
    """Datagram packet link."""

    FORM = "udp://HOST:PORT"
    OPTIONS = {"listen": Spec(bool, False, "bind HOST:PORT and receive"),
               "max_packet": Spec(int, MAX_PACKET, "largest datagram accepted", minval=16,
                                  maxval=65536),
               "repeat": Spec(int, 1, "copies of every datagram", minval=1, maxval=4),
               "bind": Spec(str, "", "a sender's local address, ADDR or ADDR:PORT")}

    @classmethod
    def check(cls, url: DeviceURL, deep: bool = False) -> None:
        """Opened and closed again: the host resolved, a port to listen on bound (a port in
        use is refused). A host name that does not resolve is refused only when ``deep``:
        at boot the name service may not be up yet, so the link keeper waits for it."""
        try:
            cls(url).close()
        except LinkError as e:
            if deep or not isinstance(e.__cause__, socket.gaierror):
                raise

    def __init__(self, url: DeviceURL) -> None:
        super().__init__()
        o = url.read(self.OPTIONS)
        listen = o["listen"] or url.url.startswith("udp://@")
        if url.port is None:
            raise LinkError(f"udp:// link needs a port: {url.url!r}")
        host = url.host or ("0.0.0.0" if listen else "")
        if not host:
            raise LinkError(f"{url.url!r} has no host: udp://HOST:PORT sends, "
                            f"udp://@:{url.port} listens")
        self.max_packet, self.repeat = o["max_packet"], o["repeat"]
        self.listen = listen
        try:
            fam = socket.getaddrinfo(host, url.port, type=socket.SOCK_DGRAM)[0]
            self.sock = socket.socket(fam[0], socket.SOCK_DGRAM)
            self.sock.setblocking(False)
            if listen:
                self.sock.bind(fam[4])
                self.peer = None
            else:
                self.peer = fam[4]
                if o["bind"]:
                    addr, _, port = o["bind"].rpartition(":") if ":" in o["bind"] else \
                        (o["bind"], "", "0")
                    self.sock.bind((addr.strip("[]"), int(port or 0)))
        except OSError as e:
            raise LinkError(f"cannot open UDP link {url.url!r}: {e}") from e
        self.stats.update(oversize=0, send_errors=0, foreign=0)

    @property
    def address(self) -> tuple:
        """The local socket address (e.g. to learn an ephemeral port)."""
        return self.sock.getsockname()

    def send(self, packet: bytes) -> None:
        self._check_open()
        if self.peer is None:
            self.stats["dropped"] += 1   # a receiver that has heard nobody yet
            return
        self.send_to(packet, self.peer)

    def send_to(self, packet: bytes, address) -> None:
        self._check_open()
        try:
            for _ in range(self.repeat):
                self.sock.sendto(packet, address)
            self.stats["sent"] += 1
        except (BlockingIOError, InterruptedError):
            self.stats["dropped"] += 1
        except (OSError, TypeError, ValueError):
            self.stats["send_errors"] += 1   # e.g. ICMP port unreachable: keep going

    def set_peer(self, address) -> None:
        if self.listen and address is not None:
            self.peer = address

    def recv(self, timeout: float = 0.0) -> list[bytes]:
        return [p for p, _ in self.recv_from(timeout)]

    def recv_from(self, timeout: float = 0.0) -> list[tuple[bytes, object]]:
        self._check_open()
        out: list[tuple[bytes, object]] = []
        r, _, _ = select.select([self.sock], [], [], max(0.0, timeout))
        while r:
            try:
                data, addr = self.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break  # ICMP errors surface here on Linux; the next datagram is fine
            if len(data) > self.max_packet or not data:
                self.stats["oversize"] += 1
                continue
            if not self.listen and addr[:2] != self.peer[:2]:
                self.stats["foreign"] += 1     # a sender hears its configured peer only
                continue
            out.append((data, addr))
            self.stats["received"] += 1
            if len(out) >= 256:
                break
        return out

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self.sock.close()
