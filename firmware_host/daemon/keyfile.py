"""The link key file: read it safely, create it at first start, refuse to run without one.

Authentication is on by default: ``link.key_file`` defaults to
:data:`DEFAULT_KEY_FILE` (in the services' ``StateDirectory``).  At the first start a
daemon that finds no file there creates one -- 32 random bytes as hex, mode 0600, written
atomically (temporary file + hard link, so two starts cannot both write one) -- and says
so loudly: the same file must then be copied to the other end of the link
(``vsynth-keygen PATH`` makes one by hand).  An empty ``key_file`` is refused unless
``allow_unauthenticated = true`` is set explicitly, and then both daemons log a warning at
every start.

Reading is bounded and never blocks: the file is opened non-blocking and must be a
regular file of at most :data:`MAX_KEY_FILE` bytes, so a FIFO, a device, a huge file, an
unreadable file, text that is not a hex / base64 key or more than one line of key (two
keys pasted into one file) is a :class:`~firmware_host.daemon.config.ConfigError` naming
the file, at ``--check-config`` and at start. So is a key file that its group or others
may read (the chmod to run is named), unless ``allow_insecure_key_mode = true``. A key
file that does not exist yet is an error of ``--check-config`` (the start would create a
key that the other end does not have).
"""

from __future__ import annotations

import argparse
import logging
import os
import stat
import sys
from pathlib import Path

from firmware_host.daemon.config import DEFAULT_KEY_FILE, EX_CONFIG, ConfigError
from vsynth.codec import parse_key
from vsynth.errors import CodecError

__all__ = ["DEFAULT_KEY_FILE", "MAX_KEY_FILE", "read_key_file", "create_key_file",
           "link_key", "main"]

MAX_KEY_FILE = 4096


def read_key_file(path: str | os.PathLike, allow_insecure_mode: bool = False) -> bytes:
    """The key in ``path`` (hex, ``hex:...`` or ``base64:...``, one line); ConfigError
    otherwise, and for a file its group or others may read unless
    ``allow_insecure_mode``."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as e:
        raise ConfigError(f"link.key_file: cannot read {path}: {e.strerror or e}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            what = "a FIFO" if stat.S_ISFIFO(st.st_mode) else "not a regular file"
            raise ConfigError(f"link.key_file {path}: {what} (a key file is a small "
                              "regular file)")
        if st.st_size > MAX_KEY_FILE:
            raise ConfigError(f"link.key_file {path}: {st.st_size} bytes, a key file has "
                              f"at most {MAX_KEY_FILE}")
        data = os.read(fd, MAX_KEY_FILE + 1)
    except OSError as e:
        raise ConfigError(f"link.key_file: cannot read {path}: {e.strerror or e}") from None
    finally:
        os.close(fd)
    if len(data) > MAX_KEY_FILE:
        raise ConfigError(f"link.key_file {path}: more than {MAX_KEY_FILE} bytes")
    key = _parse_key_text(path, data)
    if st.st_mode & 0o077:
        if not allow_insecure_mode:
            raise ConfigError(f"link.key_file {path}: group or others may read it (mode "
                              f"{st.st_mode & 0o777:o}): run chmod 600 {path} (or set "
                              "link.allow_insecure_key_mode = true)")
        logging.getLogger("vsynth").warning(
            "link.key_file %s is readable by group or others (mode %o): chmod 600 it",
            path, st.st_mode & 0o777)
    return key


def _parse_key_text(path, data: bytes) -> bytes:
    """The one key in a key file's bytes; ConfigError naming ``path`` otherwise."""
    try:
        lines = [ln for ln in data.decode("ascii").splitlines() if ln.strip()]
    except UnicodeDecodeError:
        raise ConfigError(f"link.key_file {path}: not text (expected a hex key)") from None
    if len(lines) > 1:
        raise ConfigError(f"link.key_file {path}: {len(lines)} lines: a key file holds one "
                          "key on one line (more than one line of key: two keys pasted "
                          "into one file?)")
    try:
        return parse_key(lines[0] if lines else "")
    except (CodecError, ValueError) as e:
        raise ConfigError(f"link.key_file {path}: {e}") from None


def create_key_file(path: str | os.PathLike) -> bytes:
    """Write a new random 32-byte key to ``path`` (mode 0600); refuses an existing file."""
    p = Path(path)
    key = os.urandom(32)
    tmp = p.with_name(f".{p.name}.{os.getpid()}.tmp")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        try:
            os.write(fd, (key.hex() + "\n").encode())
            os.fsync(fd)
        finally:
            os.close(fd)
        os.link(tmp, p)          # fails if the file appeared meanwhile: never overwrite
    except FileExistsError:
        raise ConfigError(f"link.key_file {p}: already exists (not overwritten)") from None
    except OSError as e:
        raise ConfigError(f"link.key_file: cannot create {p}: {e.strerror or e}") from None
    finally:
        tmp.unlink(missing_ok=True)
    return key


def link_key(path: str, allow_unauthenticated: bool, log: logging.Logger,
             create: bool = True, allow_insecure_mode: bool = False) -> bytes | None:
    """The key of ``link.key_file`` (None: explicitly unauthenticated).

    Parameters
    ----------
    path : str
        ``link.key_file``: empty for no key.
    allow_unauthenticated : bool
        ``link.allow_unauthenticated``: without it an empty ``path`` is refused.
    log : logging.Logger
    create : bool
        Create a missing key file (first start); False (``--check-config``) refuses it:
        the start would make a key the other end does not have.
    allow_insecure_mode : bool
        ``link.allow_insecure_key_mode``: a key file others may read is only a warning.
    """
    if not path:
        if not allow_unauthenticated:
            raise ConfigError("link.key_file is empty: the link would not be authenticated "
                              "(set link.key_file, or allow_unauthenticated = true to run "
                              "without authentication)")
        log.warning("UNAUTHENTICATED LINK: allow_unauthenticated = true and no key file: "
                    "anyone who can reach the link can inject, replay and redirect packets")
        return None
    p = Path(path)
    if allow_unauthenticated:
        log.info("link.allow_unauthenticated is ignored: %s is used", p)
    if not os.path.lexists(p):
        if not p.parent.is_dir() and not (not create and str(p) == DEFAULT_KEY_FILE):
            raise ConfigError(f"link.key_file {p}: no such file, and its folder does not "
                              "exist to create it in")
        if not create:
            raise ConfigError(f"link.key_file {p}: no such file: it will be created at "
                              "first start; copy it to the other end first (vsynth-keygen "
                              f"{p} makes one)")
        key = create_key_file(p)
        log.warning("created a new link key %s (mode 0600): copy this file to the other "
                    "end of the link (same key_file), until then its packets are refused", p)
        return key
    return read_key_file(p, allow_insecure_mode)


def main(argv: list[str] | None = None) -> int:
    """``vsynth-keygen PATH``: write a new link key (mode 0600) for both ends."""
    ap = argparse.ArgumentParser(prog="vsynth-keygen", description=main.__doc__)
    ap.add_argument("path", help=f"key file to create (the daemons' default: "
                                 f"{DEFAULT_KEY_FILE})")
    a = ap.parse_args(argv)
    try:
        create_key_file(a.path)
    except ConfigError as e:
        print(f"vsynth-keygen: error: {e}", file=sys.stderr)
        return EX_CONFIG
    print(f"vsynth-keygen: wrote {a.path}: copy it to both ends of the link", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
