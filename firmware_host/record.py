"""Recording the parameter stream (and raw frames) for later codebook updates.

:class:`StreamRecorder` appends one msgpack record per frame to ``PATH.partial`` as it
goes (flushed, so a crash loses at most the last frames) and on :meth:`close` writes the
stream as ``PATH`` (``.npz``, kind ``vsynth.param_stream``: arrays ``index``,
``timestamp``, ``params``, ``converged`` plus any extra columns) and removes the log.
:class:`FrameRecorder` writes raw camera frames to an MP4 from its own thread, dropping
(and counting) frames rather than slowing the pipeline.
"""

from __future__ import annotations

import collections
import logging
import os
import threading
from pathlib import Path

import msgpack
import numpy as np

from vsynth.npzfile import load_npz, save_npz

__all__ = ["StreamRecorder", "FrameRecorder", "load_stream", "STREAM_KIND"]

log = logging.getLogger(__name__)

STREAM_KIND = "vsynth.param_stream"


class StreamRecorder:
    """Record per-frame rows ``(index, timestamp, params, converged, **extra)``.

    Parameters
    ----------
    path : path-like
        The ``.npz`` written on close.
    header : dict
        JSON-able metadata (model id, fps, role).
    """

    def __init__(self, path: str | os.PathLike, header: dict) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.header = dict(header)
        self.partial = self.path.with_name(self.path.name + ".partial")
        self._f = open(self.partial, "wb")
        self._rows: dict[str, list] = collections.defaultdict(list)
        self._vectors: dict[str, list] = {}
        self.n = 0

    def add(self, index: int, timestamp: float, params: np.ndarray, converged: bool = True,
            vectors: dict | None = None, **extra) -> None:
        """One row; ``vectors`` are further float32 arrays (e.g. ``decoded``)."""
        vecs = {"params": params, **(vectors or {})}
        vecs = {k: np.asarray(v, np.float32).reshape(-1) for k, v in vecs.items()}
        row = {"index": int(index), "timestamp": float(timestamp), "converged": bool(converged),
               **{k: float(v) for k, v in extra.items()}}
        for k, v in row.items():
            self._rows[k].append(v)
        for k, v in vecs.items():
            self._vectors.setdefault(k, []).append(v)
        self._f.write(msgpack.packb({**row, **{k: v.tobytes() for k, v in vecs.items()}}))
        self._f.flush()
        self.n += 1

    def close(self) -> Path | None:
        """Write the ``.npz`` and drop the log; returns the path (None if nothing recorded)."""
        if self._f.closed:
            return self.path if self.path.exists() else None
        self._f.close()
        if not self.n:
            self.partial.unlink(missing_ok=True)
            return None
        arrays = {k: np.asarray(v) for k, v in self._rows.items()}
        arrays.update({k: np.stack(v).astype(np.float32) for k, v in self._vectors.items()})
        arrays["index"] = arrays["index"].astype(np.int64)
        save_npz(self.path, {"kind": STREAM_KIND, "format_version": 1, "n": self.n,
                             **self.header}, arrays)
        self.partial.unlink(missing_ok=True)
        return self.path


def load_stream(path: str | os.PathLike) -> tuple[dict, dict[str, np.ndarray]]:
    """Read a recorded parameter stream: ``(header, arrays)``."""
    return load_npz(path, STREAM_KIND, (1,), required=("index", "timestamp", "params"))


class FrameRecorder:
    """Write every ``every``-th frame to an MP4 from a background thread.

    Parameters
    ----------
    path : path-like
    fps : float
    every : int
    queue : int
        Frames waiting to be encoded; beyond it the oldest is dropped.
    """

    def __init__(self, path: str | os.PathLike, fps: float = 25.0, every: int = 1,
                 queue: int = 8) -> None:
        from vsynth.video import VideoWriter

        Path(path).parent.mkdir(parents=True, exist_ok=True)
        self._w = VideoWriter(path, fps / max(1, every))
        self.every = max(1, int(every))
        self._q: collections.deque = collections.deque(maxlen=queue)
        self._cv = threading.Condition()
        self._stop = False
        self._n = 0
        self.stats = {"written": 0, "dropped": 0}
        self._t = threading.Thread(target=self._loop, name="frame-recorder", daemon=True)
        self._t.start()

    def add(self, image: np.ndarray) -> None:
        self._n += 1
        if (self._n - 1) % self.every:
            return
        with self._cv:
            if len(self._q) == self._q.maxlen:
                self.stats["dropped"] += 1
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
            self.stats["written"] += 1

    def close(self) -> Path | None:
        with self._cv:
            self._stop = True
            self._cv.notify()
        self._t.join()
        if not self.stats["written"]:
            self._w.abort()
            return None
        return self._w.close()
