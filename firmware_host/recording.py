"""Recordings that survive a crash: unique names, segments, recovery and retention.

A recording is configured by a *base* path (``/var/lib/vsynth/received.mp4``); the files
are named after it with the UTC time they were started, ``received.20261222T015100Z.mp4``
(``-1``, ``-2`` ... appended when that name is taken), so a restart never overwrites an
earlier recording. While a file is being written it has a temporary name next to it:

* video (:class:`SegmentedVideo`): a fragmented MP4 (one fragment a half second, flushed
  as written: readable up to the last fragment after a ``kill -9``) under the
  :func:`vsynth.npzfile.atomic_path` name ``.received.STAMP.mp4.XXXX.tmp.mp4``, renamed
  when the segment is closed; a new segment starts every ``segment_s`` seconds of video.
* parameters (:class:`firmware_host.record.StreamRecorder`): an append-only msgpack log
  ``received-params.STAMP.npz.log`` (one record a row, flushed), turned into the ``.npz``
  every ``chunk_rows`` rows and on close.

:func:`recover` runs when a recording starts: it turns the leftovers of a crash into
finished files (a fragmented video remuxed up to its last whole packet, a log into its
``.npz``) or removes them when nothing is readable. :func:`prune` applies the retention
limits (age in days, total size) to the finished files of a base, oldest first.
"""

from __future__ import annotations

import logging
import os
import re
import shutil
import time
from pathlib import Path

import numpy as np

from firmware_host.rolling import release_memory

__all__ = ["stamped_path", "recordings", "leftovers", "prune", "recover", "Retention",
           "SegmentedVideo", "recover_video", "read_log", "rows_to_arrays", "LOG_SUFFIX",
           "MAX_LOG_RECORD"]

log = logging.getLogger(__name__)

LOG_SUFFIX = ".log"
#: Largest msgpack record accepted from a parameter log (a row is a few hundred bytes).
MAX_LOG_RECORD = 1 << 20
_STAMP = "%Y%m%dT%H%M%SZ"


def _split(base: Path) -> tuple[str, str]:
    return base.stem, base.suffix


def stamped_path(base: str | os.PathLike, now: float | None = None) -> Path:
    """A new file name for a recording of ``base``: ``STEM.STAMP[-N]SUFFIX``, never taken
    (neither the file nor its parameter log exists)."""
    base = Path(base)
    stem, suffix = _split(base)
    stamp = time.strftime(_STAMP, time.gmtime(time.time() if now is None else now))
    for k in range(10000):
        name = f"{stem}.{stamp}{f'-{k}' if k else ''}{suffix}"
        p = base.with_name(name)
        taken = p.exists() or p.with_name(name + LOG_SUFFIX).exists() or any(
            base.parent.glob(f".{glob_escape(name)}.*.tmp{suffix}"))
        if not taken:
            return p
    raise OSError(f"{base}: no free recording name for {stamp}")


def glob_escape(s: str) -> str:
    """``s`` with glob metacharacters escaped."""
    return re.sub(r"([*?\[])", r"[\1]", s)


def _pattern(base: Path) -> re.Pattern:
    stem, suffix = _split(base)
    return re.compile(rf"^{re.escape(stem)}\.(\d{{8}}T\d{{6}}Z)(?:-(\d+))?{re.escape(suffix)}$")


def recordings(base: str | os.PathLike) -> list[Path]:
    """The finished files recorded for ``base``, oldest first."""
    base = Path(base)
    pat = _pattern(base)
    found = []
    if base.parent.is_dir():
        for p in base.parent.iterdir():
            m = pat.match(p.name)
            if m:
                found.append(((m.group(1), int(m.group(2) or 0)), p))
    return [p for _, p in sorted(found)]


def leftovers(base: str | os.PathLike) -> list[Path]:
    """Files a crash left for ``base``: temporary videos, parameter logs, and the
    ``PATH.partial`` / ``.PATH.*.tmp.*`` of earlier versions."""
    base = Path(base)
    stem, suffix = _split(base)
    d = base.parent
    if not d.is_dir():
        return []
    s = glob_escape(stem)
    out = set(d.glob(f".{s}.*{suffix}.*.tmp{suffix}"))           # temporary videos
    out |= set(d.glob(f"{s}.*{suffix}{LOG_SUFFIX}"))              # parameter logs
    out |= {p for p in (base.with_name(base.name + ".partial"),) if p.exists()}
    return sorted(out)


class Retention:
    """Retention limits over the finished recordings of each base: ``keep_days`` (0: no
    age limit), ``keep_mb`` (0: no size limit) and ``keep_free_mb`` (0: none), the free
    space the file system keeps, so that recording never fills the disk."""

    def __init__(self, keep_days: float = 0.0, keep_mb: float = 0.0,
                 keep_free_mb: float = 0.0) -> None:
        self.keep_days, self.keep_mb = float(keep_days), float(keep_mb)
        self.keep_free_mb = float(keep_free_mb)

    @classmethod
    def from_config(cls, record: dict) -> Retention:
        """The limits of a daemon's ``[record]`` table."""
        return cls(record["keep_days"], record["keep_mb"], record["keep_free_mb"])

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


