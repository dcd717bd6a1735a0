"""The checks of settings that name something: files read, paths written, device URLs.

Each is a :data:`~firmware_host.daemon.config.Check` that a setting declares, run by
:func:`~firmware_host.daemon.config.validate` at ``--check-config`` and at start; each
failure is one :class:`ConfigError` line (exit 78). Checked: device URLs and their
options (known, typed, in range; a UDP port to listen on is free), the model and key
files (regular files, bounded size, valid), every path the service writes (the folder
exists or can be made, and is writable). What a check returns ``--check-config`` also
looks at: the model is loaded, a host name must resolve and a serial device must be
present; at start the model is loaded by the pipeline (a bad one is exit 78 too) and a
missing device is waited for instead (``link.missing_timeout``), since a USB adapter or
the name service may come up after the service.
"""

from __future__ import annotations

import logging
import os
import shutil
import stat
import tempfile
from collections.abc import Callable
from pathlib import Path

from firmware_host.camera import CAMERAS
from firmware_host.daemon.config import DEFAULT_KEY_FILE, ConfigError
from firmware_host.daemon.keyfile import link_key
from firmware_host.daemon.service import load_face_model
from firmware_host.link import LINKS
from firmware_host.urls import DeviceURL, Registry
from vsynth.errors import VsynthError
from vsynth.paths import model_path

log = logging.getLogger("vsynth.checks")

__all__ = ["check_regular_file", "check_writable", "check_model", "check_input_file",
           "check_output_file", "check_recording", "check_key_file", "check_link_url",
           "check_camera_url", "check_device_url", "MAX_MODEL_BYTES", "MAX_INPUT_BYTES"]

#: Largest model file read (a model with a detail bank is tens of MB).
MAX_MODEL_BYTES = 1 << 30
#: Largest other file read at start (a detector).
MAX_INPUT_BYTES = 1 << 28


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


def check_model(path: str, what: str, settings=None) -> Callable[[], None]:
    """The model file is a regular, bounded file (a speaker folder's model when ``path``
    names a folder; the bundled one when empty); further, a valid face model."""
    try:
        p = model_path(path)
    except (VsynthError, OSError) as e:  # a speaker folder without a model
        raise ConfigError(f"{what}: {e}") from None
    check_regular_file(str(p), what, MAX_MODEL_BYTES)
    return lambda: load_face_model(str(p))


def check_input_file(path: str, what: str, settings=None) -> None:
    """A file read at start, when set: regular and bounded."""
    if path:
        check_regular_file(path, what, MAX_INPUT_BYTES)


def check_output_file(path: str, what: str, settings=None) -> None:
    """A file written (e.g. the stats file), when set: it can be created."""
    check_writable(path, what)


def check_recording(path: str, what: str, settings) -> None:
    """A recording's base, when set: its files can be created; a disk that already has
    less free space than ``record.keep_free_mb`` is a warning (the service will run,
    deleting its oldest recordings to keep that much free)."""
    if not path:
        return
    check_writable(path, what)
    keep = settings.record.keep_free_mb
    d = _existing_ancestor(Path(path))
    free = shutil.disk_usage(d).free / 1e6
    if keep > 0 and free < keep:
        log.warning("%s: %s has %.0f MB free, under record.keep_free_mb = %g: the oldest "
                    "recordings will be deleted to keep that much free", what, d, free, keep)


def check_key_file(path: str, what: str, settings) -> Callable[[], None] | None:
    """The link key reads (a regular file of one key that only its owner may read, unless
    ``allow_insecure_key_mode``), or the link is explicitly unauthenticated
    (:func:`~firmware_host.daemon.keyfile.link_key`; never blocks). A key file that does
    not exist yet is made at the first start, so only ``--check-config`` refuses it (the
    other end would not have the key)."""
    lk = settings.link

    def look() -> None:
        link_key(path, lk.allow_unauthenticated, logging.getLogger("vsynth"), create=False,
                 allow_insecure_mode=lk.allow_insecure_key_mode)

    if path and not os.path.lexists(path):
        if not Path(path).parent.is_dir() and path != DEFAULT_KEY_FILE:
            look()                  # refused now: no folder to create it in
        return look
    look()
    return None


def check_device_url(registry: Registry, url: str, what: str, deep: bool = False
                     ) -> tuple[type, DeviceURL]:
    """:meth:`Registry.check <firmware_host.urls.Registry.check>` (``deep``: looking
    further) with its error as one :class:`ConfigError` line; the backend class and the
    parsed URL."""
    try:
        return registry.check(url, deep)
    except registry.error as e:
        raise ConfigError(f"{what}: {e}") from None


def check_link_url(url: str, what: str, settings=None) -> Callable[[], object]:
    """The link URL (:data:`firmware_host.link.LINKS`); further, its host resolves and
    its serial device is there."""
    check_device_url(LINKS, url, what)
    return lambda: check_device_url(LINKS, url, what, deep=True)


def check_camera_url(url: str, what: str, settings=None) -> None:
    """The camera URL (:data:`firmware_host.camera.CAMERAS`)."""
    check_device_url(CAMERAS, url, what)
