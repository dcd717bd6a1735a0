"""``mock://`` -- a paced camera playing real corpus clips, with injectable faults.

``mock://?clips=DIR&n=2&fps=25&format=MJPG`` plays ``n`` clips of the corpus folder
``DIR`` (``DIR/video/*`` or ``DIR/*`` video files, sorted; default ``$VSYNTH_MOCK_CLIPS``),
from its ``first``-th (0 by default), in a loop at their own size (or scaled to ``width``
x ``height``), one frame every
``1/fps`` seconds of the monotonic clock. Like a UVC camera it delivers encoded buffers:
``format=MJPG`` (JPEG at ``quality``, default 85), ``YUYV`` (packed 4:2:2) or ``BGR``
(decoded images); the clips are encoded once when first opened, so reading costs nothing
and the consumer pays the decode. Like a real device it keeps producing frames whether or
not anyone reads them: :meth:`MockCamera.read` returns the newest and counts the ones
skipped.

The camera's microphone is ``mock://`` of :mod:`firmware_host.audio`: opened with the same
``clips``, ``first``, ``n`` and ``session``, it plays the clips' sound on the camera's
timeline (:func:`device_epoch`), as a UVC camera's USB audio shares its clock. ``session``
is any label: another label is another device, with a time line of its own.

Faults, on a timeline in seconds from the device's *epoch* (the first time this URL was
opened in the process, so they survive reopening):

==============================  ==========================================================
``missing=S``                   not plugged in for the first ``S`` seconds
``unplug_at=S&unplug_for=D``    vanishes at ``S`` (reads raise :class:`CameraGone`, opens
                                raise :class:`CameraMissing`) and comes back ``D`` later
``stall_at=S&stall_for=D``      delivers nothing from ``S`` for ``D`` seconds (reads time
                                out), then resumes
``corrupt=I,J,...``             frames with these sequence numbers are corrupt: odd ones
                                truncated (an MJPEG buffer cut short, refused at decode; a
                                BGR image refused by the camera layer), even ones noise
``corrupt_every=N``             every N-th frame corrupt, truncated and noise in turn
``jump=I:DT,...``               frame I's timestamp is off by DT seconds (clock glitches)
``frames=N``                    the device produces N frames, then stalls for ever
``switch_at=I``                 from frame I on the device sends another format (MJPEG
                                buffers as YUYV or the reverse): every frame is refused
==============================  ==========================================================
"""

from __future__ import annotations

import hashlib
import os
import threading
import time
from pathlib import Path

import cv2
import numpy as np

from firmware_host.camera.base import (
    FORMATS,
    Camera,
    CameraGone,
    CameraMissing,
    CameraTimeout,
    CorruptFrame,
    Frame,
    encode_frame,
    fourcc,
)
from firmware_host.urls import DeviceURL, Spec
from vsynth.corpus.layout import VIDEO_SUFFIXES
from vsynth.errors import VsynthError
from vsynth.npzfile import load_npz, save_npz
from vsynth.video import iter_frames

__all__ = ["MockCamera", "clip_paths", "reset_mock_devices", "device_epoch",
           "mock_device"]

_EPOCHS: dict[str, float] = {}
_DEVICES: dict[tuple, float] = {}
_CLIPS: dict[tuple, list] = {}
_LOCK = threading.Lock()


def reset_mock_devices() -> None:
    """Forget every mock device's epoch (tests)."""
    with _LOCK:
        _EPOCHS.clear()
        _DEVICES.clear()


def device_epoch(url: str, device: tuple, start: float = 0.0) -> float:
    """The epoch (``time.monotonic()`` of its frame or sample 0) of the mock device opened
    as ``url``: fixed at the first opening of that URL in the process, and shared by every
    URL of the same ``device`` (the camera and its microphone: clips, first, n, session)
    opened while the other is known. ``start`` shifts a new epoch."""
    with _LOCK:
        if url not in _EPOCHS:
            _EPOCHS[url] = _DEVICES.get(device, time.monotonic() + start)
        _DEVICES.setdefault(device, _EPOCHS[url])
        return _EPOCHS[url]


def clip_paths(folder: str | os.PathLike, n: int, first: int = 0) -> list[Path]:
    """``n`` clips of a corpus folder (``video/*`` or ``*`` video files), sorted, from the
    ``first``-th on."""
    d = Path(folder)
    d = d / "video" if (d / "video").is_dir() else d
    paths = sorted(p for p in d.glob("*") if p.suffix.lower() in VIDEO_SUFFIXES) \
        if d.is_dir() else []
    if not paths:
        raise CameraMissing(f"mock camera: no clips ({', '.join(VIDEO_SUFFIXES)}) in {d}")
    if first >= len(paths):
        raise CameraMissing(f"mock camera: clip {first} asked for, {d} has {len(paths)}")
    return paths[first:first + max(1, n)]


