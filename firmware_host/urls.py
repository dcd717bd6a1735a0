"""Device URLs (``scheme://host:port/path?key=value``) for cameras and links.

Cameras and links are both named by a URL whose query string carries options; this module
holds the parsing they share: one value per option, typed conversion with an error that
names the option, and refusal of unknown options (a typo must not silently change
behaviour). Each caller passes the exception class its layer raises.
"""

from __future__ import annotations

from urllib.parse import SplitResult, parse_qs, urlsplit

__all__ = ["split_url", "convert_option", "refuse_unknown"]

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


def refuse_unknown(options: dict[str, str], allowed: set[str], label: str,
                   error: type[Exception]) -> None:
    """``error`` naming every option not in ``allowed`` (``label``: e.g. ``udp:// link``)."""
    bad = sorted(set(options) - allowed)
    if bad:
        raise error(f"{label}: unknown option(s) {bad}; allowed: {sorted(allowed)}")
