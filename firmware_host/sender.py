"""The capture pipeline: camera -> tracker -> codec -> link.

Two threads. The *camera thread* opens the camera (again every ``reopen_interval`` while it
is missing), reads the newest frame and puts it in a bounded queue that drops its oldest
frame when full, so the tracker always works on the most recent picture and never falls
behind. The *pipeline loop* (the caller's thread) takes frames, tracks them, codes the
parameters into packets (:class:`vsynth.codec.Sender`) and queues them on the link, which
never blocks (serial links drop their oldest packet; a down link drops and counts).

HELLO goes out on every (re)connect, in answer to the receiver's CHALLENGE, and as a
keepalive after ``hello_interval`` seconds without any packet sent (never while frames
flow); STATUS packets say when
the camera is missing, stalled or tracking is lost (on each change and every
``status_interval`` while it lasts). Every frame is accounted for in :attr:`stats`.
The watchdog is pinged only when frames were really processed since the last ping (or,
optionally, while the camera is known to be missing and being reopened).
"""

from __future__ import annotations

import collections
import logging
import threading
import time

import numpy as np

from firmware_host.camera import (
    CameraTimeout,
    CorruptFrame,
    Frame,
    open_camera,
)
from firmware_host.linkkeeper import LinkKeeper
from firmware_host.recording import paused_note
from firmware_host.rolling import Rolling
from vsynth.codec import Packetiser

__all__ = ["FrameQueue", "CameraWorker", "CapturePipeline"]

log = logging.getLogger("vsynth.capture")


