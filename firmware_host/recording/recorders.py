"""The recorders: the parameter stream (and raw frames) for later codebook updates.

Every recording survives a crash and never overwrites an earlier one (stamped names,
recovery of leftovers at start, retention: the other modules of this package).
:class:`StreamRecorder` appends one msgpack record a frame to ``STEM.STAMP.npz.log`` as it
goes (flushed: a ``kill -9`` loses nothing written) and every ``chunk_rows`` rows, and on
:meth:`~StreamRecorder.close`, turns the log into ``STEM.STAMP.npz`` (kind
``vsynth.param_stream``: arrays ``index``, ``timestamp``, ``params``, ``converged`` plus
any extra columns), so memory stays bounded however long it runs.
:class:`FrameRecorder` writes raw camera frames to fragmented MP4 segments from its own
thread, dropping (and counting) frames rather than slowing the pipeline.
"""

from __future__ import annotations

import collections
import logging
import os
import threading
from pathlib import Path

import msgpack
import numpy as np

from firmware_host.recording.memory import release_memory
from firmware_host.recording.names import LOG_SUFFIX, stamped_path
from firmware_host.recording.paramlog import save_rows
from firmware_host.recording.recovery import Pause, recover
from firmware_host.recording.retention import Retention
from firmware_host.recording.video import SegmentedVideo

__all__ = ["StreamRecorder", "FrameRecorder"]

log = logging.getLogger(__name__)


class StreamRecorder:
    """Record per-frame rows ``(index, timestamp, params, converged, **extra)``.

    Parameters
    ----------
    path : path-like
        The recording's base (``DIR/NAME.npz``): files are ``DIR/NAME.STAMP.npz``.
    header : dict
        JSON-able metadata (model id, fps, role).
    chunk_rows : int
        Rows a file (1500: a minute at 25 fps).
    retention : Retention, optional
        Applied to the finished files whenever one is written.
    """

    def __init__(self, path: str | os.PathLike, header: dict, chunk_rows: int = 1500,
                 retention: Retention | None = None) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.header = dict(header)
        self.chunk_rows = max(1, int(chunk_rows))
        self.retention = retention
        recover(self.path)
        if retention is not None:
            retention.apply(self.path)
        self._f = None
        self._rows: list[dict] = []
        self.files: list[Path] = []
        self.n = 0
        self.closed = False
        self.pause = Pause(str(self.path))

    @classmethod
    def for_stream(cls, path: str | os.PathLike, role: str, model_id: str, table,
                   retention: Retention | None = None, **header) -> StreamRecorder:
        """A recorder of one end's parameter stream: the header names the ``role``
        (``"sender"``, ``"receiver"``, ``"display"``), the model and the codec table (its
        ``fps`` and ``hash``), and whatever else ``header`` holds."""
        return cls(path, {"role": role, "model_id": model_id, "fps": float(table.fps),
                          "table": table.hash, **header}, retention=retention)

    def _open(self) -> None:
        self.pause.resume(self.path, self.retention)
        self._final = stamped_path(self.path)
        self.log_path = self._final.with_name(self._final.name + LOG_SUFFIX)
        self._f = open(self.log_path, "xb")
        self._f.write(msgpack.packb({"__header__": self.header}))
        self._rows = []

    def add(self, index: int, timestamp: float, params: np.ndarray, converged: bool = True,
            vectors: dict | None = None, **extra) -> None:
        """One row; ``vectors`` are further float32 arrays (e.g. ``decoded``). Dropped
        while :attr:`pause` is on (after a write failure)."""
        if self.pause.paused():
            return
        vecs = {"params": params, **(vectors or {})}
        row = {"index": int(index), "timestamp": float(timestamp), "converged": bool(converged),
               **{k: float(v) for k, v in extra.items()},
               **{k: np.asarray(v, np.float32).reshape(-1).tobytes() for k, v in vecs.items()}}
        try:
            if self._f is None:
                self._open()
            self._f.write(msgpack.packb(row))
            self._f.flush()
        except OSError as e:
            self._abandon(e)
            return
        self._rows.append(row)
        self.n += 1
        if len(self._rows) >= self.chunk_rows:
            self._finish()

    @property
    def stats(self) -> dict:
        """Rows recorded, rows ``dropped`` after a write failure, and write ``errors``."""
        return {"rows": self.n, **self.pause.stats()}

    def _abandon(self, e: OSError) -> None:
        """After a write failure: the log (flushed up to its last whole row) stays on disk
        for :func:`recover`; rows are dropped until the pause ends."""
        f, self._f, self._rows = self._f, None, []
        if f is not None:
            try:
                f.close()
            except OSError:
                pass
        self.pause.failed(e)

    def _finish(self) -> None:
        """The current chunk's log becomes its ``.npz``."""
        if self._f is None:
            return
        try:
            self._f.close()
            if self._rows:
                save_rows(self._final, self.header, self._rows)
                self.files.append(self._final)
        except OSError as e:                # the log holds every row: recovered later
            self._f = None
            self._abandon(e)
            return
        self._f = None
        self.log_path.unlink(missing_ok=True)
        self._rows = []
        if self.retention is not None:
            self.retention.apply(self.path)
        release_memory()              # a chunk's rows: keep RSS flat over months

    def close(self) -> Path | None:
        """Finish the current file; returns the last one written (None if none)."""
        if not self.closed:
            self.closed = True
            self._finish()
        return self.files[-1] if self.files else None


class FrameRecorder:
    """Write every ``every``-th frame to an MP4 from a background thread.

    Parameters
    ----------
    path : path-like
    fps : float
    every : int
    queue : int
        Frames waiting to be encoded; beyond it the oldest is dropped.
    segment_s : float
        Seconds of video a file (0: one file).
    retention : Retention, optional
    """

    def __init__(self, path: str | os.PathLike, fps: float = 25.0, every: int = 1,
                 queue: int = 8, segment_s: float = 600.0,
                 retention: Retention | None = None) -> None:
        recover(path)
        if retention is not None:
            retention.apply(path)
        self._w = SegmentedVideo(path, fps / max(1, every), segment_s, retention)
        self.every = max(1, int(every))
        self._q: collections.deque = collections.deque(maxlen=queue)
        self._cv = threading.Condition()
        self._stop = False
        self._n = 0
        self._late = 0                # dropped because the encoder fell behind
        self._t = threading.Thread(target=self._loop, name="frame-recorder", daemon=True)
        self._t.start()

    def add(self, image: np.ndarray) -> None:
        self._n += 1
        if (self._n - 1) % self.every:
            return
        with self._cv:
            if len(self._q) == self._q.maxlen:
                self._late += 1
            self._q.append(image)
            self._cv.notify()

    def _loop(self) -> None:
        while True:
            with self._cv:
                while not self._q and not self._stop:
                    self._cv.wait(0.5)
                if not self._q and self._stop:
                    return
                img = self._q.popleft()
            self._w.write(img)

    @property
    def pause(self) -> Pause:
        return self._w.pause

    @property
    def stats(self) -> dict:
        """Frames ``written``, ``dropped`` (the encoder behind, or paused after a write
        failure) and write ``errors``."""
        pause = self._w.pause
        return {"written": self._w.n_frames, "dropped": self._late + pause.dropped,
                "errors": pause.errors}

    def close(self) -> Path | None:
        with self._cv:
            self._stop = True
            self._cv.notify()
        self._t.join()
        if not self.stats["written"]:
            self._w.abort()
            return None
        return self._w.close()