def _load(paths: list[Path], size: tuple[int, int] | None, fmt: str, quality: int
          ) -> tuple[list, tuple[int, int]]:
    """Every frame of the clips, resized to ``size`` (W, H) if given, encoded as ``fmt``,
    and the frames' (height, width)."""
    key = (tuple(str(p) for p in paths), size, fmt, quality)
    with _LOCK:
        if key not in _CLIPS and fmt != "BGR":
            cached = _disk_cache(key, paths)
            if cached is not None:
                _CLIPS[key] = cached
        if key not in _CLIPS:
            out, hw = [], None
            for p in paths:
                for f in iter_frames(p):
                    if size is not None and f.shape[1::-1] != size:
                        f = cv2.resize(f, size, interpolation=cv2.INTER_LINEAR)
                    if hw is None:
                        hw = f.shape[:2]
                    elif f.shape[:2] != hw:
                        raise CameraMissing(f"mock camera: {p} is {f.shape[1]}x{f.shape[0]}, "
                                            f"the first clip {hw[1]}x{hw[0]}; give width and "
                                            "height to scale them alike")
                    out.append(encode_frame(f, fmt, quality))
            if not out:
                raise CameraMissing(f"mock camera: the clips {paths[0].parent} hold no frames")
            _CLIPS[key] = (out, hw)
            if fmt != "BGR":
                _disk_cache(key, paths, (out, hw))
        return _CLIPS[key]


_CACHE_KIND = "vsynth.mock_clips"


def _disk_cache(key: tuple, paths: list[Path], value=None):
    """The encoded clips in ``$VSYNTH_MOCK_CACHE`` (default ``/tmp/vsynth-mock-cache``),
    so a restarted process (a soak's kill -9) opens its camera at once: read (``value``
    None; None when absent or stale) or written. Keyed by the settings and the clips'
    sizes and times."""
    stamp = [(str(p), p.stat().st_size, p.stat().st_mtime_ns) for p in paths]
    name = hashlib.sha256(repr((key, stamp)).encode()).hexdigest()[:32]
    path = Path(os.environ.get("VSYNTH_MOCK_CACHE", "/tmp/vsynth-mock-cache")) / f"{name}.npz"
    try:
        if value is None:
            if not path.is_file():
                return None
            _, a = load_npz(path, _CACHE_KIND, (1,), required=("data", "offsets", "hw"))
            data, off = a["data"].tobytes(), a["offsets"]
            return ([data[off[i]:off[i + 1]] for i in range(len(off) - 1)],
                    tuple(int(x) for x in a["hw"]))
        frames, hw = value
        off = np.cumsum([0] + [len(f) for f in frames]).astype(np.int64)
        save_npz(path, {"kind": _CACHE_KIND, "format_version": 1},
                 {"data": np.frombuffer(b"".join(frames), np.uint8), "offsets": off,
                  "hw": np.asarray(hw, np.int64)}, compress=False)
    except (OSError, VsynthError, ValueError, KeyError):
        return None     # a cache only: any trouble means encoding afresh
    return None


#: The options that name one mock device (:func:`mock_device`), the camera's and its
#: microphone's alike.
DEVICE_OPTIONS = {
    "clips": Spec(str, "", "corpus folder (default $VSYNTH_MOCK_CLIPS)"),
    "n": Spec(int, 2, "clips played", minval=1),
    "first": Spec(int, 0, "the first clip played (0: the first by name)", minval=0),
    "session": Spec(str, "", "a label: another label is another device (own epoch)"),
}


def mock_device(folder: str, options: dict) -> tuple:
    """What names one mock device (a camera and its microphone): the clips and session."""
    return (str(Path(folder).resolve()), options["first"], options["n"], options["session"])


def _ints(text: str) -> set[int]:
    return {int(x) for x in text.split(",") if x.strip()}


