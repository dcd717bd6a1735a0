"""Everything about a configuration that can be checked without running the pipeline.

Both daemons call :func:`check_capture` / :func:`check_receive` at ``--check-config`` and
at start; each failure is one :class:`ConfigError` line (exit 78). Checked: link URLs and
their options (known, typed, in range; a UDP port to listen on is free), camera options,
the model and key files (regular files, bounded size, valid), every path the service
writes (output, recordings, stats: the folder exists or can be made, and is writable),
the bit rate. :func:`check_deep` (``--check-config`` only) also loads the model and wants the serial
device present: at start the model is loaded by the pipeline (a bad one is exit 78 too)
and a missing device is waited for instead (``link.missing_timeout``), since a USB
adapter may appear after the service.
"""

from __future__ import annotations

import logging
import os
import socket
import stat
import tempfile
from pathlib import Path

from firmware_host.config import ConfigError

log = logging.getLogger("vsynth.checks")

__all__ = ["check_capture", "check_receive", "check_deep", "check_link",
           "check_camera", "check_writable", "check_regular_file", "check_bitrate",
           "MAX_MODEL_BYTES"]

#: Largest model file read (a model with a detail bank is tens of MB).
MAX_MODEL_BYTES = 1 << 30
_CAMERA_NUMBERS = {"width": int, "height": int, "fps": float, "n": int, "buffers": int,
                   "timeout": float, "quality": int, "scale": float}


def check_regular_file(path: str, what: str, max_bytes: int) -> Path:
    """``path`` is a readable regular file (not a FIFO, device or folder) of at most
    ``max_bytes`` bytes; a missing file is refused."""
    p = Path(path)
    try:
        st = p.stat()
    except OSError as e:
        raise ConfigError(f"{what}: {path}: {e.strerror or e}") from None
    if not stat.S_ISREG(st.st_mode):
        raise ConfigError(f"{what}: {path} is not a regular file")
    if st.st_size > max_bytes:
        raise ConfigError(f"{what}: {path} is {st.st_size} bytes (at most {max_bytes})")
    if not os.access(p, os.R_OK):
        raise ConfigError(f"{what}: {path} is not readable")
    return p


def _existing_ancestor(path: Path) -> Path:
    """The nearest of ``path``'s parents that exists (where a file would be made)."""
    d = path.parent
    while not d.exists():
        d = d.parent
    return d


def check_writable(path: str, what: str) -> None:
    """A file can be created at ``path``: its folder exists (or the nearest existing
    ancestor is a folder where it can be made) and a probe file can be written there."""
    if not path:
        return
    p = Path(path)
    if p.is_dir():
        raise ConfigError(f"{what}: {path} is a folder, not a file")
    d = _existing_ancestor(p)
    if not d.is_dir():
        raise ConfigError(f"{what}: cannot create {path}: {d} is not a folder")
    if not os.access(d, os.W_OK | os.X_OK):
        raise ConfigError(f"{what}: cannot create {path}: {d} is not writable")
    try:                    # the real test (read-only file systems, root squash, ...)
        fd, probe = tempfile.mkstemp(prefix=".vsynth-check.", dir=d)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise ConfigError(f"{what}: cannot create {path}: {e.strerror or e}") from None


def check_bitrate(value: float, what: str = "link.bitrate") -> None:
    if not 50.0 <= value <= 1e6:
        raise ConfigError(f"{what} = {value:g} bit/s: must be in [50, 1e6]")


def check_link(url: str, deep: bool = False) -> None:
    """The link URL and its options, as far as they can be checked without the device.

    UDP links are opened and closed again (typed options, the host resolved, a port to
    listen on bound: a port in use is refused); serial options are parsed and checked.
    A host name that does not resolve is refused only when ``deep`` (``--check-config``):
    at start (at boot) the name service may not be up yet, so the link keeper waits.
    """
    from firmware_host.link import LinkError, parse_url

    try:
        u = parse_url(url)
        if u.scheme == "udp":
            from firmware_host.link.udp import UdpLink

            if not u.host and not url.startswith("udp://@") and not u.option(
                    "listen", False, bool):
                raise LinkError(f"{url!r} has no host: udp://HOST:PORT sends, "
                                f"udp://@:{u.port or 'PORT'} listens")
            UdpLink(u, url).close()
        elif u.scheme == "serial":
            from firmware_host.link.serial_link import serial_settings

            serial_settings(u)
        elif u.scheme not in ("file", "loop"):
            raise LinkError(f"unknown scheme {u.scheme!r} (serial://, udp://, file://, "
                            "loop://)")
    except LinkError as e:
        if not deep and isinstance(e.__cause__, socket.gaierror):
            return
        raise ConfigError(f"link.url: {e}") from None