def _wire_status(state: str, detail: str) -> tuple[str, str]:
    """The STATUS packet for a pipeline state (the codec's codes; the text says more)."""
    if state == "camera_stalled":
        return "no_camera", f"camera stalled: {detail}"
    if state == "no_camera":
        return "no_camera", f"camera missing: {detail}"
    if state == "tracking_lost":
        return "tracking_lost", "face not found"
    return state, detail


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

    Attributes
    ----------
    state : str
        ``"starting"``, ``"ok"``, ``"missing"`` or ``"stalled"``.
    stats : dict
        Opens, failures, losses, stalls, resets and the cameras' own counters summed.
    """

    def __init__(self, url: str, queue: FrameQueue, stop: threading.Event,
                 read_timeout: float = 1.0, reopen_interval: float = 1.0,
                 stall_reset: float = 3.0, controls: dict | None = None, usb: dict | None = None,
                 opener=None) -> None:
        self.url, self.queue, self.stop = url, queue, stop
        self.read_timeout, self.reopen_interval = read_timeout, reopen_interval
        self.stall_reset = stall_reset
        self.controls, self.usb = controls or {}, usb or {}
        self._open = opener or open_camera
        self.state = "starting"
        self.detail = ""
        self.fatal: Exception | None = None
        self.first_seq: int | None = None
        self.last_seq: int | None = None
        self.stats = {"opens": 0, "open_failures": 0, "losses": 0, "stalls": 0,
                      "usb_resets": 0, "frames": 0, "dropped": 0, "corrupt": 0,
                      "timeouts": 0, "seq_restarts": 0}
        self.info: dict = {}
        self.usb_info: dict = {}
        self._cam = None
        self._thread = threading.Thread(target=self._run, name="camera", daemon=True)
        self.changes = 0

    def start(self) -> None:
        self._thread.start()

    def join(self, timeout: float | None = None) -> None:
        self._thread.join(timeout)

    def _set(self, state: str, detail: str) -> None:
        if state != self.state:
            log.log(logging.INFO if state == "ok" else logging.WARNING, "camera %s: %s (%s)",
                    self.url, state, detail)
            self.changes += 1
        self.state, self.detail = state, detail

    def _fold(self, cam) -> None:
        for k in ("frames", "dropped", "corrupt", "timeouts"):
            self.stats[k] += cam.stats.get(k, 0)
        self._cam = None

    def counters(self) -> dict:
        """:attr:`stats` including the open camera's own counters so far."""
        out = dict(self.stats)
        cam = self._cam
        if cam is not None:
            for k in ("frames", "dropped", "corrupt", "timeouts"):
                out[k] += cam.stats.get(k, 0)
        return out

    def _run(self) -> None:
        cam = None
        last_frame = time.monotonic()
        try:
            while not self.stop.is_set():
                if cam is None:
                    try:
                        cam = self._open(self.url, controls=self.controls or None)
                    except ValueError as e:        # a bad URL is a configuration error
                        self.fatal = e
                        self._set("missing", str(e))
                        return
                    except Exception as e:      # CameraMissing, OSError, a driver bug
                        if not isinstance(e, OSError):
                            log.exception("camera %s: unexpected error opening", self.url)
                        self.stats["open_failures"] += 1
                        self._set("missing", str(e))
                        self.stop.wait(self.reopen_interval)
                        continue
                    self.stats["opens"] += 1
                    if self.stats["opens"] == 1:
                        self._usb_describe()
                    self._cam = cam
                    self.info = cam.info()
                    last_frame = time.monotonic()
                    self._set("ok", f"open: {self.info}")
                try:
                    f = cam.read(self.read_timeout)
                except CorruptFrame as e:
                    log.debug("camera: %s", e)
                    continue
                except CameraTimeout as e:
                    stalled = time.monotonic() - last_frame
                    if self.state != "stalled":
                        self.stats["stalls"] += 1
                    self._set("stalled", f"{e}; no frame for {stalled:.1f} s")
                    if stalled >= self.stall_reset:
                        log.warning("camera %s: stalled %.1f s: closing and reopening",
                                    self.url, stalled)
                        self._fold(cam)
                        cam.close()
                        cam = None
                        self._usb_reset()
                    continue
                except Exception as e:   # CameraGone, any device error, a driver bug
                    if not isinstance(e, OSError):
                        log.exception("camera %s: unexpected error (reopening)", self.url)
                    self.stats["losses"] += 1
                    self._set("missing", f"lost: {e}")
                    self._fold(cam)
                    cam.close()
                    cam = None
                    continue
                last_frame = time.monotonic()
                if self.state != "ok":
                    self._set("ok", "frames flowing again")
                if self.first_seq is None:
                    self.first_seq = f.seq
                if self.last_seq is not None and f.seq <= self.last_seq:
                    self.stats["seq_restarts"] += 1   # a reopened device counts afresh
                self.last_seq = f.seq
                self.queue.put(f)
        finally:
            if cam is not None:
                self._fold(cam)
                cam.close()

    def _usb_find(self):
        vendor = self.usb.get("vendor", -1)
        if vendor is None or vendor < 0:
            return None
        from firmware_host.camera.usb import find_camera

        product = self.usb.get("product", -1)
        return find_camera(vendor, None if product < 0 else product,
                           self.usb.get("serial") or None, backend=self.usb.get("backend"))

    def _usb_describe(self) -> None:
        """Log the camera's USB descriptors (pyusb; no interface is claimed)."""
        try:
            dev = self._usb_find()
            if dev is None:
                if self.usb.get("vendor", -1) >= 0:
                    log.warning("camera: no USB video device %04x matches the configuration",
                                self.usb["vendor"])
                return
            from firmware_host.camera.usb import describe

            self.usb_info = describe(dev)
            log.info("camera USB device: %s", self.usb_info)
        except Exception as e:     # diagnostics only: never stop the pipeline for them
            log.warning("camera: reading USB descriptors failed: %s", e)

    def _usb_reset(self) -> None:
        from firmware_host.camera.usb import reset_device

        try:
            dev = self._usb_find()
        except Exception as e:
            log.warning("camera: USB lookup failed: %s", e)
            return
        if dev is not None and reset_device(dev):
            self.stats["usb_resets"] += 1
            log.warning("camera: USB reset of %04x:%04x", dev.idVendor, dev.idProduct)


