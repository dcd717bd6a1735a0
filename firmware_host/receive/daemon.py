"""``vsynth-receive``: the receiver daemon (link -> depacketiser -> concealment -> render ->
output).

Reads ``/etc/vsynth/receive.toml`` (or ``--config``; the schema is
:class:`~firmware_host.receive.settings.ReceiveSettings`), notifies systemd (READY once
rendering, STATUS, WATCHDOG every rendered tick), stops cleanly on SIGTERM (the output
video and the parameter recording are finished). Exit codes: 0, 78 bad configuration,
69 link unavailable, 1 other.
"""

from __future__ import annotations

import logging
import threading

import cv2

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
from firmware_host.receive.outputs import open_output
from firmware_host.receive.pipeline import STATES, ReceiveParts, ReceivePipeline
from firmware_host.receive.sessions import SessionFile
from firmware_host.receive.settings import ReceiveSettings
from firmware_host.receive.sink import FrameSink, OutputFormat
from firmware_host.recording import Retention, StreamRecorder
from vsynth.codec import coding_for_model
from vsynth.render import Renderer

__all__ = ["main", "build_pipeline", "finish", "RECEIVE"]

log = logging.getLogger("vsynth.receive")


def build_pipeline(settings: ReceiveSettings, stop: threading.Event, notifier: Notifier,
                   output: FrameSink | None = None, link_opener=None) -> ReceivePipeline:
    """Assemble the receiver from checked settings (injectable parts for tests)."""
    cv2.setNumThreads(1)
    lk, o, rec = settings.link, settings.output, settings.record
    model = load_face_model(settings.model.path)
    auth = link_authenticator(lk, "receiver", log)
    coding = coding_for_model(model, lk.bitrate, o.fps)
    renderer = Renderer(model, (o.height, o.width))
    keep = Retention.from_settings(rec)
    recorder = StreamRecorder.for_stream(rec.params, "receiver", model.model_id,
                                         coding.table, keep) if rec.params else None
    display = StreamRecorder.for_stream(rec.display, "display", model.model_id,
                                        coding.table, keep, states=list(STATES)) \
        if rec.display else None
    if output is None:
        output = open_output(o.url, OutputFormat(o.fps, (o.height, o.width), rec.segment_s,
                                                 keep))
    sessions = SessionFile(lk.sessions_file) if lk.sessions_file else None
    pipe = ReceivePipeline(settings, ReceiveParts(
        coding, renderer, keep_link(lk, link_opener, auth is not None), output, notifier,
        stop, auth, sessions,
        recorder, display))
    output.attach(pipe)             # the live view shows the pipeline's state
    return pipe


def finish(pipe: ReceivePipeline, settings: ReceiveSettings) -> tuple[dict, bool]:
    """After :meth:`ReceivePipeline.run`: finish the output and the recording, close the
    link, write the stats file. Returns ``(summary, ok)``."""
    ok = close_all([pipe.output.close] + [r.close for r in (pipe.recorder, pipe.display) if r],
                   log)
    summary = pipe.summary()
    summary["output_frames"] = pipe.output.n_frames
    if pipe.recorder is not None:
        summary["params_recorder"] = pipe.recorder.stats
    if pipe.output.pause is not None:
        summary["output_recording"] = pipe.output.pause.stats()
    pipe.link.close()
    write_stats(settings.pipeline.stats_file, summary)
    log.info("stopped: %d ticks, %d frames received, %d lost, %d concealed, latency p50 "
             "%s ms", summary["ticks"], summary["frames_received"], summary["lost_frames"],
             summary["concealed"], summary.get("latency_ms_p50"))
    return summary, ok


RECEIVE = Daemon(
    prog="vsynth-receive",
    description="Receive face-parameter packets, conceal losses and render the face.",
    default_config="/etc/vsynth/receive.toml",
    settings=ReceiveSettings,
    overrides=(("--link", "link.url"), ("--key-file", "link.key_file"),
               ("--output", "output.url"), ("--model", "model.path"),
               ("--max-frames", "output.max_frames"), ("--idle-exit", "output.idle_exit"),
               ("--stats-file", "pipeline.stats_file"), ("--record-params", "record.params")),
    build=build_pipeline, finish=finish, starting="waiting for the sender")


def main(argv: list[str] | None = None) -> int:
    """``vsynth-receive`` (see the module docstring)."""
    return run_daemon(RECEIVE, argv)
