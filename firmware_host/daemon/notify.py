"""The systemd notification protocol (``sd_notify``) over ``$NOTIFY_SOCKET``.

Datagrams such as ``READY=1``, ``STATUS=...``, ``WATCHDOG=1`` and ``STOPPING=1`` go to the
AF_UNIX datagram socket named by ``NOTIFY_SOCKET`` (a leading ``@`` means the abstract
namespace). ``WATCHDOG_USEC`` (and ``WATCHDOG_PID``, when set, naming this process) give
the watchdog period; pings should be sent at half of it. Without ``NOTIFY_SOCKET`` every
call is a no-op, so the daemons run the same outside systemd.
"""

from __future__ import annotations

import logging
import os
import socket
import time

__all__ = ["Notifier"]

log = logging.getLogger(__name__)


class Notifier:
    """Send service state to the service manager.

    Parameters
    ----------
    env : mapping, optional
        Environment to read (default ``os.environ``).
    """

    def __init__(self, env=None) -> None:
        env = os.environ if env is None else env
        path = env.get("NOTIFY_SOCKET", "")
        self.address = ("\0" + path[1:]) if path.startswith("@") else path
        self.sock = None
        if self.address:
            self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
            # never block the pipeline when the manager's queue is full: drop the message
            self.sock.setblocking(False)
        usec = env.get("WATCHDOG_USEC", "")
        pid = env.get("WATCHDOG_PID", "")
        ok = usec.isdigit() and int(usec) > 0 and (not pid or pid == str(os.getpid()))
        #: The watchdog timeout in seconds, or None when there is no watchdog.
        self.watchdog_timeout = int(usec) / 1e6 if ok else None
        self._last_ping = 0.0
        self.dropped = 0
        self.sent: dict[str, int] = {"READY": 0, "STATUS": 0, "WATCHDOG": 0, "STOPPING": 0}

    @property
    def enabled(self) -> bool:
        return self.sock is not None

    def notify(self, **fields) -> bool:
        """Send ``KEY=value`` lines (e.g. ``notify(READY=1, STATUS="running")``)."""
        if self.sock is None:
            return False
        msg = "\n".join(f"{k}={v}" for k, v in fields.items())
        try:
            self.sock.sendto(msg.encode(), self.address)
        except OSError as e:            # BlockingIOError: the manager's queue is full
            self.dropped += 1
            log.debug("sd_notify failed: %s", e)
            return False
        for k in fields:
            if k in self.sent:
                self.sent[k] += 1
        return True

    def ready(self, status: str = "") -> bool:
        return self.notify(READY=1, **({"STATUS": status} if status else {}))

    def status(self, text: str) -> bool:
        return self.notify(STATUS=text.replace("\n", " "))

    def stopping(self) -> bool:
        return self.notify(STOPPING=1)

    def watchdog_due(self, now: float | None = None) -> bool:
        """Whether half the watchdog period has passed since the last ping."""
        if self.watchdog_timeout is None:
            return False
        now = time.monotonic() if now is None else now
        return now - self._last_ping >= self.watchdog_timeout / 2

    def watchdog(self, now: float | None = None) -> bool:
        """Ping the watchdog (call only when the service really makes progress)."""
        self._last_ping = time.monotonic() if now is None else now
        return self.notify(WATCHDOG=1)

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None
