"""The capture pipeline: camera frame -> parameters -> packets -> link.

The *camera thread* (:class:`~firmware_host.capture.camera_worker.CameraWorker`) fills a
drop-oldest queue. The *pipeline loop* (the caller's thread) takes each frame, tracks it
(:class:`~firmware_host.capture.tracking.CameraTracker`), maps the parameters to codec
coordinates (:meth:`vsynth.codec.StreamCoding.forward`), bundles them into packets
(:class:`vsynth.codec.Packetiser`, each FRAMES packet stamped with its frames' camera
time) and queues them on the link (:class:`~firmware_host.link.keeper.LinkKeeper`), which
never blocks (serial links drop their oldest packet; a down link drops and counts).

Once the first second of frames is tracked, a fresh still of the session
(:class:`~firmware_host.capture.still.SessionStill`) goes to the receiver a little at a
time beside the frames (``link.still_rate`` bit/s; 0: none), and a new one whenever the
scene around the head has changed.

HELLO goes out on every (re)connect, in answer to the receiver's CHALLENGE, and as a
keepalive after ``hello_interval`` seconds without any packet sent (never while frames
flow); STATUS packets say when the camera is missing, stalled or tracking is lost (on
each change and every ``status_interval`` while it lasts). Every frame is accounted for in
:attr:`CapturePipeline.stats`. The watchdog is pinged only when frames were really
processed since the last ping (or, optionally, while the camera is known to be missing
and being reopened).
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass

import numpy as np

from firmware_host.camera import CorruptFrame, Frame
from firmware_host.capture.camera_worker import CameraWorker
from firmware_host.capture.still import SessionStill
from firmware_host.daemon.notify import Notifier
from firmware_host.daemon.rolling import Rolling
from firmware_host.link.keeper import LinkKeeper
from firmware_host.recording import FrameRecorder, StreamRecorder, paused_note
from vsynth.codec import Authenticator, Packetiser, StreamCoding

__all__ = ["CaptureParts", "CapturePipeline"]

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


@dataclass
class CaptureParts:
    """What a :class:`CapturePipeline` is assembled from (by
    :func:`firmware_host.capture.daemon.build_pipeline`; tests inject their own).

    Attributes
    ----------
    tracker : object
        ``track(frame) -> TrackedFrame`` (:class:`~firmware_host.capture.tracking.CameraTracker`).
    coding : vsynth.codec.StreamCoding
        Parameters <-> codec coordinates and the codec table.
    camera : CameraWorker
        The camera thread and (``camera.queue``) the frames it queues.
    link : LinkKeeper
    notifier : Notifier
    stop : threading.Event
    auth : Authenticator, optional
        Signs the packets (None: explicitly unauthenticated).
    recorder : StreamRecorder, optional
        Tracked parameters and what the receiver decodes of them.
    frame_recorder : FrameRecorder, optional
        The camera's frames.
    """

    tracker: object
    coding: StreamCoding
    camera: CameraWorker
    link: LinkKeeper
    notifier: Notifier
    stop: threading.Event
    auth: Authenticator | None = None
    recorder: StreamRecorder | None = None
    frame_recorder: FrameRecorder | None = None


class CapturePipeline:
    """camera -> tracker -> packetiser -> link, with accounting, STATUS, HELLO and watchdog.

    Parameters
    ----------
    settings : CaptureSettings
        The ``[link]`` bundling and keepalive, ``[pipeline]`` ``status_interval`` and
        ``max_frames`` (0: until ``stop``), ``[service]`` watchdog policy.
    parts : CaptureParts
    """

    def __init__(self, settings, parts: CaptureParts) -> None:
        self.settings = settings
        self.tracker, self.coding, self.camera = parts.tracker, parts.coding, parts.camera
        self.queue = parts.camera.queue
        self.link, self.notifier, self.stop = parts.link, parts.notifier, parts.stop
        self.recorder, self.frame_recorder = parts.recorder, parts.frame_recorder
        lk = settings.link
        self.packetiser = Packetiser(parts.coding.table, auth=parts.auth, bundle=lk.bundle,
                                     hello_interval=lk.hello_interval,
                                     timestamps=lk.timestamps, still_rate=lk.still_rate,
                                     keyframe_interval=max(1, round(
                                         lk.keyframe_refresh * parts.coding.table.fps)),
                                     jump_scale=parts.coding.jump_scale)
        self.session_still = SessionStill() if lk.still_rate > 0 else None
        self._stills: list[bytes] = []  # blobs of the newest still not yet handed over
        self.link.on_connect = self._connected
        self.stats = {"taken": 0, "processed": 0, "coded": 0, "tracking_lost": 0,
                      "undecodable": 0, "timestamp_jumps": 0, "status_packets": 0,
                      "tracker_errors": 0, "hellos": 0, "cpu_s": 0.0}
        self.cpu_ms = Rolling()      # bounded: percentiles over the last frames
        self.ready = False
        self._rec_pending: list[tuple] = []
        self._tracking_lost = False
        self._last_ts: float | None = None
        self._t_first: float | None = None
        self._t_last: float | None = None
        self._proc0 = 0.0
        self._proc_frames0 = 0
        self._progress = False
        self._state = "starting"
        self._state_sent = 0.0
        self._last_status_text = 0.0

    def _connected(self) -> None:
        self.packetiser.encoder.request_keyframe()
        self._send([self.packetiser.hello()])
        self._state_sent = 0.0   # repeat the current state to the new peer

    def _next_still(self, blobs: list[bytes] | None) -> None:
        """A new still's blobs replace any still queued; each goes to the packetiser once
        the one before it is acknowledged (or all its passes are sent)."""
        if blobs:
            self._stills = list(blobs)
            self.packetiser.send_still(self._stills.pop(0))
        elif self._stills and self.packetiser.still.done:
            self.packetiser.send_still(self._stills.pop(0))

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
        due = state not in ("ok", "starting") and \
            now - self._state_sent >= self.settings.pipeline.status_interval
        if (changed or due) and state != "starting":
            self._state_sent = now
            if self.link.up:
                self._send([self.packetiser.status(*_wire_status(state, self.camera.detail))])
                self.stats["status_packets"] += 1
        if now - self._last_status_text >= 1.0:
            self._last_status_text = now
            s = self.stats
            self.notifier.status(f"{state}: {s['processed']} frames, {s['coded']} coded, "
                                 f"{self.dropped_total()} dropped, {s['tracking_lost']} lost, "
                                 f"link {'up' if self.link.up else 'down'}"
                                 + paused_note(*self._record_pauses()))


    def _record_pauses(self) -> list:
        return [r.pause for r in (self.recorder, self.frame_recorder) if r is not None]

    def dropped_total(self) -> int:
        return self.queue.dropped + self.camera.counters()["dropped"]

    # ---- one frame ---------------------------------------------------------------------
    def _timestamp(self, f: Frame) -> float:
        """The frame's camera time, or its arrival time when the device's is implausible."""
        now = time.monotonic()
        ts = f.timestamp
        if not (now - 2.0 <= ts <= now + 0.05) or (self._last_ts is not None
                                                   and ts <= self._last_ts):
            self.stats["timestamp_jumps"] += 1
            log.warning("camera frame %d: timestamp jump (%.3f s from now); using arrival "
                        "time", f.seq, ts - now)
            return now
        self._last_ts = ts      # the last plausible device timestamp
        return ts

    def _frame(self, f: Frame) -> None:
        self.stats["taken"] += 1
        ts = self._timestamp(f)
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
        converged = r is not None and r.converged
        if converged:
            self._send(self.packetiser.push(self.coding.forward(r.params), ts))
            if self.session_still is not None:
                self._next_still(self.session_still.add(f, r.params, r.landmarks))
        self.stats["coded" if converged else "tracking_lost"] += 1
        self._tracking_lost = not converged
        dt = time.thread_time() - c0
        self.stats["cpu_s"] += dt
        if r is None:
            return
        self.cpu_ms.append(dt * 1000)
        if self.recorder is not None:
            idx = self.packetiser.frame_index - 1 if converged else -1
            self._rec_pending.append((idx, ts, r.params, converged, f.seq, r.residual))
            self._record_coded()
        if self.frame_recorder is not None:
            self.frame_recorder.add(f.image)
        self._progressed()

    def _progressed(self) -> None:
        """A frame was processed: the watchdog may be pinged, READY once the link is up."""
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
        dec, first = self.packetiser.last_decoded, self.packetiser.last_first_index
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
                    self._send(self.packetiser.handle(p))
                if self.link.up:
                    self._send(self.packetiser.poll())     # keepalive HELLO while silent
                now = time.monotonic()
                self._status(now)
                if self.notifier.watchdog_due(now):
                    missing = self.camera.state == "missing" and \
                        self.settings.service.watchdog_while_camera_missing
                    if self._progress or missing:
                        self.notifier.watchdog(now)
                        self._progress = False
                limit = self.settings.pipeline.max_frames
                if limit and self.stats["taken"] >= limit:
                    break
        finally:
            self.stop.set()
            self.camera.join(5.0)
            self._send(self.packetiser.flush())
            if self.recorder is not None:
                self._record_coded()
            if self.link.up:
                self._send([self.packetiser.status("sender_stopping", "capture stopped")])

    def summary(self) -> dict:
        """Every counter: camera, queue, tracker, packetiser, link."""
        s = dict(self.stats)
        s["hellos"] = self.packetiser.stats["hellos"]
        cam = self.camera.counters()
        s.update(camera_frames=cam["frames"], camera_dropped=cam["dropped"],
                 camera_corrupt=cam["corrupt"], camera_timeouts=cam["timeouts"],
                 camera_opens=cam["opens"], camera_open_failures=cam["open_failures"],
                 camera_losses=cam["losses"], camera_stalls=cam["stalls"],
                 usb_resets=cam["usb_resets"], queue_dropped=self.queue.dropped,
                 queued_at_exit=len(self.queue), packets=self.packetiser.stats["packets"],
                 packet_bytes=self.packetiser.stats["packet_bytes"],
                 keyframe_requests=self.packetiser.stats["keyframe_requests"],
                 jumps=self.packetiser.stats["jumps"],
                 still_packets=self.packetiser.stats["still_packets"],
                 still_bytes=self.packetiser.stats["still_bytes"],
                 stills_acked=self.packetiser.stats["stills_acked"],
                 frame_index=self.packetiser.frame_index, link=self.link.stats,
                 link_stats=self.link.link_stats(), state=self._state)
        span = (self._t_last - self._t_first) if self._t_first is not None else 0.0
        s["fps_sustained"] = (s["processed"] - 1) / span if span > 0 else 0.0
        if s["processed"] and self._t_first is not None:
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
