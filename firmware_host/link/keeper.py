"""A link that reopens itself: :class:`LinkKeeper` wraps ``firmware_host.link.open_link``.

A serial adapter that vanishes (unplugged) makes reads fail or its writer count errors;
the keeper then closes the link and tries ``open_link(url)`` again every
``reopen_interval`` seconds. A link that stays down longer than ``missing_timeout`` does
not heal by waiting: :meth:`LinkKeeper.ensure` raises :class:`LinkUnavailable` and the
daemon fails, saying why (STATUS, journal), for systemd to restart it. Sending while the
link is down drops the packet (counted): the sender must never block on a dead or slow
peer.
"""

from __future__ import annotations

import functools
import logging
import time

from firmware_host.link import LinkError, open_link

__all__ = ["LinkKeeper", "LinkUnavailable"]

log = logging.getLogger(__name__)


class LinkUnavailable(LinkError):
    """The link could not be opened for longer than the configured timeout."""


class LinkKeeper:
    """Keep a link open.

    Parameters
    ----------
    url : str
    reopen_interval : float
    opener : callable, optional
        ``opener(url, crc=crc) -> Link`` (default :func:`firmware_host.link.open_link`):
        it frames as the keeper was told (an authenticated line carries no CRC).
    on_connect : callable, optional
        Called with no arguments after every successful (re)open.
    missing_timeout : float
        Seconds the link may stay down before :meth:`ensure` raises
        :class:`LinkUnavailable` (0: retry for ever).
    """

    def __init__(self, url: str, reopen_interval: float = 1.0, opener=None,
                 on_connect=None, missing_timeout: float = 0.0, crc: bool = True) -> None:
        self.missing_timeout = missing_timeout
        self._down_since = time.monotonic()
        self.url = url
        self.reopen_interval = reopen_interval
        self._open = functools.partial(opener or open_link, crc=crc)
        self.on_connect = on_connect
        self.link = None
        self._next_try = 0.0
        self._errors_seen = 0
        self.stats = {"opens": 0, "open_failures": 0, "losses": 0, "dropped_down": 0,
                      "sent": 0}
        self.last_error = ""
        self.totals: dict[str, int] = {}
        self._totals_base: dict[str, int] = {}

    @property
    def up(self) -> bool:
        return self.link is not None

    def ensure(self, now: float | None = None) -> bool:
        """Open the link if it is down and a retry is due; True if it is up."""
        if self.link is not None:
            return True
        now = time.monotonic() if now is None else now
        if self.missing_timeout > 0 and now - self._down_since > self.missing_timeout:
            raise LinkUnavailable(f"link {self.url}: cannot open for "
                                  f"{now - self._down_since:.1f}"
                                  f" s (link.missing_timeout): {self.last_error}")
        if now < self._next_try:
            return False
        self._next_try = now + self.reopen_interval
        try:
            self.link = self._open(self.url)
        except (LinkError, OSError) as e:
            self.stats["open_failures"] += 1
            if str(e) != self.last_error:
                log.warning("link %s: cannot open: %s (retrying every %.1f s)", self.url, e,
                            self.reopen_interval)
            self.last_error = str(e)
            return False
        self._errors_seen = self._write_errors()
        self.stats["opens"] += 1
        log.info("link %s: open", self.url)
        self.last_error = ""
        self._totals_base = dict(self.totals)
        if self.on_connect is not None:
            self.on_connect()
        return True

    def _write_errors(self) -> int:
        s = self.link.stats if self.link is not None else {}
        return int(s.get("write_errors", 0))

    def lost(self, why: str) -> None:
        """Declare the link dead: close it; the next :meth:`ensure` reopens."""
        if self.link is None:
            return
        log.warning("link %s: lost (%s); reopening every %.1f s", self.url, why,
                    self.reopen_interval)
        self.last_error = why
        self.stats["losses"] += 1
        self.link_stats()
        try:
            self.link.close()
        except OSError:
            pass
        self.link = None
        self._next_try = time.monotonic() + self.reopen_interval
        self._down_since = time.monotonic()

    def send(self, packet: bytes) -> bool:
        """Queue one packet; False (and counted) if the link is down."""
        if self.link is None:
            self.stats["dropped_down"] += 1
            return False
        try:
            self.link.send(packet)
        except (LinkError, OSError) as e:
            self.lost(str(e))
            self.stats["dropped_down"] += 1
            return False
        self.stats["sent"] += 1
        if self._write_errors() > self._errors_seen:
            self.lost("write errors on the line")
        return True

    def recv(self, timeout: float = 0.0) -> list[bytes]:
        """Packets received (none while down; waits ``timeout`` either way)."""
        if self.link is None:
            if timeout > 0:
                time.sleep(timeout)
            return []
        try:
            return self.link.recv(timeout)
        except (LinkError, OSError) as e:
            self.lost(str(e))
            return []

    def recv_from(self, timeout: float = 0.0) -> list[tuple[bytes, object]]:
        """:meth:`recv` with each packet's source address (None on point-to-point links)."""
        if self.link is None:
            if timeout > 0:
                time.sleep(timeout)
            return []
        try:
            return self.link.recv_from(timeout)
        except (LinkError, OSError) as e:
            self.lost(str(e))
            return []

    def send_to(self, packet: bytes, address) -> None:
        """Send to ``address`` without adopting it as the reply address (dropped if down)."""
        if self.link is None:
            self.stats["dropped_down"] += 1
            return
        try:
            self.link.send_to(packet, address)
        except (LinkError, OSError) as e:
            self.lost(str(e))

    def set_peer(self, address) -> None:
        """The reply address (set by the receiver after an authenticated packet)."""
        if self.link is not None:
            self.link.set_peer(address)

    def link_stats(self) -> dict:
        """The link's counters summed over every (re)opened link."""
        if self.link is not None:
            for k, v in self.link.stats.items():
                self.totals[k] = self._totals_base.get(k, 0) + int(v)
        return dict(self.totals)

    def drain(self, timeout: float = 2.0) -> int:
        """Wait up to ``timeout`` s for queued packets to be written; returns those left."""
        pending = getattr(self.link, "pending", None)
        if pending is None:
            return 0
        deadline = time.monotonic() + timeout
        while pending() and time.monotonic() < deadline:
            time.sleep(0.01)
        return pending()

    def close(self) -> None:
        if self.link is not None:
            self.link_stats()
            try:
                self.link.close()
            finally:
                self.link = None
