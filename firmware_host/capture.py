"""``vsynth-capture``: the capture-box daemon (camera -> tracker -> codec -> link).

Reads ``/etc/vsynth/capture.toml`` (or the ``--config`` files; see
:data:`firmware_host.config.CAPTURE_SCHEMA`), notifies systemd (READY after the first
frame is processed, STATUS, WATCHDOG while frames flow), stops cleanly on SIGTERM.
Exit codes: 0 clean stop, 78 bad configuration, 1 other failure.
"""

from __future__ import annotations

import argparse
import logging
import threading

from firmware_host.config import CAPTURE_SCHEMA, ConfigError
from firmware_host.service import (
    check_model_and_link,
    load_face_model,
    run_daemon,
    write_stats,
)

__all__ = ["main", "build_parser", "build_pipeline", "finish"]

log = logging.getLogger("vsynth.capture")

DEFAULT_CONFIG = "/etc/vsynth/capture.toml"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="vsynth-capture",
        description="Track a head-mounted camera into face parameters and send them as "
                    "packets over a serial line or UDP.")
    p.add_argument("-c", "--config", action="append", default=[], metavar="TOML",
                   help=f"configuration file(s), later ones override (default "
                        f"{DEFAULT_CONFIG} if present)")
    p.add_argument("--camera", help="override camera.url")
    p.add_argument("--link", help="override link.url")
    p.add_argument("--key-file", help="override link.key_file")
    p.add_argument("--model", help="override tracker.model")
    p.add_argument("--max-frames", type=int, help="override pipeline.max_frames")
    p.add_argument("--stats-file", help="override pipeline.stats_file")
    p.add_argument("--record-params", help="override record.params")
    p.add_argument("--check-config", action="store_true",
                   help="validate the configuration and exit (0 good, 78 bad)")
    return p


def _overrides(args):
    return ((args.camera, ("camera", "url")), (args.link, ("link", "url")),
            (args.key_file, ("link", "key_file")),
            (args.model, ("tracker", "model")), (args.max_frames, ("pipeline", "max_frames")),
            (args.stats_file, ("pipeline", "stats_file")),
            (args.record_params, ("record", "params")))


def _check(cfg: dict) -> None:
    from firmware_host.camera import parse_camera_url
    from firmware_host.checks import check_capture

    check_capture(cfg)       # first: files are stat'ed before anything opens them

    check_model_and_link(cfg["tracker"]["model"], cfg["link"])
    try:
        u = parse_camera_url(cfg["camera"]["url"])
    except ValueError as e:
        raise ConfigError(f"camera.url: {e}") from None
    if u.scheme not in ("v4l2", "file", "mock"):
        raise ConfigError(f"camera.url: unknown scheme {u.scheme!r} (v4l2, file, mock)")
    from vsynth.codec import MAX_WIRE_BUNDLE

    if not 1 <= cfg["link"]["bundle"] <= MAX_WIRE_BUNDLE:
        raise ConfigError(f"link.bundle must be 1..{MAX_WIRE_BUNDLE}")
    if cfg["pipeline"]["queue"] < 1:
        raise ConfigError("pipeline.queue must be at least 1")
    from vsynth.fit import FITTERS

    if cfg["tracker"]["algorithm"] not in FITTERS:
        raise ConfigError(f"tracker.algorithm: unknown {cfg['tracker']['algorithm']!r} "
                          f"(choose from {', '.join(FITTERS)})")
    from firmware_host.camera.controls import CONTROLS

    bad = sorted(set(cfg["camera"]["controls"]) - set(CONTROLS))
    if bad:
        raise ConfigError(f"camera.controls: unknown control(s) {bad} (known: "
                          f"{', '.join(sorted(CONTROLS))})")


