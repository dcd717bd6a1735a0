"""Recovery of what a crash left, and the pause after a write failure.

:func:`recover` runs when a recording starts: it turns the leftovers of a crash into
finished files (a fragmented video remuxed up to its last whole packet, a parameter log
into its ``.npz``) or removes them when nothing is readable. A recording whose disk fails
(full, read-only, gone) pauses (:class:`Pause`), then recovers what the failed file held
before it starts a new one.
"""

from __future__ import annotations

import logging
import os
import time
from pathlib import Path

from firmware_host.recording.names import LOG_SUFFIX, leftovers, name_pattern, stamped_path
from firmware_host.recording.paramlog import read_log, save_rows
from firmware_host.recording.retention import Retention
from vsynth.npzfile import atomic_path

__all__ = ["recover", "recover_video", "Pause", "paused_note"]

log = logging.getLogger(__name__)


class Pause:
    """What a recording does when its disk fails (full, read-only, gone): it logs the error,
    drops what comes for ``retry_s`` seconds, then tries again in a new file. The service
    goes on: a recording never stops the face. What the failed file held stays on disk
    and is recovered (:func:`recover`) before the next file starts.

    Attributes
    ----------
    errors : int
        Write failures so far.
    dropped : int
        Frames or rows not recorded while paused.
    """

    def __init__(self, what: str, retry_s: float = 30.0) -> None:
        self.what, self.retry_s = what, float(retry_s)
        self.errors = self.dropped = 0
        self._until = 0.0

    def failed(self, e: OSError) -> None:
        """The write that raised ``e`` is lost (counted as dropped); pause."""
        self.errors += 1
        self.dropped += 1
        self._until = time.monotonic() + self.retry_s
        log.error("recording %s: %s; paused for %g s (the service goes on)", self.what, e,
                  self.retry_s)

    def resume(self, base: Path, retention: Retention | None) -> None:
        """Before a new file after a failure: make room (retention) and finish what the
        failed file held (:func:`recover`)."""
        if self.errors:
            if retention is not None:
                retention.apply(base)
            recover(base)

    @property
    def active(self) -> bool:
        return time.monotonic() < self._until

    def paused(self) -> bool:
        """True (and the caller's frame or row counted as dropped) while paused."""
        on = self.active
        self.dropped += on
        return on

    def stats(self) -> dict:
        return {"errors": self.errors, "dropped": self.dropped}


def paused_note(*pauses: Pause | None) -> str:
    """``", recording paused (disk)"`` for a service's STATUS line while any of its
    recordings is paused after a write failure, else ``""``."""
    return ", recording paused (disk)" if any(p is not None and p.active for p in pauses) else ""



def _final_of_tmp(tmp: Path, base: Path) -> Path:
    """The finished name of a temporary video (``.NAME.XXXX.tmp.SUFFIX`` -> ``NAME``), or a
    new stamped name when ``NAME`` is not one (a leftover of an earlier version)."""
    name = ".".join(tmp.name[1:].split(".")[:-3])
    if name_pattern(base).match(name) and not tmp.with_name(name).exists():
        return tmp.with_name(name)
    return stamped_path(base, tmp.stat().st_mtime)


def recover_video(tmp: Path, final: Path) -> int:
    """Remux the readable packets of a crashed (fragmented) video into ``final``; the
    number of packets kept (0: nothing readable, no file written)."""
    import av  # PyAV: loaded only when there is a crashed video to remux

    try:
        src = av.open(str(tmp))
    except av.error.InvalidDataError:
        return 0
    n = 0
    with src:
        if not src.streams.video:
            return 0
        dst_tmp, dst = atomic_path(final, final.suffix)
        try:
            with av.open(str(dst_tmp), mode="w") as out:
                ostream = out.add_stream_from_template(src.streams.video[0])
                packets = src.demux(src.streams.video[0])
                while True:
                    try:
                        pkt = next(packets)
                    except (StopIteration, av.error.FFmpegError):
                        break       # the end, or the torn last fragment: keep what came before
                    if pkt.dts is None or pkt.size == 0:
                        continue
                    pkt.stream = ostream
                    out.mux(pkt)    # a write error (full disk) propagates: tmp is kept
                    n += 1
            if n:
                os.replace(dst_tmp, dst)
        finally:
            dst_tmp.unlink(missing_ok=True)
    return n



def _recover_log(p: Path, base: Path) -> Path | None:
    header, rows = read_log(p)
    good = [r for r in rows if rows and set(r) == set(rows[0])]
    if not good:
        return None
    if p.name.endswith(LOG_SUFFIX) and name_pattern(base).match(p.name[:-len(LOG_SUFFIX)]):
        final = p.with_name(p.name[:-len(LOG_SUFFIX)])
    else:
        final = stamped_path(base, p.stat().st_mtime)
    save_rows(final, {**header, "recovered": True}, good)
    return final



def recover(base: str | os.PathLike) -> list[Path]:
    """Turn the leftovers of a crash of ``base``'s recording into finished files (or
    remove them when nothing is readable); returns the files made."""
    base = Path(base)
    made = []
    for p in leftovers(base):
        try:
            if p.name.endswith(LOG_SUFFIX) or p.name.endswith(".partial"):
                final = _recover_log(p, base)
            else:
                final = _final_of_tmp(p, base)
                final = final if recover_video(p, final) else None
        except OSError as e:            # a full or failing disk: the data stays for later
            log.warning("recovery of %s failed: %s (kept for the next try)", p, e)
            continue
        except Exception as e:          # broken contents: never let them stop the service
            log.warning("recovery of %s failed: %s (removed)", p, e)
            final = None
        if final is not None:
            made.append(final)
            log.warning("recovered %s from %s (left unfinished)", final.name, p.name)
        else:
            log.warning("removed %s: left by a crash, nothing readable", p.name)
        p.unlink(missing_ok=True)
    return made
