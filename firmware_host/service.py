"""What both daemons share: logging, configuration loading, signals, exit codes, stats.

Exit codes: 0 clean stop, 78 (``EX_CONFIG``) bad configuration -- the units set
``RestartPreventExitStatus=78`` so systemd does not restart into the same error --, 69
(``EX_UNAVAILABLE``) a link device missing past ``link.missing_timeout`` (reported in
STATUS and the journal; systemd restarts the service), and 1 for anything else.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import threading
from pathlib import Path

from firmware_host.config import EX_CONFIG, ConfigError, load_config

__all__ = ["EX_OK", "EX_CONFIG", "EX_FAILURE", "EX_UNAVAILABLE", "setup_logging",
           "config_from_args", "install_signals", "write_stats", "load_face_model",
           "apply_overrides", "check_model_and_link", "run_daemon"]

EX_OK, EX_FAILURE = 0, 1
#: A device stayed unavailable past its timeout (sysexits EX_UNAVAILABLE): restartable.
EX_UNAVAILABLE = 69


def setup_logging(level: str = "info") -> None:
    """Log to stderr in vsynth's one format, with times (none of our own under journald)."""
    from vsynth.logs import setup_logging as setup

    try:
        setup(level, timestamps=True)
    except ValueError as e:
        raise ConfigError(f"service.log_level: {e}") from None


def config_from_args(paths, default: str, schema: dict) -> dict:
    """Load ``paths`` (or ``default`` if it exists and none were given)."""
    if not paths:
        paths = [default] if Path(default).is_file() else []
    return load_config(paths, schema)


def install_signals(stop: threading.Event) -> None:
    """SIGTERM and SIGINT set ``stop``; the pipeline then flushes and closes cleanly."""
    def handler(signum, frame):
        logging.getLogger("vsynth").info("signal %s: stopping", signal.Signals(signum).name)
        stop.set()

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)


def write_stats(path: str, stats: dict) -> None:
    """Write the final counters as JSON (atomically)."""
    if not path:
        return
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(json.dumps(stats, indent=1, sort_keys=True, default=str))
    os.replace(tmp, p)


def load_face_model(path: str):
    """The face model (the bundled default speaker when ``path`` is empty)."""
    from vsynth.errors import VsynthError
    from vsynth.model import load_model
    from vsynth.paths import model_path

    try:
        return load_model(model_path(path))
    except (VsynthError, OSError) as e:
        raise ConfigError(f"model: {e}") from None


def apply_overrides(cfg: dict, overrides) -> None:
    """Set ``cfg[section][key] = value`` for each ``(value, (section, key))`` not None."""
    for value, (section, key) in overrides:
        if value is not None:
            cfg[section][key] = value


def check_model_and_link(model: str, link: dict) -> None:
    """The checks both daemons make: the model file exists, the key reads, the link URL."""
    from firmware_host.link import LinkError, parse_url
    from vsynth.errors import VsynthError
    from vsynth.paths import model_path

    try:
        if model and not model_path(model).is_file():
            raise ConfigError(f"model: {model}: no such file")
    except (VsynthError, OSError) as e:  # a speaker folder without a model
        raise ConfigError(f"model: {e}") from None
    from firmware_host.keyfile import link_key

    link_key(link, logging.getLogger("vsynth"), create=False)
    try:
        lu = parse_url(link["url"])
    except LinkError as e:
        raise ConfigError(f"link.url: {e}") from None
    if lu.scheme not in ("serial", "udp", "file", "loop"):
        raise ConfigError(f"link.url: unknown scheme {lu.scheme!r}")


def run_daemon(args, log: logging.Logger, default_config: str, schema: dict, overrides,
               check, build_pipeline, finish, starting_status: str) -> int:
    """A daemon's life: configure (exit 78 on bad config), run the pipeline until it stops
    or SIGTERM, then ``finish`` it; systemd is told STATUS and STOPPING on the way.

    ``overrides(args)`` gives the command-line overrides for :func:`apply_overrides`;
    ``check(cfg)`` raises ConfigError; ``build_pipeline(cfg, stop, notifier)`` and
    ``finish(pipe, cfg) -> (summary, ok)`` are the daemon's own.
    """
    from firmware_host.linkkeeper import LinkUnavailable
    from firmware_host.notify import Notifier

    setup_logging("info")
    try:
        cfg = config_from_args(args.config, default_config, schema)
        apply_overrides(cfg, overrides(args))
        setup_logging(cfg["service"]["log_level"])
        check(cfg)
        if args.check_config:
            from firmware_host.checks import check_deep

            check_deep(cfg)
    except ConfigError as e:
        log.error("bad configuration: %s", e)
        return EX_CONFIG
    if args.check_config:
        log.info("configuration is valid")
        return EX_OK
    stop = threading.Event()
    install_signals(stop)
    notifier = Notifier()
    pipe = None
    code = EX_OK
    try:
        pipe = build_pipeline(cfg, stop, notifier)
        notifier.status(starting_status)
        pipe.run()
    except (ConfigError, ValueError) as e:  # ValueError: e.g. a bad option found on open
        log.error("bad configuration: %s", e)
        code = EX_CONFIG
    except LinkUnavailable as e:           # cannot heal by waiting: say so and fail
        log.error("%s", e)
        notifier.status(f"failed: {e}")
        code = EX_UNAVAILABLE
    except Exception:
        log.exception("%s failed", log.name)
        code = EX_FAILURE
    finally:
        notifier.stopping()
        if pipe is not None:
            _, ok = finish(pipe, cfg)
            code = code or (EX_OK if ok else EX_FAILURE)
        notifier.close()
    return code
