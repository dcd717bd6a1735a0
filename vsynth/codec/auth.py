"""Packet authentication: a truncated HMAC-SHA256 tag and a replay window.

With a pre-shared key every packet travels as ``packet + tag`` where
``tag = HMAC-SHA256(key, b"vsynth-link-1" + role + packet)[:tag_len]`` and ``role`` is
``b"S"`` for packets from the sender, ``b"R"`` for packets from the receiver (so a packet
cannot be reflected back to its origin).  The tag is checked (constant time) before the
packet is parsed.  After parsing, :class:`ReplayWindow` rejects any sequence number seen
before or older than the window.  Senders start their sequence numbers at the wall clock
in microseconds (:func:`initial_seq`), so a restarted sender's packets are newer than
everything it sent before.
"""

from __future__ import annotations

import base64
import binascii
import hashlib
import hmac
import time

from vsynth.errors import CodecError

__all__ = ["AuthError", "Authenticator", "ReplayWindow", "parse_key", "initial_seq",
           "MIN_KEY_BYTES"]

MIN_KEY_BYTES = 16
_DOMAIN = b"vsynth-link-1"


class AuthError(CodecError):
    """A packet whose tag is missing or wrong (forged, modified or wrongly keyed)."""


def parse_key(text: str) -> bytes:
    """Read a key from a config value: ``hex:...``, ``base64:...`` or bare hex.

    At least :data:`MIN_KEY_BYTES` bytes are required.
    """
    s = str(text).strip()
    try:
        if s.startswith("base64:"):
            key = base64.b64decode(s[7:], validate=True)
        else:
            key = bytes.fromhex(s[4:] if s.startswith("hex:") else s)
    except (ValueError, binascii.Error) as e:
        raise CodecError(f"link key: not valid hex or base64 ({e})") from e
    if len(key) < MIN_KEY_BYTES:
        raise CodecError(f"link key: {len(key)} bytes, at least {MIN_KEY_BYTES} required")
    return key


def initial_seq() -> int:
    """A first sequence number newer than any earlier run's: wall-clock microseconds."""
    return time.time_ns() // 1000


class Authenticator:
    """Sign outgoing and verify incoming packets with a pre-shared key.

    Parameters
    ----------
    key : bytes
        At least 16 bytes.
    role : {"sender", "receiver"}
        This end's role; packets are verified as coming from the other role.
    tag_len : int
        Bytes of HMAC-SHA256 kept (8 to 32).
    """

    def __init__(self, key: bytes, role: str = "sender", tag_len: int = 8) -> None:
        if len(key) < MIN_KEY_BYTES:
            raise CodecError(f"link key: {len(key)} bytes, at least {MIN_KEY_BYTES} required")
        if role not in ("sender", "receiver"):
            raise ValueError("role must be 'sender' or 'receiver'")
        if not 8 <= tag_len <= 32:
            raise ValueError("tag_len must be 8..32")
        self._key = bytes(key)
        self.tag_len = tag_len
        self._mine = b"S" if role == "sender" else b"R"
        self._theirs = b"R" if role == "sender" else b"S"

    def _tag(self, role: bytes, packet: bytes) -> bytes:
        return hmac.new(self._key, _DOMAIN + role + packet, hashlib.sha256).digest()[
            :self.tag_len]

    def sign(self, packet: bytes) -> bytes:
        """Return ``packet + tag``."""
        return bytes(packet) + self._tag(self._mine, bytes(packet))

    def verify(self, data: bytes) -> bytes:
        """Return the packet inside ``data`` or raise :class:`AuthError`."""
        data = bytes(data)
        if len(data) <= self.tag_len:
            raise AuthError(f"packet of {len(data)} bytes is too short to carry a tag")
        body, tag = data[:-self.tag_len], data[-self.tag_len:]
        if not hmac.compare_digest(tag, self._tag(self._theirs, body)):
            raise AuthError("packet authentication failed (forged, corrupted, or a "
                            "different key)")
        return body


class ReplayWindow:
    """Accept each sequence number at most once, and none older than ``size`` behind.

    Parameters
    ----------
    size : int
        Window length in packets (1..1024).
    """

    def __init__(self, size: int = 64) -> None:
        if not 1 <= size <= 1024:
            raise ValueError("size must be 1..1024")
        self.size = size
        self.highest: int | None = None
        self._mask = 0  # bit i: highest - i seen

    def check(self, seq: int) -> bool:
        """True if ``seq`` is new (does not record it)."""
        if self.highest is None or seq > self.highest:
            return True
        d = self.highest - seq
        return d < self.size and not (self._mask >> d) & 1

    def accept(self, seq: int) -> bool:
        """Record ``seq`` if new; return whether it was."""
        if not self.check(seq):
            return False
        if self.highest is None:
            self.highest, self._mask = seq, 1
        elif seq > self.highest:
            shift = seq - self.highest
            self._mask = ((self._mask << shift) | 1) if shift < self.size else 1
            self._mask &= (1 << self.size) - 1
            self.highest = seq
        else:
            self._mask |= 1 << (self.highest - seq)
        return True
