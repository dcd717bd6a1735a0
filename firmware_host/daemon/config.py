"""TOML configuration of the two daemons: typed settings whose fields are the schema.

A daemon's settings are a dataclass of sections (``[camera]``, ``[link]``, ...), each a
dataclass whose fields are declared with :func:`setting`: a default (its type is the
key's), help, limits (a :class:`~firmware_host.urls.Spec`: ranges, finiteness, choices,
unit) and, for a value that names something (a file, a URL, a path written), the check
that looks at it. One validator serves every key of both daemons:

* :func:`load_settings` reads TOML files in order; an unknown section or key, a renamed
  key (:data:`RENAMED`) or one that is gone (:data:`REMOVED`), a value of the wrong type
  or outside its limits is refused,
  naming the file and the key;
* :func:`override` sets a key from the command line through the same checks;
* :func:`validate` runs each key's check, in the schema's order, and with ``deep``
  (``--check-config``) what the checks look at further: what start waits for instead
  (a serial device) or does anyway (loading the model).

Each refusal is one :class:`ConfigError` line; the services exit with ``EX_CONFIG`` = 78,
so that systemd does not restart them into the same error (``RestartPreventExitStatus``).
"""

from __future__ import annotations

import os
import stat
import tomllib
from collections.abc import Callable
from dataclasses import Field, field, fields, replace
from pathlib import Path

from firmware_host.urls import Spec

__all__ = ["ConfigError", "EX_CONFIG", "MAX_CONFIG_BYTES", "DEFAULT_KEY_FILE", "RENAMED",
           "REMOVED", "Check", "setting", "redefault", "spec_of", "read_config_file",
           "load_settings", "parse_settings", "override", "validate"]

EX_CONFIG = 78
#: Largest configuration file read.
MAX_CONFIG_BYTES = 1 << 20
#: Where the daemons keep (and at first start create) the link key: their StateDirectory.
DEFAULT_KEY_FILE = "/var/lib/vsynth/link.key"
#: Keys that were renamed, old -> new: the old name is refused with the new one named.
RENAMED = {"tracker.model": "model.path"}
#: Keys that are gone, old -> why: refused with the reason.
REMOVED = {"model.background": "the receiver draws faces into the wearer's still, which "
                               "the model file carries (vsynth model still) and the sender "
                               "refreshes"}

#: A key's check: ``check(value, "section.key", settings)`` raises :class:`ConfigError`
#: or returns what ``--check-config`` looks at further (a callable; None: nothing).
Check = Callable[[object, str, object], Callable[[], None] | None]

_ACCEPTS = {str: (str,), float: (int, float), int: (int,), bool: (bool,), dict: (dict,)}


class ConfigError(ValueError):
    """A configuration file is unreadable, has an unknown key or a bad value."""


def setting(default, help: str = "", *, check: Check | None = None, **limits) -> Field:
    """A settings field: ``default`` (its type is the key's type), ``help``, the limits of
    :class:`~firmware_host.urls.Spec` (``minval``, ``maxval``, ``above``, ``below``,
    ``choices``, ``even``, ``unit``) and an optional ``check`` run by :func:`validate`."""
    meta = {"spec": Spec(type(default), default, help, **limits), "check": check}
    if isinstance(default, dict):
        return field(default_factory=lambda: dict(default), metadata=meta)
    return field(default=default, metadata=meta)


def redefault(cls, name: str, default, help: str | None = None) -> Field:
    """Field ``name`` of the section class ``cls`` with another default (and help), for a
    daemon's section that extends a shared one."""
    f = cls.__dataclass_fields__[name]
    spec = f.metadata["spec"]
    spec = replace(spec, default=default, help=spec.help if help is None else help)
    return field(default=default, metadata={**f.metadata, "spec": spec})


def _sections(settings) -> dict[str, object]:
    return {f.name: getattr(settings, f.name) for f in fields(settings)}


def _keys(section) -> dict[str, Field]:
    return {f.name: f for f in fields(section)}


def spec_of(settings, name: str) -> Spec:
    """The :class:`~firmware_host.urls.Spec` of key ``"section.key"``."""
    section, key = name.split(".")
    return _keys(_sections(settings)[section])[key].metadata["spec"]