# ---- video ---------------------------------------------------------------------------
def _final_of_tmp(tmp: Path, base: Path) -> Path:
    """The finished name of a temporary video (``.NAME.XXXX.tmp.SUFFIX`` -> ``NAME``), or a
    new stamped name when ``NAME`` is not one (a leftover of an earlier version)."""
    name = ".".join(tmp.name[1:].split(".")[:-3])
    if _pattern(base).match(name) and not tmp.with_name(name).exists():
        return tmp.with_name(name)
    return stamped_path(base, tmp.stat().st_mtime)


def recover_video(tmp: Path, final: Path) -> int:
    """Remux the readable packets of a crashed (fragmented) video into ``final``; the
    number of packets kept (0: nothing readable, no file written)."""
    import av

    from vsynth.npzfile import atomic_path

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


class SegmentedVideo:
    """A video recording of ``base``: fragmented MP4 segments of ``segment_s`` seconds.

    Parameters
    ----------
    base : path-like
        ``.mp4`` or ``.mov``.
    fps : float
    segment_s : float
        Seconds of video a file (0: one file until closed).
    retention : Retention, optional
        Applied when each segment is finished.
    preset : str
        x264 preset: ``ultrafast`` (a third of ``veryfast``'s CPU time for files a fifth
        bigger) so a recording competes as little as possible with tracking and
        rendering on the box's CPU.
    """

    def __init__(self, base: str | os.PathLike, fps: float, segment_s: float = 600.0,
                 retention: Retention | None = None, preset: str = "ultrafast") -> None:
        self.preset = preset
        self.base, self.fps = Path(base), float(fps)
        self.base.parent.mkdir(parents=True, exist_ok=True)
        self.segment_frames = int(round(segment_s * fps)) if segment_s > 0 else 0
        self.retention = retention
        self.pause = Pause(str(self.base))
        self._w = None
        self._n = 0
        self.n_frames = 0
        self.files: list[Path] = []

    def write(self, frame: np.ndarray) -> None:
        """Append one ``(H, W, 3)`` uint8 BGR frame (dropped while :attr:`pause` is on)."""
        from vsynth.video import VideoWriter

        if self.pause.paused():
            return
        try:
            if self._w is None:
                self.pause.resume(self.base, self.retention)
                self._w = VideoWriter(stamped_path(self.base), self.fps, preset=self.preset,
                                      fragmented=True)
                self._n = 0
            self._w.write(frame)
        except OSError as e:
            if self._w is not None:
                self._w.abandon()
                self._w = None
            self.pause.failed(e)
            return
        self._n += 1
        self.n_frames += 1
        if self.segment_frames and self._n >= self.segment_frames:
            self._finish()

    def _finish(self) -> Path | None:
        w, self._w = self._w, None
        if w is None:
            return None
        try:
            path = w.close()
        except OSError as e:                 # the temporary file is kept (fragmented)
            self.pause.failed(e)
            return None
        self.files.append(path)
        if self.retention is not None:
            self.retention.apply(self.base)
        release_memory()              # the encoder's buffers: keep RSS flat over months
        return path

    def close(self) -> Path | None:
        """Finish the current segment; the last file written (None if none)."""
        self._finish()
        return self.files[-1] if self.files else None

    def abort(self) -> None:
        if self._w is not None:
            self._w.abort()
            self._w = None


# ---- parameter logs ------------------------------------------------------------------
def read_log(path: Path) -> tuple[dict, list[dict]]:
    """The header and rows of a parameter log, up to its last whole record (bounded
    reads: a record over :data:`MAX_LOG_RECORD` bytes or a torn tail ends the log)."""
    import msgpack

    header: dict = {}
    rows: list[dict] = []
    up = msgpack.Unpacker(raw=False, max_buffer_size=MAX_LOG_RECORD)
    with open(path, "rb") as f:
        while chunk := f.read(1 << 16):
            try:
                up.feed(chunk)
            except msgpack.BufferFull:
                break
            try:
                for rec in up:
                    if not isinstance(rec, dict):
                        return header, rows
                    if "__header__" in rec:
                        header = dict(rec["__header__"])
                    else:
                        rows.append(rec)
            except (msgpack.ExtraData, msgpack.FormatError, msgpack.StackError,
                    ValueError):
                return header, rows
    return header, rows


def rows_to_arrays(rows: list[dict]) -> dict[str, np.ndarray]:
    """Stack log rows: bytes fields are float32 vectors, the rest scalars."""
    arrays = {}
    for k in rows[0]:
        col = [r.get(k) for r in rows]
        if isinstance(col[0], bytes):
            arrays[k] = np.stack([np.frombuffer(v, np.float32) for v in col])
        else:
            arrays[k] = np.asarray(col)
    if "index" in arrays:
        arrays["index"] = arrays["index"].astype(np.int64)
    return arrays


def _recover_log(p: Path, base: Path) -> Path | None:
    from firmware_host.record import save_rows

    header, rows = read_log(p)
    good = [r for r in rows if rows and set(r) == set(rows[0])]
    if not good:
        return None
    if p.name.endswith(LOG_SUFFIX) and _pattern(base).match(p.name[:-len(LOG_SUFFIX)]):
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
