"""``mock://`` -- a paced camera playing real corpus clips, with injectable faults.

``mock://?clips=DIR&n=2&width=720&height=576&fps=25`` plays the first ``n`` clips of the
corpus folder ``DIR`` (``DIR/video/*.mpg`` or ``DIR/*.mpg``; default ``$VSYNTH_MOCK_CLIPS``)
in a loop, scaled to ``width`` x ``height``, one frame every ``1/fps`` seconds of the
monotonic clock. Like a real device it keeps producing frames whether or not anyone reads
them: :meth:`MockCamera.read` returns the newest and counts the ones skipped.

Faults, on a timeline in seconds from the device's *epoch* (the first time this URL was
opened in the process, so they survive reopening):

==============================  ==========================================================
``missing=S``                   not plugged in for the first ``S`` seconds
``unplug_at=S&unplug_for=D``    vanishes at ``S`` (reads raise :class:`CameraGone`, opens
                                raise :class:`CameraMissing`) and comes back ``D`` later
``stall_at=S&stall_for=D``      delivers nothing from ``S`` for ``D`` seconds (reads time
                                out), then resumes
``corrupt=I,J,...``             frames with these sequence numbers are corrupt: odd ones
                                truncated (refused by the camera layer), even ones noise
``corrupt_every=N``             every N-th frame corrupt, truncated and noise in turn
``jump=I:DT,...``               frame I's timestamp is off by DT seconds (clock glitches)
``frames=N``                    the device produces N frames, then stalls for ever
==============================  ==========================================================
"""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path

import cv2
import numpy as np

from firmware_host.camera.base import (
    Camera,
    CameraGone,
    CameraMissing,
    CameraTimeout,
    CameraURL,
    CorruptFrame,
    Frame,
)

__all__ = ["MockCamera", "clip_paths", "reset_mock_devices"]

_OPTIONS = {"clips", "n", "width", "height", "fps", "missing", "unplug_at", "unplug_for",
            "stall_at", "stall_for", "corrupt", "corrupt_every", "jump", "frames", "start"}

_EPOCHS: dict[str, float] = {}
_CLIPS: dict[tuple, list[np.ndarray]] = {}
_LOCK = threading.Lock()


def reset_mock_devices() -> None:
    """Forget every mock device's epoch (tests)."""
    with _LOCK:
        _EPOCHS.clear()


def clip_paths(folder: str | os.PathLike, n: int) -> list[Path]:
    """The first ``n`` clips of a corpus folder (``video/*.mpg`` or ``*.mpg``), sorted."""
    d = Path(folder)
    paths = sorted((d / "video").glob("*.mpg")) or sorted(d.glob("*.mpg"))
    if not paths:
        raise CameraMissing(f"mock camera: no clips (*.mpg) in {d}")
    return paths[:max(1, n)]


def _load(paths: list[Path]) -> list[np.ndarray]:
    from vsynth.video import read_frames

    key = tuple(str(p) for p in paths)
    with _LOCK:
        if key not in _CLIPS:
            _CLIPS[key] = [f for p in paths for f in read_frames(p)]
        return _CLIPS[key]


def _ints(text: str) -> set[int]:
    return {int(x) for x in text.split(",") if x.strip()}


class MockCamera(Camera):
    """A paced camera playing corpus clips (see the module docstring for the URL)."""

    def __init__(self, url: CameraURL, raw: str = "mock://") -> None:
        super().__init__()
        url.check(_OPTIONS)
        g = url.get
        self.width, self.height = g("width", 720, int), g("height", 576, int)
        self.fps = g("fps", 25.0, float)
        self.missing = g("missing", 0.0, float)
        self.unplug = (g("unplug_at", -1.0, float), g("unplug_for", 0.0, float))
        self.stall = (g("stall_at", -1.0, float), g("stall_for", 0.0, float))
        self.corrupt = _ints(g("corrupt", ""))
        self.corrupt_every = g("corrupt_every", 0, int)
        self.jumps = {int(k): float(v) for k, v in
                      (p.split(":") for p in g("jump", "").split(",") if p.strip())}
        self.max_frames = g("frames", 0, int)
        folder = g("clips", os.environ.get("VSYNTH_MOCK_CLIPS", ""))
        if not folder:
            raise CameraMissing("mock camera: no clips folder (clips=DIR or "
                                "$VSYNTH_MOCK_CLIPS)")
        self.frames = _load(clip_paths(folder, g("n", 2, int)))   # cached after the first
        with _LOCK:
            self.epoch = _EPOCHS.setdefault(raw, time.monotonic() + g("start", 0.0, float))
        t = self._t()
        if t < self.missing or self._in(self.unplug, t):
            raise CameraMissing(f"mock camera {raw}: no device (t = {t:.2f} s)")
        self._last: int | None = None
        self._gone = False
        self._rng = np.random.default_rng(0)

    def _t(self) -> float:
        return time.monotonic() - self.epoch

    @staticmethod
    def _in(window, t: float) -> bool:
        start, length = window
        return start >= 0 and start <= t < start + length

    def _newest(self, t: float) -> int:
        n = int(np.floor(t * self.fps))
        return min(n, self.max_frames - 1) if self.max_frames else n

    def read(self, timeout: float = 1.0) -> Frame:
        if self.closed or self._gone:
            raise CameraGone("mock camera: read after the device vanished or was closed")
        deadline = time.monotonic() + timeout
        while True:
            t = self._t()
            if self._in(self.unplug, t):
                self._gone = True
                raise CameraGone(f"mock camera: unplugged (t = {t:.2f} s)")
            n = self._newest(t)
            ready = (n >= 0 and (self._last is None or n > self._last)
                     and not self._in(self.stall, t))
            if ready:
                return self._frame(n)
            now = time.monotonic()
            if now >= deadline:
                self.stats["timeouts"] += 1
                raise CameraTimeout(f"mock camera: no frame for {timeout:.2f} s")
            nxt = self.epoch + (max(n, -1) + 1) / self.fps
            time.sleep(min(max(nxt - now, 0.001), deadline - now, 0.02))

    def _frame(self, n: int) -> Frame:
        last, self._last = self._last, n
        ts = self.epoch + n / self.fps + self.jumps.get(n, 0.0)
        src = self.frames[n % len(self.frames)]
        corrupt = n in self.corrupt or (self.corrupt_every and n % self.corrupt_every == 0
                                        and n > 0)
        every = self.corrupt_every
        truncated = n % 2 if n in self.corrupt or not every else (n // every) % 2
        if corrupt and truncated:
            self.stats["dropped"] += 0 if last is None else max(0, n - last - 1)
            self.stats["corrupt"] += 1
            raise CorruptFrame(f"mock camera: frame {n} truncated")
        if corrupt:
            img = self._rng.integers(0, 256, (self.height, self.width, 3), dtype=np.uint8)
        elif src.shape[:2] == (self.height, self.width):
            img = src.copy()
        else:
            img = cv2.resize(src, (self.width, self.height), interpolation=cv2.INTER_LINEAR)
        return self._check(img, n, ts, last)

    def info(self) -> dict:
        return {**super().info(), "kind": "mock", "clip_frames": len(self.frames)}
