"""Device URLs and typed values: what cameras, links, outputs and the configuration share.

Cameras, links and the receiver's outputs are each named by a URL
(``scheme://host:port/path?key=value``) whose scheme picks a backend class from the
device kind's :class:`Registry` and whose query string carries options. Every value --
a URL option or a configuration key -- is declared by a :class:`Spec`: its type, default,
range, choices and unit, so that parsing, refusing bad values and describing them are one
piece of code (a typo or an out-of-range value must not silently change behaviour). Each
caller passes the exception class its layer raises.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from urllib.parse import SplitResult, parse_qs, urlsplit

__all__ = ["split_url", "convert_option", "refuse_unknown", "Spec", "read_options",
           "DeviceURL", "Backend", "Registry", "show"]

_TRUE = ("1", "true", "yes", "on")
_FALSE = ("0", "false", "no", "off")


def split_url(url: str, what: str, schemes: str, error: type[Exception]
              ) -> tuple[SplitResult, dict[str, str]]:
    """``urlsplit(url)`` and its options; ``error`` for a missing scheme or a repeated option.

    ``what`` names the device in messages ("camera", "link"); ``schemes`` lists the
    accepted ones for the no-scheme message.
    """
    u = urlsplit(url)
    if not u.scheme:
        raise error(f"{what} URL {url!r} has no scheme ({schemes})")
    opts = {}
    for k, v in parse_qs(u.query, keep_blank_values=True).items():
        if len(v) != 1:
            raise error(f"{what} URL {url!r}: option {k!r} given {len(v)} times")
        opts[k] = v[0]
    return u, opts


def convert_option(options: dict[str, str], name: str, default, typ, what: str,
                   error: type[Exception]):
    """Option ``name`` converted with ``typ`` (``bool`` takes 1/0, true/false, yes/no,
    on/off), ``default`` when absent; ``error`` naming the option when unparsable."""
    if name not in options:
        return default
    v = options[name]
    try:
        if typ is bool:
            if v.lower() not in _TRUE + _FALSE:
                raise ValueError(v)
            return v.lower() in _TRUE
        return typ(v)
    except ValueError:
        raise error(f"{what} option {name}={v!r} is not a valid {typ.__name__}") from None


def refuse_unknown(options, allowed, label: str, error: type[Exception]) -> None:
    """``error`` naming every option not in ``allowed`` (``label``: e.g. ``udp:// link``)."""
    bad = sorted(set(options) - set(allowed))
    if bad:
        raise error(f"{label}: unknown option(s) {bad}; allowed: {sorted(allowed)}")


def show(value) -> str:
    """A value as messages print it (numbers plainly, text quoted)."""
    if isinstance(value, float):
        return f"{value:g}"
    return repr(value) if isinstance(value, str) else str(value)


@dataclass(frozen=True)
class Spec:
    """One typed value: a URL option or a configuration key (Klipper's ``getint(minval=,
    maxval=)``, as data).

    Attributes
    ----------
    type : type
        ``int``, ``float`` (always finite), ``str``, ``bool``, or ``dict`` (a table of
        integers, whose keys ``choices`` limits).
    default : object
    help : str
        What the value means (its limits are printed from the other fields).
    minval, maxval : float, optional
        Inclusive bounds.
    above, below : float, optional
        Exclusive bounds.
    choices : tuple, optional
        The allowed values (of a table: its keys).
    even : bool
        The value must be even (video sizes).
    unit : str
        Printed after values, e.g. ``"bit/s"``.
    """

    type: type
    default: object = None
    help: str = ""
    minval: float | None = None
    maxval: float | None = None
    above: float | None = None
    below: float | None = None
    choices: tuple | None = None
    even: bool = False
    unit: str = ""

    def with_unit(self, v) -> str:
        """``v`` as messages print it, with the unit."""
        return f"{show(v)} {self.unit}" if self.unit else show(v)

    def limits(self) -> str:
        """The value's limits in words (``"1..8"``, ``"> 0"``, ``"one of a, b"``), or ``""``."""
        lo, hi = self.minval, self.maxval
        parts = []
        if lo is not None and hi is not None:
            parts.append(f"{show(lo)}..{self.with_unit(hi)}")
        elif self.above is not None and hi is not None:
            parts.append(f"in ({show(self.above)}, {self.with_unit(hi)}]")
        elif lo is not None and self.below is not None:
            parts.append(f"in [{show(lo)}, {self.with_unit(self.below)})")
        else:
            parts += [f"{op} {self.with_unit(b)}" for op, b in
                      ((">=", lo), (">", self.above), ("<=", hi), ("<", self.below))
                      if b is not None]
        if self.choices is not None:
            parts.append(f"one of {', '.join(map(str, self.choices))}")
        if self.even:
            parts.append("even")
        return ", ".join(parts)

    def describe(self) -> str:
        """``help; TYPE[, limits], default VALUE`` (for ``--help`` and documentation)."""
        kind = ", ".join(filter(None, [self.type.__name__, self.limits()]))
        default = show(self.default) if self.type is not dict else "{}"
        return f"{self.help}; {kind}, default {default}" if self.help else kind

    def problem(self, value) -> str | None:
        """Why ``value`` (of the right type) is refused, or None."""
        if self.type is dict:
            bad = sorted(set(value) - set(self.choices or value))
            return f"unknown {', '.join(bad)} (known: {', '.join(self.choices)})" \
                if bad else None
        if isinstance(value, float) and not math.isfinite(value):
            return "must be finite"
        out = (self.minval is not None and value < self.minval
               or self.maxval is not None and value > self.maxval
               or self.above is not None and value <= self.above
               or self.below is not None and value >= self.below
               or self.choices is not None and value not in self.choices
               or self.even and value % 2)
        return f"must be {self.limits()}" if out else None


def read_options(options: dict[str, str], specs: dict[str, Spec], scheme: str, what: str,
                 error: type[Exception]) -> dict:
    """Every option of ``specs``, typed: given ones converted and checked, the others
    their defaults; ``error`` naming an unknown, unparsable or out-of-range option of a
    ``scheme`` URL of a ``what`` (``"udp"``, ``"link"``)."""
    label = f"{scheme}:// {what}"
    refuse_unknown(options, specs, label, error)
    out = {}
    for name, spec in specs.items():
        out[name] = v = convert_option(options, name, spec.default, spec.type, what, error)
        why = spec.problem(v) if name in options else None
        if why:
            raise error(f"{label} option {name}={show(v)}: {why}")
    return out


@dataclass(frozen=True)
class DeviceURL:
    """A parsed device URL: ``scheme://netloc/path?options``.

    ``what`` (``"camera"``, ``"link"``, ``"output"``) and ``error`` (the exception class
    of that device kind) word and raise the messages of :meth:`read`.
    """

    url: str
    scheme: str
    netloc: str
    host: str
    port: int | None
    path: str
    options: dict[str, str]
    what: str
    error: type[Exception]

    @property
    def location(self) -> str:
        """``netloc + path``: what a scheme without a host names (``mock://clips``,
        ``file:relative/path``)."""
        return self.netloc + self.path

    def read(self, specs: dict[str, Spec]) -> dict:
        """The options typed and checked against ``specs`` (:func:`read_options`)."""
        return read_options(self.options, specs, self.scheme, self.what, self.error)


class Backend:
    """What a class registered for a URL scheme declares (cameras, links, outputs).

    Attributes
    ----------
    FORM : str
        The URL's shape for messages, e.g. ``"udp://HOST:PORT"``.
    OPTIONS : dict of str to Spec
        The options its URLs take.
    """

    FORM = ""
    OPTIONS: dict[str, Spec] = {}

    @classmethod
    def check(cls, url: DeviceURL, deep: bool = False) -> None:
        """What can be checked about ``url`` without opening the device (its options are
        checked already); ``deep`` (``--check-config``) may look further, e.g. for the
        device node. Raises the device kind's error."""


class Registry:
    """The backends of one device kind: URL scheme -> :class:`Backend` class.

    Parameters
    ----------
    what : str
        The device kind in messages (``"camera"``).
    error : type
        The exception class it raises for a bad URL.
    backends : dict of str to type
    """

    def __init__(self, what: str, error: type[Exception], backends: dict[str, type]) -> None:
        self.what, self.error, self.backends = what, error, dict(backends)

    def forms(self) -> str:
        """Every backend's URL shape, for messages and help."""
        return ", ".join(cls.FORM for cls in self.backends.values())

    def parse(self, url: str) -> DeviceURL:
        """``url`` split (no scheme, a repeated option or a bad port: the kind's error)."""
        u, opts = split_url(url, self.what, self.forms(), self.error)
        try:
            port = u.port
        except ValueError:
            raise self.error(f"{self.what} URL {url!r}: bad port") from None
        return DeviceURL(url, u.scheme.lower(), u.netloc, u.hostname or "", port, u.path,
                         opts, self.what, self.error)

    def backend(self, url: str) -> tuple[type, DeviceURL]:
        """The class for ``url``'s scheme and the parsed URL."""
        u = self.parse(url)
        if u.scheme not in self.backends:
            raise self.error(f"unknown {self.what} scheme {u.scheme!r} in {url!r} "
                             f"({self.forms()})")
        return self.backends[u.scheme], u

    def check(self, url: str, deep: bool = False) -> tuple[type, DeviceURL]:
        """Everything checkable about ``url`` without opening it: a known scheme, its
        options, the backend's own :meth:`Backend.check`."""
        cls, u = self.backend(url)
        u.read(cls.OPTIONS)
        cls.check(u, deep)
        return cls, u
