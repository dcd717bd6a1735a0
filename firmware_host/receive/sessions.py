"""A persistent record of accepted sender sessions, for one-way links.

A receiver with a back channel proves a new session fresh by a random challenge the
sender's HELLO must echo (:mod:`vsynth.codec.session`).  On a one-way link (a transmit-only
serial line, a playback) nothing can be asked, so a receiver configured with
``link.sessions_file`` accepts a HELLO that answers no challenge only if its session id
(64 random bits drawn at every sender start) is not on record, and records it before
decoding anything; recorded traffic replayed later, even after a receiver restart, names a
session on record and is refused.  The record keeps the last :data:`MAX_SESSIONS` ids
(a sender restarts far less often than that between replays worth fearing) and is
rewritten atomically (temporary file + rename) on every new session.
"""

from __future__ import annotations

import os
from pathlib import Path

from firmware_host.daemon.config import ConfigError

__all__ = ["SessionFile", "MAX_SESSIONS", "check_sessions_file"]

MAX_SESSIONS = 4096
_MAX_BYTES = MAX_SESSIONS * 17 + 1


class SessionFile:
    """Session ids (hex, one a line) in ``path``; ``seen`` / ``add`` for the receiver."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self._ids: list[int] = []
        try:
            with open(self.path, "rb") as f:
                data = f.read(_MAX_BYTES + 1)
        except FileNotFoundError:
            data = b""
        except OSError as e:
            raise ConfigError(f"link.sessions_file: cannot read {self.path}: {e}") from None
        if len(data) > _MAX_BYTES:
            raise ConfigError(f"link.sessions_file {self.path}: larger than a record of "
                              f"{MAX_SESSIONS} sessions")
        try:
            self._ids = [int(x, 16) for x in data.decode("ascii").split()]
        except (UnicodeDecodeError, ValueError):
            raise ConfigError(f"link.sessions_file {self.path}: not a session record "
                              "(hex ids, one a line)") from None
        self._set = set(self._ids)

    def seen(self, session: int) -> bool:
        return session in self._set

    def add(self, session: int) -> None:
        """Record ``session`` (written to disk before it returns)."""
        if session in self._set:
            return
        self._ids = (self._ids + [session])[-MAX_SESSIONS:]
        self._set = set(self._ids)
        tmp = self.path.with_name(self.path.name + ".tmp")
        tmp.write_text("".join(f"{s:016x}\n" for s in self._ids))
        os.replace(tmp, self.path)


def check_sessions_file(path: str, what: str, settings=None) -> None:
    """``link.sessions_file``, when set: readable and a session record (or not there yet)."""
    if path:
        SessionFile(path)
