"""``vsynth-capture``: the capture-box daemon (camera -> tracker -> packetiser -> link).

Reads ``/etc/vsynth/capture.toml`` (or the ``--config`` files; the schema is
:class:`~firmware_host.capture.settings.CaptureSettings`), notifies systemd (READY after
the first frame is processed, STATUS, WATCHDOG while frames flow), stops cleanly on
SIGTERM. Exit codes: 0 clean stop, 78 bad configuration, 69 link unavailable, 1 other.
"""

from __future__ import annotations

import logging
import threading

import cv2

from firmware_host.capture.camera_worker import CameraWorker, FrameQueue
from firmware_host.capture.pipeline import CaptureParts, CapturePipeline
from firmware_host.capture.settings import CaptureSettings
from firmware_host.capture.tracking import CameraTracker
from firmware_host.daemon.config import ConfigError
from firmware_host.daemon.notify import Notifier
from firmware_host.daemon.service import (
    Daemon,
    close_all,
    keep_link,
    link_authenticator,
    load_face_model,
    run_daemon,
    write_stats,
)
from firmware_host.recording import FrameRecorder, Retention, StreamRecorder
from vsynth.codec import coding_for_model

__all__ = ["main", "build_pipeline", "finish", "CAPTURE"]

log = logging.getLogger("vsynth.capture")


def build_pipeline(settings: CaptureSettings, stop: threading.Event, notifier: Notifier,
                   tracker=None, camera_opener=None, link_opener=None) -> CapturePipeline:
    """Assemble the pipeline from checked settings (injectable parts for tests)."""
    cv2.setNumThreads(1)
    t, rec = settings.tracker, settings.record
    model = load_face_model(settings.model.path)
    auth = link_authenticator(settings.link, "sender", log)
    if tracker is None:
        try:
            tracker = CameraTracker(model, t.algorithm, t.detector or None, t.decode_octave)
        except (OSError, ValueError) as e:
            raise ConfigError(f"tracker: {e}") from None
    coding = coding_for_model(model, settings.link.bitrate)
    camera = CameraWorker(settings.camera, FrameQueue(settings.pipeline.queue), stop,
                          opener=camera_opener)
    keep = Retention.from_settings(rec)
    recorder = StreamRecorder.for_stream(rec.params, "sender", model.model_id, coding.table,
                                         keep) if rec.params else None
    frames = FrameRecorder(rec.frames, coding.table.fps, rec.frames_every,
                           segment_s=rec.segment_s, retention=keep) if rec.frames else None
    link = keep_link(settings.link, link_opener, auth is not None)
    return CapturePipeline(settings, CaptureParts(tracker, coding, camera, link, notifier,
                                                  stop, auth, recorder, frames))


def finish(pipe: CapturePipeline, settings: CaptureSettings) -> tuple[dict, bool]:
    """After :meth:`CapturePipeline.run`: close recordings, drain and close the link,
    write the stats file. Returns ``(summary, ok)``."""
    recorders = [r for r in (pipe.recorder, pipe.frame_recorder) if r is not None]
    ok = close_all([r.close for r in recorders], log)
    left = pipe.link.drain(2.0)
    summary = pipe.summary()
    summary["link_unsent_at_exit"] = left
    if pipe.frame_recorder is not None:
        summary["frame_recorder"] = pipe.frame_recorder.stats
    if pipe.recorder is not None:
        summary["params_recorder"] = pipe.recorder.stats
    pipe.link.close()
    write_stats(settings.pipeline.stats_file, summary)
    log.info("stopped: %d frames processed, %d coded, %d dropped, %d tracking lost, "
             "%.1f ms CPU a frame", summary["processed"], summary["coded"],
             pipe.dropped_total(), summary["tracking_lost"], summary["cpu_ms_per_frame"])
    return summary, ok


CAPTURE = Daemon(
    prog="vsynth-capture",
    description="Track a head-mounted camera into face parameters and send them as packets "
                "over a serial line or UDP.",
    default_config="/etc/vsynth/capture.toml",
    settings=CaptureSettings,
    overrides=(("--camera", "camera.url"), ("--link", "link.url"),
               ("--key-file", "link.key_file"), ("--model", "model.path"),
               ("--max-frames", "pipeline.max_frames"), ("--stats-file", "pipeline.stats_file"),
               ("--record-params", "record.params")),
    build=build_pipeline, finish=finish, starting="starting: waiting for the camera")


def main(argv: list[str] | None = None) -> int:
    """``vsynth-capture`` (see the module docstring)."""
    return run_daemon(CAPTURE, argv)