class CapturePipeline:
    """camera -> tracker -> codec -> link, with accounting, STATUS, HELLO and watchdog.

    Parameters
    ----------
    tracker : object
        ``track(image) -> TrackedFrame`` (:class:`firmware_host.tracking.FaceTracker`).
    coding : vsynth.codec.StreamCoding
        Parameters <-> codec coordinates and the codec table
        (:func:`vsynth.codec.coding_for_model`).
    camera : CameraWorker
    queue : FrameQueue
    link : LinkKeeper
    notifier : Notifier
    bundle, hello_interval, status_interval : see the configuration schema
    auth : Authenticator, optional
    recorder, frame_recorder : optional
        :class:`~firmware_host.record.StreamRecorder` (receives tracked and decoded
        parameters) and :class:`~firmware_host.record.FrameRecorder`.
    max_frames : int
        Stop after this many frames taken from the camera (0: until ``stop``).
    watchdog_while_missing : bool
    """

    def __init__(self, tracker, coding, camera: CameraWorker, queue: FrameQueue,
                 link: LinkKeeper, notifier, stop: threading.Event, bundle: int = 1,
                 hello_interval: float = 2.0, status_interval: float = 1.0, auth=None,
                 timestamps: bool = False,
                 recorder=None, frame_recorder=None, max_frames: int = 0,
                 watchdog_while_missing: bool = True) -> None:
        self.tracker, self.camera, self.queue = tracker, camera, queue
        self.coding, self.table = coding, coding.table
        table = coding.table
        self.link, self.notifier, self.stop = link, notifier, stop
        self.status_interval = status_interval
        self.recorder, self.frame_recorder = recorder, frame_recorder
        self.max_frames = max_frames
        self.watchdog_while_missing = watchdog_while_missing
        self._rec_pending: list[tuple] = []
        self.codec = Packetiser(table, auth=auth, bundle=bundle, hello_interval=hello_interval,
                                timestamps=timestamps)
        link.on_connect = self._connected
        self.stats = {"taken": 0, "processed": 0, "coded": 0, "tracking_lost": 0,
                      "undecodable": 0,
                      "timestamp_jumps": 0, "status_packets": 0, "tracker_errors": 0, "hellos": 0,
                      "cpu_s": 0.0}
        self.cpu_ms = Rolling()      # bounded: percentiles over the last frames
        self.ready = False
        self._last_ts: float | None = None
        self._t_first: float | None = None
        self._t_last: float | None = None
        self._progress = False
        self._state = "starting"
        self._state_sent = 0.0
        self._last_status_text = 0.0

    def _connected(self) -> None:
        self.codec.encoder.request_keyframe()
        self._send([self.codec.hello()])
        self._state_sent = 0.0   # repeat the current state to the new peer

    def _send(self, packets) -> None:
        for p in packets:
            self.link.send(p)

    # ---- state and STATUS --------------------------------------------------------------
    def _status(self, now: float) -> None:
        cam = self.camera.state
        state = {"ok": "ok", "starting": "starting", "missing": "no_camera",
                 "stalled": "camera_stalled"}.get(cam, cam)
        if state == "ok" and self._tracking_lost:
            state = "tracking_lost"
        changed = state != self._state
        if changed:
            log.info("state: %s -> %s (%s)", self._state, state, self.camera.detail)
            self._state = state
        due = state not in ("ok", "starting") and now - self._state_sent >= self.status_interval
        if (changed or due) and state != "starting":
            self._state_sent = now
            if self.link.up:
                self._send([self.codec.status(*_wire_status(state, self.camera.detail))])
                self.stats["status_packets"] += 1
        if now - self._last_status_text >= 1.0:
            self._last_status_text = now
            s = self.stats
            self.notifier.status(f"{state}: {s['processed']} frames, {s['coded']} coded, "
                                 f"{self.dropped_total()} dropped, {s['tracking_lost']} lost, "
                                 f"link {'up' if self.link.up else 'down'}"
                                 + paused_note(*self._record_pauses()))

    _tracking_lost = False

    def _record_pauses(self) -> list:
        return [r.pause for r in (self.recorder, self.frame_recorder) if r is not None]

    def dropped_total(self) -> int:
        return self.queue.dropped + self.camera.counters()["dropped"]

    # ---- one frame ---------------------------------------------------------------------
    def _frame(self, f: Frame) -> None:
        now = time.monotonic()
        self.stats["taken"] += 1
        ts = f.timestamp
        if not (now - 2.0 <= ts <= now + 0.05) or (self._last_ts is not None
                                                   and ts <= self._last_ts):
            self.stats["timestamp_jumps"] += 1
            log.warning("camera frame %d: timestamp jump (%.3f s from now); using arrival "
                        "time", f.seq, ts - now)
            ts = now
        else:
            self._last_ts = ts      # the last plausible device timestamp
        c0 = time.thread_time()
        try:
            r = self.tracker.track(f)     # decodes the camera's buffer (timed: CPU we pay)
        except CorruptFrame as e:         # a damaged buffer: drop it, count it, go on
            self.stats["undecodable"] += 1
            self.stats["cpu_s"] += time.thread_time() - c0
            log.debug("camera frame %d dropped: %s", f.seq, e)
            return
        except Exception:                 # a tracker bug must not stop the box
            self.stats["tracker_errors"] += 1
            log.exception("tracking frame %d failed (counted as lost)", f.seq)
            r = None
        self.stats["processed"] += 1
        if r is None:
            self.stats["tracking_lost"] += 1
            self._tracking_lost = True
            self.stats["cpu_s"] += time.thread_time() - c0
            return
        if r.converged:
            self._send(self.codec.push(self.coding.forward(r.params), ts))
            self.stats["coded"] += 1
            self._tracking_lost = False
        else:
            self.stats["tracking_lost"] += 1
            self._tracking_lost = True
        dt = time.thread_time() - c0
        self.stats["cpu_s"] += dt
        self.cpu_ms.append(dt * 1000)
        if self.recorder is not None:
            idx = self.codec.frame_index - 1 if r.converged else -1
            self._rec_pending.append((idx, ts, r.params, r.converged, f.seq, r.residual))
            self._record_coded()
        if self.frame_recorder is not None:
            self.frame_recorder.add(f.image)
        self._progress = True
        self._t_last = time.monotonic()
        if self._t_first is None:       # steady state from the first frame on (not start-up)
            self._t_first = self._t_last
            self._proc0 = time.process_time()
            self._proc_frames0 = self.stats["processed"]
        if not self.ready and self.link.up:     # READY once the pipeline really flows
            self.ready = True
            self.notifier.ready(f"tracking: first frame processed ({self.camera.info})")
            log.info("ready: first frame processed")

    def _record_coded(self) -> None:
        """Record the frames whose bundle is coded (in order), with what the receiver
        decodes for them; the others wait for their bundle (``link.bundle`` frames)."""
        dec, first = self.codec.last_decoded, self.codec.last_first_index
        while self._rec_pending:
            idx, ts, params, converged, seq, residual = self._rec_pending[0]
            coded = dec is not None and first <= idx < first + len(dec)
            if idx >= 0 and not coded and (dec is None or idx >= first + len(dec)):
                return                     # its bundle is not coded yet
            self._rec_pending.pop(0)
            self.recorder.add(idx, ts, params, converged,
                              {"decoded": self.coding.inverse(dec[idx - first]) if coded
                               else np.full_like(params, np.nan)},
                              seq=seq, residual=residual)

    # ---- the loop ----------------------------------------------------------------------
    def run(self) -> None:
        """Run until ``stop`` is set or ``max_frames`` frames were taken."""
        self.camera.start()
        try:
            while not self.stop.is_set():
                now = time.monotonic()
                self.link.ensure(now)
                if self.camera.fatal is not None:
                    raise self.camera.fatal
                f = self.queue.get(0.05)
                if f is not None:
                    self._frame(f)
                for p in self.link.recv(0.0):
                    self._send(self.codec.handle(p))
                if self.link.up:
                    self._send(self.codec.poll())     # keepalive HELLO while silent
                now = time.monotonic()
                self._status(now)
                if self.notifier.watchdog_due(now):
                    missing = self.camera.state == "missing" and self.watchdog_while_missing
                    if self._progress or missing:
                        self.notifier.watchdog(now)
                        self._progress = False
                if self.max_frames and self.stats["taken"] >= self.max_frames:
                    break
        finally:
            self.stop.set()
            self.camera.join(5.0)
            self._send(self.codec.flush())
            if self.recorder is not None:
                self._record_coded()
            if self.link.up:
                self._send([self.codec.status("sender_stopping", "capture stopped")])

    def summary(self) -> dict:
        """Every counter: camera, queue, tracker, codec, link."""
        s = dict(self.stats)
        s["hellos"] = self.codec.stats["hellos"]
        cam = self.camera.counters()
        s.update(camera_frames=cam["frames"], camera_dropped=cam["dropped"],
                 camera_corrupt=cam["corrupt"], camera_timeouts=cam["timeouts"],
                 camera_opens=cam["opens"], camera_open_failures=cam["open_failures"],
                 camera_losses=cam["losses"], camera_stalls=cam["stalls"],
                 usb_resets=cam["usb_resets"], queue_dropped=self.queue.dropped,
                 queued_at_exit=len(self.queue), packets=self.codec.stats["packets"],
                 packet_bytes=self.codec.stats["packet_bytes"],
                 keyframe_requests=self.codec.stats["keyframe_requests"],
                 frame_index=self.codec.frame_index, link=self.link.stats,
                 link_stats=self.link.link_stats(), state=self._state)
        span = (self._t_last - self._t_first) if self._t_first is not None else 0.0
        s["fps_sustained"] = (s["processed"] - 1) / span if span > 0 else 0.0
        if s["processed"] and hasattr(self, "_proc0"):
            # every thread of the process: camera (decoding; the mock's scaling), tracking,
            # coding, link writer
            n = max(1, s["processed"] - self._proc_frames0)
            s["process_cpu_ms_per_frame"] = 1000 * (time.process_time() - self._proc0) / n
        s["cpu_ms_per_frame"] = (1000 * s["cpu_s"] / s["processed"]) if s["processed"] else 0
        if self.cpu_ms:
            s["cpu_ms_p50"] = self.cpu_ms.percentile(50)
            s["cpu_ms_p99"] = self.cpu_ms.percentile(99)
        s["notify"] = dict(self.notifier.sent)
        return s