def _set(settings, section: str, key: str, value, where: str) -> None:
    """Type-check ``value`` and its limits against the schema, then set it."""
    name = f"{section}.{key}"
    spec = spec_of(settings, name)
    typ = spec.type
    if isinstance(value, bool) and typ is not bool or not isinstance(value, _ACCEPTS[typ]):
        raise ConfigError(f"{where}: {name} must be {typ.__name__}, not "
                          f"{type(value).__name__} ({value!r})")
    if typ is dict and not all(isinstance(v, int) and not isinstance(v, bool)
                               for v in value.values()):
        raise ConfigError(f"{where}: {name}: every value must be an integer")
    value = float(value) if typ is float else value
    why = spec.problem(value)
    if why:
        shown = "" if typ is dict else f" = {spec.with_unit(value)}"
        raise ConfigError(f"{where}: {name}{shown}: {why}")
    setattr(getattr(settings, section), key, value)


def parse_settings(data: dict, settings, where: str = "<config>"):
    """Check ``data`` (parsed TOML) against the schema of ``settings`` and set it there."""
    sections = _sections(settings)
    for section, values in data.items():
        if section not in sections:
            raise ConfigError(f"{where}: unknown section [{section}] (allowed: "
                              f"{', '.join(sections)})")
        if not isinstance(values, dict):
            raise ConfigError(f"{where}: {section} must be a table [{section}]")
        keys = _keys(sections[section])
        for key, value in values.items():
            if f"{section}.{key}" in RENAMED:
                new = RENAMED[f"{section}.{key}"]
                raise ConfigError(f"{where}: {section}.{key} is now {new} (set "
                                  f"[{new.split('.')[0]}] {new.split('.')[1]} instead)")
            if f"{section}.{key}" in REMOVED:
                raise ConfigError(f"{where}: {section}.{key} is no more: "
                                  f"{REMOVED[f'{section}.{key}']}")
            if key not in keys:
                raise ConfigError(f"{where}: unknown key {section}.{key} (allowed in "
                                  f"[{section}]: {', '.join(keys)})")
            _set(settings, section, key, value, where)
    return settings


def read_config_file(path: Path) -> str:
    """The text of a configuration file, read without ever blocking: opened non-blocking,
    it must be a regular file (not a FIFO, device or folder) of at most
    :data:`MAX_CONFIG_BYTES` bytes."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such configuration file") from None
    except OSError as e:
        raise ConfigError(f"{path}: cannot read ({e.strerror or e})") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            what = "a FIFO" if stat.S_ISFIFO(st.st_mode) else "not a regular file"
            raise ConfigError(f"{path}: {what} (a configuration file is a regular file)")
        data = os.read(fd, MAX_CONFIG_BYTES + 1)
    except OSError as e:
        raise ConfigError(f"{path}: cannot read ({e.strerror or e})") from None
    finally:
        os.close(fd)
    if len(data) > MAX_CONFIG_BYTES:
        raise ConfigError(f"{path}: more than {MAX_CONFIG_BYTES} bytes")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ConfigError(f"{path}: cannot read ({e})") from None


def load_settings(paths, cls):
    """``cls()`` (the defaults) updated by TOML files in order (later ones override).

    Raises
    ------
    ConfigError
        Naming the file and the key.
    """
    settings = cls()
    for p in map(Path, paths):
        try:
            data = tomllib.loads(read_config_file(p))
        except tomllib.TOMLDecodeError as e:
            raise ConfigError(f"{p}: not valid TOML ({e})") from None
        parse_settings(data, settings, str(p))
    return settings


def override(settings, name: str, value, where: str = "command line") -> None:
    """Set key ``"section.key"`` to ``value`` through the schema's checks."""
    section, key = name.split(".")
    _set(settings, section, key, value, where)


def validate(settings, deep: bool = False) -> None:
    """Run every key's check (:data:`Check`) in the schema's order; with ``deep``, then
    the further looks they returned (so a shallow fault anywhere is named first, as at
    start)."""
    further = []
    for section, values in _sections(settings).items():
        for key, f in _keys(values).items():
            check = f.metadata.get("check")
            if check is not None:
                further.append(check(getattr(values, key), f"{section}.{key}", settings))
    for look in further if deep else ():
        if look is not None:
            look()