class MockCamera(Camera):
    """A paced camera playing corpus clips (see the module docstring for the URL)."""

    FORM = "mock://?clips=DIR"
    OPTIONS = {
        **DEVICE_OPTIONS,
        "width": Spec(int, 0, "scale the clips to this width (with height)", minval=1),
        "height": Spec(int, 0, "scale the clips to this height (with width)", minval=1),
        "fps": Spec(float, 25.0, "frame rate", above=0),
        "format": Spec(fourcc, "MJPG", "what the device sends", choices=tuple(FORMATS)),
        "quality": Spec(int, 85, "JPEG quality", minval=1, maxval=100),
        "start": Spec(float, 0.0, "seconds the device's epoch is shifted by (> 0: its first "
                                  "frame comes that long after the opening)"),
        "missing": Spec(float, 0.0, "seconds not plugged in at first", minval=0),
        "unplug_at": Spec(float, -1.0, "seconds when it vanishes (-1: never)"),
        "unplug_for": Spec(float, 0.0, "seconds it stays away", minval=0),
        "stall_at": Spec(float, -1.0, "seconds when it stalls (-1: never)"),
        "stall_for": Spec(float, 0.0, "seconds the stall lasts", minval=0),
        "corrupt": Spec(str, "", "sequence numbers of corrupt frames, I,J,..."),
        "corrupt_every": Spec(int, 0, "every N-th frame corrupt (0: none)", minval=0),
        "jump": Spec(str, "", "timestamp glitches, I:DT,..."),
        "frames": Spec(int, 0, "frames produced, then a stall for ever (0: no end)",
                       minval=0),
        "switch_at": Spec(int, -1, "frame from which the other format is sent (-1: never)"),
    }

    @classmethod
    def check(cls, url: DeviceURL, deep: bool = False) -> None:
        """A clips folder named (``clips`` or ``$VSYNTH_MOCK_CLIPS``) holds clips: a missing
        one never appears. (Without one the device is missing, as the tests want it.)"""
        o = url.read(cls.OPTIONS)
        folder = o["clips"] or os.environ.get("VSYNTH_MOCK_CLIPS", "")
        if not folder:
            return
        try:
            clip_paths(folder, o["n"], o["first"])
        except CameraMissing as e:
            raise ValueError(str(e)) from None

    def __init__(self, url: DeviceURL, controls: dict | None = None) -> None:
        super().__init__()
        o = url.read(self.OPTIONS)
        self.format = o["format"]
        w, h = o["width"], o["height"]
        if (w > 0) != (h > 0):
            raise ValueError("mock camera: give both width and height, or neither")
        self.fps = o["fps"]
        self.switch_at = o["switch_at"]
        self.missing = o["missing"]
        self.unplug = (o["unplug_at"], o["unplug_for"])
        self.stall = (o["stall_at"], o["stall_for"])
        self.corrupt = _ints(o["corrupt"])
        self.corrupt_every = o["corrupt_every"]
        self.jumps = {int(k): float(v) for k, v in
                      (p.split(":") for p in o["jump"].split(",") if p.strip())}
        self.max_frames = o["frames"]
        folder = o["clips"] or os.environ.get("VSYNTH_MOCK_CLIPS", "")
        if not folder:
            raise CameraMissing("mock camera: no clips folder (clips=DIR or "
                                "$VSYNTH_MOCK_CLIPS)")
        self.frames, (self.height, self.width) = _load(    # cached after the first open
            clip_paths(folder, o["n"], o["first"]), (w, h) if w else None, self.format,
            o["quality"])
        self.epoch = device_epoch(url.url, mock_device(folder, o), o["start"])
        t = self._t()
        if (self.missing and t < self.missing) or self._in(self.unplug, t):
            raise CameraMissing(f"mock camera {url.url}: no device (t = {t:.2f} s)")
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
        data = self.frames[n % len(self.frames)]
        corrupt = n in self.corrupt or (self.corrupt_every and n % self.corrupt_every == 0
                                        and n > 0)
        every = self.corrupt_every
        truncated = n % 2 if n in self.corrupt or not every else (n // every) % 2
        fmt = self.format
        if corrupt and truncated and fmt == "BGR":   # the camera layer refuses the image
            self.stats["dropped"] += 0 if last is None else max(0, n - last - 1)
            self.stats["corrupt"] += 1
            raise CorruptFrame(f"mock camera: frame {n} truncated")
        if corrupt and truncated:                    # delivered; its decode refuses it
            data = data[: len(data) * 2 // 3]
        elif corrupt:
            data = encode_frame(self._rng.integers(0, 256, (self.height, self.width, 3),
                                                   dtype=np.uint8), fmt)
        elif self.format == "BGR":
            data = data.copy()
        if 0 <= self.switch_at <= n and fmt != "BGR":
            # The device now sends the other format, the consumer still expects its own.
            data = self._other_format(data)
        return self._check(data, n, ts, last, fmt)

    def _other_format(self, data):
        img = Frame(data, 0, 0.0, 0, self.format, self.width, self.height).image
        return encode_frame(img, "YUYV" if self.format == "MJPG" else "MJPG")

    def info(self) -> dict:
        return {**super().info(), "kind": "mock", "format": self.format,
                "clip_frames": len(self.frames)}