def check_deep(cfg: dict) -> None:
    """What ``--check-config`` checks beyond :func:`check_capture` / :func:`check_receive`
    (at start the model is loaded anyway, and a missing device is waited for): the model
    loads, the serial device exists."""
    from firmware_host.link import parse_url

    check_link(cfg["link"]["url"], deep=True)
    u = parse_url(cfg["link"]["url"])
    if u.scheme == "serial":
        try:
            mode = os.stat(u.path).st_mode
        except OSError as e:
            raise ConfigError(f"link.url: serial device {u.path}: {e.strerror or e}") from None
        if not stat.S_ISCHR(mode):
            raise ConfigError(f"link.url: {u.path} is not a character device")
    check_model(cfg["tracker"]["model"] if "tracker" in cfg else cfg["model"]["path"],
                load=True)


def check_camera(url: str) -> None:
    """Camera URL options: known to the scheme, numbers that parse and are positive."""
    from firmware_host.camera import parse_camera_url

    try:
        u = parse_camera_url(url)
        if u.scheme == "v4l2":
            from firmware_host.camera.v4l2 import _OPTIONS
        elif u.scheme == "file":
            from firmware_host.camera.filecam import _OPTIONS
        elif u.scheme == "mock":
            from firmware_host.camera.mock import _OPTIONS
        else:
            raise ValueError(f"unknown scheme {u.scheme!r} (v4l2, file, mock)")
        u.check(_OPTIONS)
        for name, typ in _CAMERA_NUMBERS.items():
            if name in _OPTIONS and u.get(name, 1, typ) <= 0:
                raise ValueError(f"camera option {name} must be positive")
        if u.scheme == "file":
            check_regular_file(u.path, "camera.url", 1 << 40)
    except ValueError as e:
        raise ConfigError(f"camera.url: {e}") from None


def check_model(path: str, what: str = "model", load: bool = False) -> None:
    """The model file is a regular, bounded file (a speaker folder's model when ``path``
    names a folder; the bundled one when empty); with ``load``, a valid face model."""
    from firmware_host.service import load_face_model
    from vsynth.errors import VsynthError
    from vsynth.paths import model_path

    try:
        p = model_path(path)
    except (VsynthError, OSError) as e:
        raise ConfigError(f"{what}: {e}") from None
    check_regular_file(str(p), what, MAX_MODEL_BYTES)
    if load:
        load_face_model(str(p))


def _check_common(cfg: dict, model: str, outputs: dict) -> None:
    check_link(cfg["link"]["url"])         # the key file: keyfile.link_key, never blocks
    check_bitrate(cfg["link"]["bitrate"])
    check_model(model)
    rec = cfg["record"]
    for key in ("segment_s", "keep_days", "keep_mb", "keep_free_mb"):
        if rec[key] < 0:
            raise ConfigError(f"record.{key} must not be negative")
    for what, path in outputs.items():
        check_writable(path, what)
        if path and what != "pipeline.stats_file":
            warn_low_disk(path, what, rec["keep_free_mb"])


def warn_low_disk(path: str, what: str, keep_free_mb: float) -> None:
    """Warn when a recording's disk already has less free space than ``keep_free_mb``:
    the service will run, deleting its oldest recordings to keep that much free."""
    from firmware_host.recording import free_mb

    d = _existing_ancestor(Path(path))
    free = free_mb(d)
    if keep_free_mb > 0 and free < keep_free_mb:
        log.warning("%s: %s has %.0f MB free, under record.keep_free_mb = %g: the oldest "
                    "recordings will be deleted to keep that much free", what, d, free,
                    keep_free_mb)


def check_capture(cfg: dict) -> None:
    """Everything checkable about a ``vsynth-capture`` configuration."""
    check_camera(cfg["camera"]["url"])
    if cfg["record"]["frames_every"] < 1:
        raise ConfigError("record.frames_every must be at least 1")
    _check_common(cfg, cfg["tracker"]["model"], {
        "pipeline.stats_file": cfg["pipeline"]["stats_file"],
        "record.params": cfg["record"]["params"], "record.frames": cfg["record"]["frames"]})


def check_receive(cfg: dict) -> None:
    """Everything checkable about a ``vsynth-receive`` configuration."""
    url = cfg["output"]["url"]
    outputs = {"pipeline.stats_file": cfg["pipeline"]["stats_file"],
               "record.params": cfg["record"]["params"]}
    scheme, _, rest = url.partition(":")
    if scheme == "file":
        outputs["output.url"] = rest[2:] if rest.startswith("//") else rest
    elif scheme == "http":
        from firmware_host.liveview import parse_http_url

        try:
            parse_http_url(url)
        except ValueError as e:
            raise ConfigError(f"output.url: {e}") from None
    elif scheme == "v4l2":
        from firmware_host.v4l2out import check_v4l2_url

        try:
            check_v4l2_url(url)
        except ValueError as e:
            raise ConfigError(f"output.url: {e}") from None
    if cfg["model"]["background"]:
        check_regular_file(cfg["model"]["background"], "model.background", 1 << 28)
    _check_common(cfg, cfg["model"]["path"], outputs)
