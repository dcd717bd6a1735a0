"""The camera thread of the capture box and the drop-oldest queue it fills.

:class:`CameraWorker` opens the camera (again every ``reopen_interval`` while it is
missing), reads the newest frame and puts it in a :class:`FrameQueue` that drops its
oldest frame when full, so the tracker always works on the most recent picture and never
falls behind. A camera that stalls for ``stall_reset`` seconds is closed, USB-reset
(pyusb, when the camera's USB ids are configured) and reopened.
"""

from __future__ import annotations

import collections
import logging
import threading
import time

from firmware_host.camera import CameraTimeout, CorruptFrame, Frame, open_camera, usb

__all__ = ["FrameQueue", "CameraWorker"]

log = logging.getLogger("vsynth.capture")

_CAMERA_COUNTERS = ("frames", "dropped", "corrupt", "timeouts")


class FrameQueue:
    """A bounded frame queue that drops the oldest frame when full."""

    def __init__(self, size: int = 2) -> None:
        self._q: collections.deque[Frame] = collections.deque(maxlen=max(1, size))
        self._cv = threading.Condition()
        self.dropped = 0

    def put(self, frame: Frame) -> None:
        with self._cv:
            if len(self._q) == self._q.maxlen:
                self.dropped += 1
            self._q.append(frame)
            self._cv.notify()

    def get(self, timeout: float) -> Frame | None:
        with self._cv:
            if not self._q:
                self._cv.wait(timeout)
            return self._q.popleft() if self._q else None

    def __len__(self) -> int:
        with self._cv:
            return len(self._q)


class CameraWorker:
    """The camera thread: open, read newest frames into a :class:`FrameQueue`, reopen.

    Parameters
    ----------
    settings : CameraSettings
        ``[camera]``: the URL, timeouts, controls and USB ids.
    queue : FrameQueue
    stop : threading.Event
    opener : callable, optional
        ``opener(url, controls=None) -> Camera`` (default :func:`open_camera`).
    usb_backend : usb.backend.IBackend, optional
        pyusb's backend (tests enumerate a fake camera).

    Attributes
    ----------
    state : str
        ``"starting"``, ``"ok"``, ``"missing"`` or ``"stalled"``.
    stats : dict
        Opens, failures, losses, stalls, resets and the cameras' own counters summed.
    fatal : Exception or None
        A configuration error found on opening (the thread has ended).
    """

    def __init__(self, settings, queue: FrameQueue, stop: threading.Event, opener=None,
                 usb_backend=None) -> None:
        self.settings, self.queue, self.stop = settings, queue, stop
        self.url = settings.url
        self._open = opener or open_camera
        self._usb_backend = usb_backend
        self.state = "starting"
        self.detail = ""
        self.fatal: Exception | None = None
        self.last_seq: int | None = None
        self.stats = {"opens": 0, "open_failures": 0, "losses": 0, "stalls": 0,
                      "usb_resets": 0, "frames": 0, "dropped": 0, "corrupt": 0,
                      "timeouts": 0, "seq_restarts": 0}
        self.info: dict = {}
        self.usb_info: dict = {}
        self._cam = None
        self._last_frame = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="camera", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def join(self, timeout: float | None = None) -> None:
        self._thread.join(timeout)

    def _set(self, state: str, detail: str) -> None:
        if state != self.state:
            log.log(logging.INFO if state == "ok" else logging.WARNING, "camera %s: %s (%s)",
                    self.url, state, detail)
        self.state, self.detail = state, detail

    def counters(self) -> dict:
        """:attr:`stats` including the open camera's own counters so far."""
        out = dict(self.stats)
        cam = self._cam
        if cam is not None:
            for k in _CAMERA_COUNTERS:
                out[k] += cam.stats.get(k, 0)
        return out

    # ---- the thread --------------------------------------------------------------------
    def _run(self) -> None:
        try:
            while not self.stop.is_set() and self.fatal is None:
                if self._cam is None:
                    self._open_camera()
                else:
                    self._read_frame()
        finally:
            if self._cam is not None:
                self._close_camera()

    def _open_camera(self) -> None:
        try:
            cam = self._open(self.url, controls=self.settings.controls or None)
        except ValueError as e:        # a bad URL is a configuration error
            self.fatal = e
            self._set("missing", str(e))
            return
        except Exception as e:      # CameraMissing, OSError, a driver bug
            if not isinstance(e, OSError):
                log.exception("camera %s: unexpected error opening", self.url)
            self.stats["open_failures"] += 1
            self._set("missing", str(e))
            self.stop.wait(self.settings.reopen_interval)
            return
        self.stats["opens"] += 1
        if self.stats["opens"] == 1:
            self._usb_describe()
        self._cam = cam
        self.info = cam.info()
        self._last_frame = time.monotonic()
        self._set("ok", f"open: {self.info}")

    def _close_camera(self) -> None:
        """Fold the open camera's counters into :attr:`stats` and close it."""
        cam, self._cam = self._cam, None
        for k in _CAMERA_COUNTERS:
            self.stats[k] += cam.stats.get(k, 0)
        cam.close()

    def _read_frame(self) -> None:
        try:
            f = self._cam.read(self.settings.read_timeout)
        except CorruptFrame as e:
            log.debug("camera: %s", e)
            return
        except CameraTimeout as e:
            self._stalled(e)
            return
        except Exception as e:   # CameraGone, any device error, a driver bug
            if not isinstance(e, OSError):
                log.exception("camera %s: unexpected error (reopening)", self.url)
            self.stats["losses"] += 1
            self._set("missing", f"lost: {e}")
            self._close_camera()
            return
        self._last_frame = time.monotonic()
        if self.state != "ok":
            self._set("ok", "frames flowing again")
        if self.last_seq is not None and f.seq <= self.last_seq:
            self.stats["seq_restarts"] += 1   # a reopened device counts afresh
        self.last_seq = f.seq
        self.queue.put(f)

    def _stalled(self, e: CameraTimeout) -> None:
        stalled = time.monotonic() - self._last_frame
        if self.state != "stalled":
            self.stats["stalls"] += 1
        self._set("stalled", f"{e}; no frame for {stalled:.1f} s")
        if stalled >= self.settings.stall_reset:
            log.warning("camera %s: stalled %.1f s: closing and reopening", self.url, stalled)
            self._close_camera()
            self._usb_reset()

    # ---- pyusb -------------------------------------------------------------------------
    def _usb_find(self):
        """The camera's USB device, or None (also when no USB ids are configured)."""
        s = self.settings
        if s.usb_vendor < 0:
            return None
        return usb.find_camera(s.usb_vendor, None if s.usb_product < 0 else s.usb_product,
                               s.usb_serial or None, backend=self._usb_backend)

    def _usb_describe(self) -> None:
        """Log the camera's USB descriptors (pyusb; no interface is claimed)."""
        try:
            dev = self._usb_find()
            if dev is None:
                if self.settings.usb_vendor >= 0:
                    log.warning("camera: no USB video device %04x matches the configuration",
                                self.settings.usb_vendor)
                return
            self.usb_info = usb.describe(dev)
            log.info("camera USB device: %s", self.usb_info)
        except Exception as e:     # diagnostics only: never stop the pipeline for them
            log.warning("camera: reading USB descriptors failed: %s", e)

    def _usb_reset(self) -> None:
        try:
            dev = self._usb_find()
        except Exception as e:
            log.warning("camera: USB lookup failed: %s", e)
            return
        if dev is not None and usb.reset_device(dev):
            self.stats["usb_resets"] += 1
            log.warning("camera: USB reset of %04x:%04x", dev.idVendor, dev.idProduct)
