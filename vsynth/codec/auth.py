"""Packet authentication: truncated HMAC-SHA256 tags bound to a session, a replay window.

With a pre-shared key every packet travels as ``packet + tag`` where::

    tag = HMAC-SHA256(key, b"vsynth-link-2" + role + context + packet)[:n]

``role`` is ``b"S"`` for packets from the sender and ``b"R"`` for packets from the
receiver (a packet cannot be reflected back to its origin); ``context`` is what the
packet does not carry in full but the receiver knows: the session id and the full
64-bit counter (:func:`vsynth.codec.session.context`), so a packet of an old session, or
one whose counter the receiver reconstructs differently, fails the check.  The tag is
checked (constant time) before the packet is parsed.

Tag lengths (:func:`tag_length`):

* FRAMES carry a **4-byte** tag.  They are most of the traffic (a 16-byte tag at 4
  packets a second would cost 512 bit/s, about 40% of the stream), and a forged FRAMES
  packet buys little.  It is accepted with probability 2**-32 per attempt, and the
  receiver checks at most as many as it can process: about 21000 forged FRAMES a second
  (measured in-process on the 2-core development machine under load; a LAN flood faster
  than that is dropped by the socket unread), so one success in ~57 hours of flooding on
  average; at the ~200 shortest packets/s a 19200-baud line carries, one in ~8 months.
  A success gains no session, no reply address and no key material (a tag never exposes
  the key), and costs at most one bundle of the picture once the genuine stream goes on
  (:class:`~vsynth.codec.depacketiser.Depacketiser`): it cannot start more than
  ``MAX_AHEAD`` (48) frames ahead of the next frame expected, it is taken once, and a
  genuine packet for the frames it claimed makes the decoder wait for the next keyframe
  rather than go on from either.  Measured (``tools/bench/hostile.py``, a forgery made
  with the real key, the worst of where it lands and what it carries: a keyframe of a
  wrong face, frames predicted from the sender's own state, junk): at most 6 genuine
  frames (one bundle of 6, 0.24 s) not shown as sent.
* Control packets (HELLO, STATUS, KEYFRAME_REQUEST, CHALLENGE) carry a **16-byte** tag:
  they start sessions, set the reply address or carry text, and they are rare, so
  full-strength tags cost almost nothing.

:class:`ReplayWindow` rejects any control sequence number seen before or older than the
window; a FRAMES packet is refused when it was taken before (a digest of the last 64) or
starts before the frames decoded from the packet before the last one.  Counters start at
zero in every session: no wall clock is used, so a clock stepped back changes nothing.
"""

from __future__ import annotations

import base64
import binascii
import hashlib
import hmac

from vsynth.errors import CodecError

__all__ = ["AuthError", "Authenticator", "ReplayWindow", "parse_key", "tag_length",
           "MIN_KEY_BYTES", "FRAMES_TAG", "CONTROL_TAG"]

MIN_KEY_BYTES = 16
_DOMAIN = b"vsynth-link-2"
FRAMES_TAG = 4
CONTROL_TAG = 16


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


def tag_length(packet: bytes) -> int:
    """Tag bytes a packet carries: :data:`FRAMES_TAG` for FRAMES, else :data:`CONTROL_TAG`."""
    return FRAMES_TAG if packet and packet[0] & 0x80 else CONTROL_TAG


class Authenticator:
    """Sign outgoing and verify incoming packets with a pre-shared key.

    Parameters
    ----------
    key : bytes
        At least 16 bytes.
    role : {"sender", "receiver"}
        This end's role; packets are verified as coming from the other role.
    """

    def __init__(self, key: bytes, role: str = "sender") -> None:
        if len(key) < MIN_KEY_BYTES:
            raise CodecError(f"link key: {len(key)} bytes, at least {MIN_KEY_BYTES} required")
        if role not in ("sender", "receiver"):
            raise ValueError("role must be 'sender' or 'receiver'")
        self._key = bytes(key)
        self._mine = b"S" if role == "sender" else b"R"
        self._theirs = b"R" if role == "sender" else b"S"

    def _tag(self, role: bytes, context: bytes, packet: bytes) -> bytes:
        return hmac.new(self._key, _DOMAIN + role + context + packet,
                        hashlib.sha256).digest()[:tag_length(packet)]

    def sign(self, packet: bytes, context: bytes = b"") -> bytes:
        """Return ``packet + tag``."""
        packet = bytes(packet)
        return packet + self._tag(self._mine, context, packet)

    def verify(self, data: bytes, context: bytes = b"") -> bytes:
        """Return the packet inside ``data`` or raise :class:`AuthError`."""
        data = bytes(data)
        n = tag_length(data)
        if len(data) <= n:
            raise AuthError(f"packet of {len(data)} bytes is too short to carry a tag")
        body, tag = data[:-n], data[-n:]
        if not hmac.compare_digest(tag, self._tag(self._theirs, context, body)):
            raise AuthError("packet authentication failed (forged, corrupted, replayed "
                            "from another session, or a different key)")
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

    def start_at(self, seq: int) -> None:
        """Accept ``seq`` and refuse it and everything before it from now on."""
        self.highest, self._mask = seq, (1 << self.size) - 1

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
