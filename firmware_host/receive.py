"""``vsynth-receive``: the receiver daemon (link -> decoder -> concealment -> render -> output).

Reads ``/etc/vsynth/receive.toml`` (or ``--config``; see
:data:`firmware_host.config.RECEIVE_SCHEMA`), notifies systemd (READY once rendering,
STATUS, WATCHDOG every rendered tick), stops cleanly on SIGTERM (the output video and the
parameter recording are finished). Exit codes: 0, 78 bad configuration, 1 other.
"""

from __future__ import annotations

import argparse
import logging
import threading
from pathlib import Path

from firmware_host.config import RECEIVE_SCHEMA, ConfigError
from firmware_host.service import (
    check_model_and_link,
    load_face_model,
    run_daemon,
    write_stats,
)

__all__ = ["main", "build_parser", "build_pipeline", "finish"]

log = logging.getLogger("vsynth.receive")

DEFAULT_CONFIG = "/etc/vsynth/receive.toml"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="vsynth-receive",
        description="Receive face-parameter packets, conceal losses and render the face.")
    p.add_argument("-c", "--config", action="append", default=[], metavar="TOML",
                   help=f"configuration file(s) (default {DEFAULT_CONFIG} if present)")
    p.add_argument("--link", help="override link.url")
    p.add_argument("--key-file", help="override link.key_file")
    p.add_argument("--output", help="override output.url (file:PATH.mp4, stdout:, "
                                    "http://HOST:PORT/, v4l2:///dev/videoN, null:)")
    p.add_argument("--model", help="override model.path")
    p.add_argument("--max-frames", type=int, help="override output.max_frames")
    p.add_argument("--idle-exit", type=float, help="override output.idle_exit")
    p.add_argument("--stats-file", help="override pipeline.stats_file")
    p.add_argument("--record-params", help="override record.params")
    p.add_argument("--check-config", action="store_true",
                   help="validate the configuration and exit (0 good, 78 bad)")
    return p


def _overrides(args):
    return ((args.link, ("link", "url")),
            (args.key_file, ("link", "key_file")), (args.output, ("output", "url")),
            (args.model, ("model", "path")), (args.max_frames, ("output", "max_frames")),
            (args.idle_exit, ("output", "idle_exit")),
            (args.stats_file, ("pipeline", "stats_file")),
            (args.record_params, ("record", "params")))


def _check(cfg: dict) -> None:
    from firmware_host.checks import check_receive

    check_receive(cfg)       # first: files are stat'ed before anything opens them
    check_model_and_link(cfg["model"]["path"], cfg["link"])
    if cfg["link"]["sessions_file"]:
        from firmware_host.sessions import SessionFile

        SessionFile(cfg["link"]["sessions_file"])    # readable and a session record
    scheme = cfg["output"]["url"].partition(":")[0]
    if scheme not in ("file", "stdout", "null", "http", "v4l2"):
        raise ConfigError(f"output.url: unknown output {cfg['output']['url']!r} "
                          "(file:PATH.mp4, stdout:, http://HOST:PORT/, v4l2:///dev/videoN, "
                          "null:)")
    if scheme == "file":
        from vsynth.video import CONTAINERS

        suffix = Path(cfg["output"]["url"].partition(":")[2]).suffix.lower()
        if suffix not in CONTAINERS:
            what = suffix or "a file without extension"
            raise ConfigError(f"output.url: cannot write {what} (video formats: "
                              f"{', '.join(CONTAINERS)})")
    o = cfg["output"]
    if o["width"] < 16 or o["height"] < 16 or o["width"] % 2 or o["height"] % 2:
        raise ConfigError("output.width and output.height must be even and at least 16")
    if not 0 < o["fps"] <= 120:
        raise ConfigError("output.fps must be in (0, 120]")
    if cfg["playout"]["depth"] < 1:
        raise ConfigError("playout.depth must be at least 1")


def build_pipeline(cfg: dict, stop: threading.Event, notifier, output=None, link_opener=None):
    """Assemble the receiver from a checked configuration."""
    import cv2

    from firmware_host.linkkeeper import LinkKeeper
    from firmware_host.outputs import open_output
    from firmware_host.receiver import ReceivePipeline
    from firmware_host.record import StreamRecorder
    from firmware_host.recording import Retention
    from vsynth.codec import Authenticator, coding_for_model
    from vsynth.render import Renderer

    cv2.setNumThreads(1)
    lk, o, m = cfg["link"], cfg["output"], cfg["model"]
    model = load_face_model(m["path"])
    from firmware_host.keyfile import link_key

    key = link_key(lk, log)
    bg = None
    if m["background"]:
        bg = cv2.imread(m["background"], cv2.IMREAD_COLOR)
        if bg is None:
            raise ConfigError(f"model.background: cannot read image {m['background']}")
    coding = coding_for_model(model, lk["bitrate"], o["fps"])
    table = coding.table
    renderer = Renderer(model, (o["height"], o["width"]), bg)
    link = LinkKeeper(lk["url"], lk["reopen_interval"], opener=link_opener,
                      missing_timeout=lk["missing_timeout"])
    recorder = None
    rec = cfg["record"]
    keep = Retention.from_config(rec)
    if rec["params"]:
        recorder = StreamRecorder(rec["params"],
                                  {"role": "receiver", "model_id": model.model_id,
                                   "fps": float(table.fps), "table": table.hash},
                                  retention=keep)
    out = output if output is not None else open_output(
        o["url"], o["fps"], (o["height"], o["width"]), rec["segment_s"], keep)
    sessions = None
    if lk["sessions_file"]:
        from firmware_host.sessions import SessionFile

        sessions = SessionFile(lk["sessions_file"])
    pipe = ReceivePipeline(coding, renderer, link, out, notifier, stop,
                           playout=dict(cfg["playout"]),
                           auth=Authenticator(key, "receiver") if key else None,
                           sessions=sessions,
                           recorder=recorder, fps=o["fps"], overlay=o["overlay"],
                           max_frames=o["max_frames"], idle_exit=o["idle_exit"])
    if hasattr(out, "attach"):          # the live view shows the pipeline's state
        out.attach(pipe)
    return pipe


def finish(pipe, cfg: dict) -> tuple[dict, bool]:
    """After :meth:`ReceivePipeline.run`: finish the output and the recording, close the
    link, write the stats file. Returns ``(summary, ok)``."""
    ok = True
    closers = [pipe.output.close] + ([pipe.recorder.close] if pipe.recorder else [])
    for closer in closers:
        try:
            path = closer()
            if path is not None:
                log.info("wrote %s", path)
        except Exception:
            log.exception("closing an output failed")
            ok = False
    summary = pipe.summary()
    summary["output_frames"] = pipe.output.n_frames
    if pipe.recorder is not None:
        summary["params_recorder"] = pipe.recorder.stats
    if hasattr(pipe.output, "pause"):
        summary["output_recording"] = pipe.output.pause.stats()
    pipe.link.close()
    write_stats(cfg["pipeline"]["stats_file"], summary)
    log.info("stopped: %d ticks, %d frames received, %d lost, %d concealed, latency p50 "
             "%s ms", summary["ticks"], summary["frames_received"], summary["lost_frames"],
             summary["concealed"], summary.get("latency_ms_p50"))
    return summary, ok


def main(argv: list[str] | None = None) -> int:
    return run_daemon(build_parser().parse_args(argv), log, DEFAULT_CONFIG, RECEIVE_SCHEMA,
                      _overrides, _check, build_pipeline, finish, "waiting for the sender")


if __name__ == "__main__":
    raise SystemExit(main())
