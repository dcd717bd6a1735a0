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
    EX_CONFIG,
    EX_FAILURE,
    EX_OK,
    config_from_args,
    install_signals,
    load_face_model,
    read_key,
    setup_logging,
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
    p.add_argument("--model", help="override tracker.model")
    p.add_argument("--max-frames", type=int, help="override pipeline.max_frames")
    p.add_argument("--stats-file", help="override pipeline.stats_file")
    p.add_argument("--record-params", help="override record.params")
    p.add_argument("--check-config", action="store_true",
                   help="validate the configuration and exit (0 good, 78 bad)")
    return p


def _overrides(cfg: dict, args) -> None:
    for value, (section, key) in ((args.camera, ("camera", "url")),
                                  (args.link, ("link", "url")),
                                  (args.model, ("tracker", "model")),
                                  (args.max_frames, ("pipeline", "max_frames")),
                                  (args.stats_file, ("pipeline", "stats_file")),
                                  (args.record_params, ("record", "params"))):
        if value is not None:
            cfg[section][key] = value


def _check(cfg: dict) -> None:
    from pathlib import Path

    model = cfg["tracker"]["model"]
    if model and not Path(model).is_file():
        raise ConfigError(f"model: {model}: no such file")
    read_key(cfg["link"]["key_file"])
    from firmware_host.camera import parse_camera_url
    from firmware_host.link import LinkError, parse_url

    try:
        u = parse_camera_url(cfg["camera"]["url"])
    except ValueError as e:
        raise ConfigError(f"camera.url: {e}") from None
    if u.scheme not in ("v4l2", "file", "mock"):
        raise ConfigError(f"camera.url: unknown scheme {u.scheme!r} (v4l2, file, mock)")
    try:
        lu = parse_url(cfg["link"]["url"])
    except LinkError as e:
        raise ConfigError(f"link.url: {e}") from None
    if lu.scheme not in ("serial", "udp", "file", "loop"):
        raise ConfigError(f"link.url: unknown scheme {lu.scheme!r}")
    if not 1 <= cfg["link"]["bundle"] <= 64:
        raise ConfigError("link.bundle must be 1..64")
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

    from firmware_host.codec_table import table_for_model
    from firmware_host.linkkeeper import LinkKeeper
    from firmware_host.record import FrameRecorder, StreamRecorder
    from firmware_host.sender import CameraWorker, CapturePipeline, FrameQueue
    from firmware_host.tracking import FaceTracker
    from vsynth.codec import Authenticator

    cv2.setNumThreads(1)
    c, t, lk, pl, rec = (cfg["camera"], cfg["tracker"], cfg["link"], cfg["pipeline"],
                         cfg["record"])
    model = load_face_model(t["model"])
    key = read_key(lk["key_file"])
    from firmware_host.link import default_auth

    if key is None and default_auth(lk["url"]):
        log.warning("link %s leaves this host but link.key_file is empty: packets are not "
                    "authenticated", lk["url"])
    if tracker is None:
        try:
            tracker = FaceTracker(model, t["algorithm"], t["detector"] or None, t["scale"])
        except (OSError, ValueError) as e:
            raise ConfigError(f"tracker: {e}") from None
    table = table_for_model(model, lk["bitrate"])
    queue = FrameQueue(pl["queue"])
    usb = {"vendor": c["usb_vendor"], "product": c["usb_product"], "serial": c["usb_serial"]}
    camera = CameraWorker(c["url"], queue, stop, c["read_timeout"], c["reopen_interval"],
                          c["stall_reset"], c["controls"], usb, opener=camera_opener)
    link = LinkKeeper(lk["url"], lk["reopen_interval"], opener=link_opener)
    recorder = frames = None
    if rec["params"]:
        recorder = StreamRecorder(rec["params"], {"role": "sender", "model_id": model.model_id,
                                                  "fps": float(table.fps),
                                                  "table": table.hash})
    if rec["frames"]:
        frames = FrameRecorder(rec["frames"], table.fps, rec["frames_every"])
    return CapturePipeline(tracker, table, camera, queue, link, notifier, stop,
                           bundle=lk["bundle"], hello_interval=lk["hello_interval"],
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
        summary["frame_recorder"] = dict(pipe.frame_recorder.stats)
    pipe.link.close()
    write_stats(cfg["pipeline"]["stats_file"], summary)
    log.info("stopped: %d frames processed, %d coded, %d dropped, %d tracking lost, "
             "%.1f ms CPU a frame", summary["processed"], summary["coded"],
             pipe.dropped_total(), summary["tracking_lost"], summary["cpu_ms_per_frame"])
    return summary, ok


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging("info")
    try:
        cfg = config_from_args(args.config, DEFAULT_CONFIG, CAPTURE_SCHEMA)
        _overrides(cfg, args)
        setup_logging(cfg["service"]["log_level"])
        _check(cfg)
    except ConfigError as e:
        log.error("bad configuration: %s", e)
        return EX_CONFIG
    if args.check_config:
        log.info("configuration is valid")
        return EX_OK
    from firmware_host.notify import Notifier

    stop = threading.Event()
    install_signals(stop)
    notifier = Notifier()
    pipe = None
    code = EX_OK
    try:
        pipe = build_pipeline(cfg, stop, notifier)
        notifier.status("starting: waiting for the camera")
        pipe.run()
    except ConfigError as e:
        log.error("bad configuration: %s", e)
        code = EX_CONFIG
    except ValueError as e:      # e.g. an unknown camera option, found when opening
        log.error("bad configuration: %s", e)
        code = EX_CONFIG
    except Exception:
        log.exception("capture failed")
        code = EX_FAILURE
    finally:
        notifier.stopping()
        if pipe is not None:
            summary, ok = finish(pipe, cfg)
            code = code or (EX_OK if ok else EX_FAILURE)
        notifier.close()
    return code


if __name__ == "__main__":
    raise SystemExit(main())