def build_pipeline(cfg: dict, stop: threading.Event, notifier, tracker=None, camera_opener=None,
                   link_opener=None):
    """Assemble the pipeline from a checked configuration (injectable parts for tests)."""
    import cv2

    from firmware_host.linkkeeper import LinkKeeper
    from firmware_host.record import FrameRecorder, StreamRecorder
    from firmware_host.recording import Retention
    from firmware_host.sender import CameraWorker, CapturePipeline, FrameQueue
    from firmware_host.tracking import FaceTracker
    from vsynth.codec import Authenticator, coding_for_model

    cv2.setNumThreads(1)
    c, t, lk, pl, rec = (cfg["camera"], cfg["tracker"], cfg["link"], cfg["pipeline"],
                         cfg["record"])
    model = load_face_model(t["model"])
    from firmware_host.keyfile import link_key

    key = link_key(lk, log)
    if tracker is None:
        try:
            tracker = FaceTracker(model, t["algorithm"], t["detector"] or None,
                                  t["decode_octave"])
        except (OSError, ValueError) as e:
            raise ConfigError(f"tracker: {e}") from None
    coding = coding_for_model(model, lk["bitrate"])
    table = coding.table
    queue = FrameQueue(pl["queue"])
    usb = {"vendor": c["usb_vendor"], "product": c["usb_product"], "serial": c["usb_serial"]}
    camera = CameraWorker(c["url"], queue, stop, c["read_timeout"], c["reopen_interval"],
                          c["stall_reset"], c["controls"], usb, opener=camera_opener)
    link = LinkKeeper(lk["url"], lk["reopen_interval"], opener=link_opener,
                      missing_timeout=lk["missing_timeout"])
    recorder = frames = None
    keep = Retention.from_config(rec)
    if rec["params"]:
        recorder = StreamRecorder(rec["params"], {"role": "sender", "model_id": model.model_id,
                                                  "fps": float(table.fps),
                                                  "table": table.hash}, retention=keep)
    if rec["frames"]:
        frames = FrameRecorder(rec["frames"], table.fps, rec["frames_every"],
                               segment_s=rec["segment_s"], retention=keep)
    return CapturePipeline(tracker, coding, camera, queue, link, notifier, stop,
                           bundle=lk["bundle"], hello_interval=lk["hello_interval"],
                           timestamps=lk["timestamps"],
                           status_interval=pl["status_interval"],
                           auth=Authenticator(key, "sender") if key else None,
                           recorder=recorder, frame_recorder=frames,
                           max_frames=pl["max_frames"],
                           watchdog_while_missing=cfg["service"][
                               "watchdog_while_camera_missing"])


def finish(pipe, cfg: dict) -> tuple[dict, bool]:
    """After :meth:`CapturePipeline.run`: close recordings, drain and close the link,
    write the stats file. Returns ``(summary, ok)``."""
    ok = True
    for r in (pipe.recorder, pipe.frame_recorder):
        if r is not None:
            try:
                log.info("recorded %s", r.close())
            except Exception:
                log.exception("closing a recording failed")
                ok = False
    left = pipe.link.drain(2.0)
    summary = pipe.summary()
    summary["link_unsent_at_exit"] = left
    if pipe.frame_recorder is not None:
        summary["frame_recorder"] = pipe.frame_recorder.stats
    if pipe.recorder is not None:
        summary["params_recorder"] = pipe.recorder.stats
    pipe.link.close()
    write_stats(cfg["pipeline"]["stats_file"], summary)
    log.info("stopped: %d frames processed, %d coded, %d dropped, %d tracking lost, "
             "%.1f ms CPU a frame", summary["processed"], summary["coded"],
             pipe.dropped_total(), summary["tracking_lost"], summary["cpu_ms_per_frame"])
    return summary, ok


def main(argv: list[str] | None = None) -> int:
    return run_daemon(build_parser().parse_args(argv), log, DEFAULT_CONFIG, CAPTURE_SCHEMA,
                      _overrides, _check, build_pipeline, finish,
                      "starting: waiting for the camera")


if __name__ == "__main__":
    raise SystemExit(main())
