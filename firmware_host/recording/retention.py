"""Retention: the oldest recordings of a base deleted beyond age, size and free-space limits,
so that recording never fills the disk."""

from __future__ import annotations

import logging
import shutil
import time
from pathlib import Path

from firmware_host.recording.names import recordings

__all__ = ["Retention", "prune", "free_mb"]

log = logging.getLogger(__name__)


class Retention:
    """Retention limits over the finished recordings of each base: ``keep_days`` (0: no
    age limit), ``keep_mb`` (0: no size limit) and ``keep_free_mb`` (0: none), the free
    space the file system keeps, so that recording never fills the disk."""

    def __init__(self, keep_days: float = 0.0, keep_mb: float = 0.0,
                 keep_free_mb: float = 0.0) -> None:
        self.keep_days, self.keep_mb = float(keep_days), float(keep_mb)
        self.keep_free_mb = float(keep_free_mb)

    @classmethod
    def from_settings(cls, record) -> Retention:
        """The limits of a daemon's ``[record]`` settings (``keep_days``, ``keep_mb``,
        ``keep_free_mb``)."""
        return cls(record.keep_days, record.keep_mb, record.keep_free_mb)

    def apply(self, *bases) -> list[Path]:
        return prune([p for b in bases if b for p in recordings(b)], self.keep_days,
                     self.keep_mb, keep_free_mb=self.keep_free_mb)


def free_mb(path: Path) -> float:
    """Free space (MB) for an unprivileged writer on ``path``'s file system."""
    return shutil.disk_usage(path).free / 1e6


def prune(files: list[Path], keep_days: float = 0.0, keep_mb: float = 0.0,
          now: float | None = None, keep_free_mb: float = 0.0) -> list[Path]:
    """Delete the oldest of ``files`` (sorted oldest first) beyond the limits; returns the
    deleted ones. The newest file is always kept."""
    now = time.time() if now is None else now
    files = [p for p in files if p.exists()]
    removed = []
    sizes = {p: p.stat().st_size for p in files}
    total = sum(sizes.values())
    for p in files[:-1]:
        old = keep_days > 0 and now - p.stat().st_mtime > keep_days * 86400
        big = keep_mb > 0 and total > keep_mb * 1e6
        full = keep_free_mb > 0 and free_mb(p.parent) < keep_free_mb
        if not (old or big or full):
            continue
        try:
            p.unlink()
        except OSError as e:
            log.warning("retention: cannot remove %s: %s", p, e)
            continue
        total -= sizes[p]
        removed.append(p)
        why = (f"older than {keep_days:g} days" if old else f"over {keep_mb:g} MB" if big
               else f"under {keep_free_mb:g} MB free on the disk")
        log.log(logging.INFO if old or big else logging.WARNING, "retention: removed %s (%s)",
                p, why)
    return removed
