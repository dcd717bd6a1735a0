"""What both daemons share: the command line, configuration, signals, exit codes, stats.

A daemon describes itself in a :class:`Daemon` (its settings class, command-line
overrides, how its pipeline is built and finished); :func:`run_daemon` does the rest.

Exit codes: 0 clean stop, 78 (``EX_CONFIG``) bad configuration -- the units set
``RestartPreventExitStatus=78`` so systemd does not restart into the same error --, 69
(``EX_UNAVAILABLE``) a link device missing past ``link.missing_timeout`` (reported in
STATUS and the journal; systemd restarts the service), and 1 for anything else.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from firmware_host.daemon.config import (
    EX_CONFIG,
    ConfigError,
    load_settings,
    override,
    spec_of,
    validate,
)
from firmware_host.daemon.keyfile import link_key
from firmware_host.daemon.notify import Notifier
from firmware_host.link.keeper import LinkKeeper, LinkUnavailable
from vsynth.codec import Authenticator
from vsynth.errors import VsynthError
from vsynth.logs import setup_logging
from vsynth.model import load_model
from vsynth.model.still import still_of
from vsynth.paths import model_path

__all__ = ["EX_OK", "EX_CONFIG", "EX_FAILURE", "EX_UNAVAILABLE", "Daemon", "run_daemon",
           "build_parser", "install_signals", "write_stats", "load_face_model",
           "keep_link", "link_authenticator", "close_all"]

EX_OK, EX_FAILURE = 0, 1
#: A device stayed unavailable past its timeout (sysexits EX_UNAVAILABLE): restartable.
EX_UNAVAILABLE = 69


@dataclass(frozen=True)
class Daemon:
    """One daemon, as :func:`run_daemon` runs it.

    Attributes
    ----------
    prog : str
        The command (``vsynth-capture``); its logger is ``vsynth.capture``.
    description : str
    default_config : str
        Read when no ``--config`` is given, if it exists.
    settings : type
        The settings dataclass (its fields are the schema).
    overrides : tuple of (str, str)
        Command-line options and the keys they set, e.g. ``("--link", "link.url")``.
    build : callable
        ``build(settings, stop, notifier) -> pipeline`` (a pipeline has ``run()``).
    finish : callable
        ``finish(pipeline, settings) -> (summary, ok)``, after the pipeline stopped.
    starting : str
        The STATUS line while the pipeline starts.
    """

    prog: str
    description: str
    default_config: str
    settings: type
    overrides: tuple[tuple[str, str], ...]
    build: Callable
    finish: Callable
    starting: str

    @property
    def log(self) -> logging.Logger:
        return logging.getLogger(self.prog.replace("-", "."))


def build_parser(daemon: Daemon) -> argparse.ArgumentParser:
    """``-c/--config``, the overrides (their help from the schema), ``--check-config``."""
    p = argparse.ArgumentParser(prog=daemon.prog, description=daemon.description)
    p.add_argument("-c", "--config", action="append", default=[], metavar="TOML",
                   help=f"configuration file(s), later ones override (default "
                        f"{daemon.default_config} if present)")
    defaults = daemon.settings()
    for option, name in daemon.overrides:
        spec = spec_of(defaults, name)
        p.add_argument(option, dest=name, type=spec.type, metavar=name.split(".")[1].upper(),
                       help=f"override {name}: {spec.describe()}".replace("%", "%%"))
    p.add_argument("--check-config", action="store_true",
                   help="validate the configuration and exit (0 good, 78 bad)")
    return p


def _configure(daemon: Daemon, args):
    """The settings of ``args`` (config files, then overrides), validated."""
    paths = args.config or ([daemon.default_config] if Path(daemon.default_config).is_file()
                            else [])
    settings = load_settings(paths, daemon.settings)
    for _, name in daemon.overrides:
        value = getattr(args, name)
        if value is not None:
            override(settings, name, value)
    setup_logging(settings.service.log_level, timestamps=True)
    validate(settings, deep=args.check_config)
    return settings


def run_daemon(daemon: Daemon, argv: list[str] | None = None) -> int:
    """A daemon's life: configure (exit 78 on bad configuration), run the pipeline until it
    stops or SIGTERM, then finish it; systemd is told STATUS and STOPPING on the way."""
    args = build_parser(daemon).parse_args(argv)
    log = daemon.log
    setup_logging("info", timestamps=True)
    try:
        settings = _configure(daemon, args)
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
        pipe = daemon.build(settings, stop, notifier)
        notifier.status(daemon.starting)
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
            _, ok = daemon.finish(pipe, settings)
            code = code or (EX_OK if ok else EX_FAILURE)
        notifier.close()
    return code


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
    """The face model (the bundled default speaker when ``path`` is empty); the still it
    carries (the receiver's picture) must decode."""
    try:
        model = load_model(model_path(path))
        still_of(model)
    except (VsynthError, OSError) as e:
        raise ConfigError(f"model: {e}") from None
    return model


def keep_link(link, opener=None, authenticated: bool = True) -> LinkKeeper:
    """The :class:`LinkKeeper` of a daemon's ``[link]`` settings (``opener`` for tests);
    a serial line of authenticated packets frames them without a CRC (their tags check
    them; both ends decide alike, by whether they have a key)."""
    return LinkKeeper(link.url, link.reopen_interval, opener=opener,
                      missing_timeout=link.missing_timeout, crc=not authenticated)


def link_authenticator(link, role: str, log: logging.Logger) -> Authenticator | None:
    """The packets' authenticator for ``role`` (``"sender"``, ``"receiver"``) from the
    link key (created at first start), or None when explicitly unauthenticated."""
    key = link_key(link.key_file, link.allow_unauthenticated, log,
                   allow_insecure_mode=link.allow_insecure_key_mode)
    return Authenticator(key, role) if key else None


def close_all(closers, log: logging.Logger) -> bool:
    """Call each ``close()`` (outputs, recordings), logging the file each wrote; a failure
    is logged and the others are still closed. True if all closed cleanly."""
    ok = True
    for close in closers:
        try:
            path = close()
        except Exception:
            log.exception("closing %s failed", getattr(close, "__self__", close))
            ok = False
            continue
        if path is not None:
            log.info("wrote %s", path)
    return ok
