"""The packet format (version 3): a compact binary header, msgpack control payloads.

Every byte of a FRAMES packet is overhead on a ~1.2 kbit/s stream, so FRAMES carry a
two-byte header; the rare control packets keep a versioned header and a msgpack payload.

FRAMES (frames flow: the only packets while the stream runs)::

    byte 0   1 K T 0 B n n n      bit 7 = 1: FRAMES; K: the first frame is a keyframe
                                  (keyframes only start bundles); T: a 16-bit timestamp
                                  follows; bit 4 = 0 (a version-1 msgpack packet,
                                  0x95, has it set and is recognised); B: a back-reference
                                  follows; nnn = frame count - 1 (1..8 frames)
    byte 1   first frame index modulo 256 (the receiver reconstructs the full index as
             the one nearest the index it expects; the tag covers the full index)
    [2 bytes timestamp_ms modulo 2**16, big-endian]   when T
    [varint back]                                     when B
    range-coded frames

Control packets (HELLO, KEYFRAME_REQUEST, STATUS, CHALLENGE, STILL, STILL_ACK)::

    byte 0   0 v v v k k k k      vvv = :data:`PACKET_VERSION`, kkkk = :class:`Kind`
    [8 bytes session id]          HELLO only (read before the tag is checked)
    varint   control sequence number (per session, from 0)
    msgpack  payload, per kind (declared in :data:`SCHEMA`)

Payloads:

* HELLO ``[codec, model, table: bin(8), fps, n, nonce: bin(8), next, bundle]`` (an array,
  keys cost bytes) -- codec version, model id, codec table hash, frame rate, parameter
  count, the receiver's challenge being answered (zeros: none yet), the next frame index
  and the frames a FRAMES packet carries (the receiver sizes its jitter buffer from it).
* KEYFRAME_REQUEST ``{"last": int, "why": str}`` -- last frame decoded (-1: none).
* STATUS ``{"code": str, "text": str}`` -- one of :data:`STATUS_CODES` and a message; the
  text is sanitised on reading (:func:`sanitise`: control characters escaped).
* CHALLENGE ``{"nonce": bin(8), "session": u64}`` -- a receiver's random challenge; the
  sender's next HELLO echoes it, which proves that HELLO is fresh.  Its sequence number is
  the control sequence number of the sender's HELLO it answers and ``session`` that
  HELLO's session (both in the tag's context), so a sender takes only a challenge to its
  latest HELLO; ``session`` 0 (sequence number 0) asks a sender whose session the
  receiver does not know for a HELLO, and nothing else (:mod:`vsynth.codec.session`).
* STILL ``[id, total, offset, data: bin]`` -- bytes ``offset .. offset + len(data)`` of a
  fresh still of the wearer, ``total`` bytes in all, sent a little at a time beside the
  frames (:mod:`vsynth.codec.still`).
* STILL_ACK ``{"id": int}`` -- the receiver has the whole still ``id`` (receiver -> sender).

Varints are LEB128 (7 bits a byte).  :func:`unpack_packet` is bounded (every msgpack limit
is set from the packet size) and validates every field; it raises
:class:`~vsynth.errors.CodecError` on anything else.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import Any

import msgpack

from vsynth.errors import CodecError

__all__ = ["PACKET_VERSION", "MAX_PACKET", "MAX_WIRE_BUNDLE", "STATUS_CODES", "SCHEMA",
           "NO_NONCE", "Kind", "Packet", "Hello", "Frames", "KeyframeRequest", "Status",
           "Challenge", "StillChunk", "StillAck", "MAX_STILL_BYTES", "STILL_CHUNK",
           "PacketVersionError", "pack_packet", "unpack_packet", "peek",
           "nearest_index", "sanitise", "is_frames"]

#: 3: HELLO carries the bundle size; STILL and STILL_ACK packets; a CHALLENGE names the
#: session and HELLO it answers.
PACKET_VERSION = 3
MAX_PACKET = 1024          # bytes of one packet (header + payload + tag)
MAX_WIRE_BUNDLE = 8        # frames a FRAMES packet carries at most (3 bits)
MAX_STILL_BYTES = 1 << 16  # a fresh still, encoded, at most
STILL_CHUNK = 224          # still bytes a STILL packet carries at most
NO_NONCE = bytes(8)        # HELLO before any challenge
_MAX_STR = 200
_U64 = (1 << 64) - 1
_U32 = (1 << 32) - 1

STATUS_CODES = ("ok", "no_camera", "tracking_lost", "sender_stopping", "model_mismatch",
                "codec_mismatch", "table_mismatch", "version_mismatch", "waiting_for_hello",
                "auth_failed", "link_lost")


class Kind(IntEnum):
    HELLO = 1
    FRAMES = 2
    KEYFRAME_REQUEST = 3
    STATUS = 4
    CHALLENGE = 5
    STILL = 6
    STILL_ACK = 7


class PacketVersionError(CodecError):
    """A well-formed packet of another packet-format version."""


@dataclass(frozen=True)
class Hello:
    codec_version: int
    model_id: str
    table_hash: bytes
    fps: float
    n_params: int
    session: int
    nonce: bytes = NO_NONCE
    next_index: int = 0
    bundle: int = 1


@dataclass(frozen=True)
class Frames:
    first_index: int
    n_frames: int
    keymask: int
    back: int
    data: bytes


@dataclass(frozen=True)
class KeyframeRequest:
    last_index: int
    reason: str


@dataclass(frozen=True)
class Status:
    code: str
    text: str


@dataclass(frozen=True)
class Challenge:
    nonce: bytes
    session: int = 0          # the sender session whose HELLO it answers (0: none known)


@dataclass(frozen=True)
class StillChunk:
    still_id: int
    total: int
    offset: int
    data: bytes


@dataclass(frozen=True)
class StillAck:
    still_id: int


@dataclass(frozen=True)
class Packet:
    """One decoded packet; ``payload`` is a :class:`Hello`, :class:`Frames`, ... .

    ``seq`` is the first frame index for FRAMES and the control sequence number otherwise;
    ``timestamp_ms`` (FRAMES only, optional) is the sender clock modulo ``2**16``.
    """

    kind: Kind
    seq: int
    payload: Any
    timestamp_ms: int | None = None
    version: int = PACKET_VERSION


# Declared control payloads: kind -> [(key, type, bounds)] of a msgpack map (HELLO: an
# array in this order).
SCHEMA = {
    Kind.HELLO: [("codec", int, (0, _U32)), ("model", str, _MAX_STR), ("table", bytes, (8, 8)),
                 ("fps", float, (0.0, 1000.0)), ("n", int, (1, 4096)),
                 ("nonce", bytes, (8, 8)), ("next", int, (0, _U64)),
                 ("bundle", int, (1, MAX_WIRE_BUNDLE))],
    Kind.KEYFRAME_REQUEST: [("last", int, (-1, _U64)), ("why", str, _MAX_STR)],
    Kind.STATUS: [("code", str, _MAX_STR), ("text", str, _MAX_STR)],
    Kind.CHALLENGE: [("nonce", bytes, (8, 8)), ("session", int, (0, _U64))],
    Kind.STILL: [("id", int, (0, _U32)), ("total", int, (1, MAX_STILL_BYTES)),
                 ("offset", int, (0, MAX_STILL_BYTES - 1)), ("data", bytes, (1, STILL_CHUNK))],
    Kind.STILL_ACK: [("id", int, (0, _U32))],
}
#: Control payloads sent as arrays (in :data:`SCHEMA` order) rather than maps.
_ARRAYS = (Kind.HELLO, Kind.STILL)


def sanitise(text: str) -> str:
    """``text`` with every non-printable character escaped (``\\n``, ``\\x1b``, ...), so
    text from the wire cannot forge log lines or terminal sequences."""
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii")
                   for c in text)


def nearest_index(low: int, expected: int, bits: int = 8) -> int:
    """The non-negative integer with low ``bits`` bits ``low`` nearest ``expected``."""
    m = 1 << bits
    cand = expected - (expected % m) + low
    if cand - expected > m // 2:
        cand -= m
    elif expected - cand >= m // 2:
        cand += m
    return cand if cand >= 0 else cand + m


def _varint(v: int) -> bytes:
    out = bytearray()
    while True:
        b = v & 0x7F
        v >>= 7
        out.append(b | (0x80 if v else 0))
        if not v:
            return bytes(out)


def _read_varint(data: bytes, i: int) -> tuple[int, int]:
    v = shift = 0
    while True:
        if i >= len(data) or shift > 63:
            raise CodecError("packet header: truncated or oversized varint")
        b = data[i]
        i += 1
        v |= (b & 0x7F) << shift
        shift += 7
        if not b & 0x80:
            return v, i


def is_frames(data: bytes) -> bool:
    """Whether ``data`` (non-empty) is a FRAMES packet (decides the tag length)."""
    return bool(data[0] & 0x80)


def peek(data: bytes) -> tuple[Kind, int, int | None, int]:
    """Read a packet's header only (before its tag is checked).

    Returns
    -------
    kind : Kind
    counter : int
        FRAMES: the first frame index modulo 256; control packets: the full sequence
        number.
    session : int or None
        The session id of a HELLO.
    offset : int
        Where the header ends.
    """
    n = len(data)
    if not 2 <= n <= MAX_PACKET:
        raise CodecError(f"packet of {n} bytes (allowed 2..{MAX_PACKET})")
    b0 = data[0]
    if b0 & 0x80:
        if b0 & 0x10:
            if b0 == 0x95 and data[1] == 1:
                raise PacketVersionError("packet format version 1 (this receiver speaks "
                                         f"version {PACKET_VERSION})")
            raise CodecError("FRAMES header: reserved bit set")
        return Kind.FRAMES, data[1], None, 2
    version, kind = (b0 >> 4) & 7, b0 & 0x0F
    if version != PACKET_VERSION:
        raise PacketVersionError(f"packet format version {version} (this receiver speaks "
                                 f"version {PACKET_VERSION})")
    if kind not in SCHEMA:
        raise CodecError(f"unknown packet kind {kind}")
    i, session = 1, None
    if kind == Kind.HELLO:
        if n < 9:
            raise CodecError("HELLO header truncated")
        session, i = int.from_bytes(data[1:9], "big"), 9
    seq, i = _read_varint(data, i)
    return Kind(kind), seq, session, i


def _check(name: str, v: Any, typ: type, bounds: Any) -> Any:
    if typ is int:
        if type(v) is not int or not bounds[0] <= v <= bounds[1]:
            raise CodecError(f"field {name!r}: expected an integer in range, got {v!r:.40}")
    elif typ is float:
        if type(v) not in (int, float) or not bounds[0] < v <= bounds[1]:
            raise CodecError(f"field {name!r}: expected a number in range, got {v!r:.40}")
        v = float(v)
    elif typ is str:
        if type(v) is not str or len(v) > bounds:
            raise CodecError(f"field {name!r}: expected a string of at most {bounds} "
                             "characters")
    elif typ is bytes:
        if type(v) is not bytes or not bounds[0] <= len(v) <= bounds[1]:
            raise CodecError(f"field {name!r}: expected {bounds[0]}..{bounds[1]} bytes")
    return v


def _control_to_wire(kind: Kind, p: Any) -> Any:
    if kind == Kind.HELLO:
        return [p.codec_version, p.model_id, bytes(p.table_hash), float(p.fps), p.n_params,
                bytes(p.nonce), p.next_index, p.bundle]
    if kind == Kind.STILL:
        return [p.still_id, p.total, p.offset, bytes(p.data)]
    if kind == Kind.STILL_ACK:
        return {"id": p.still_id}
    if kind == Kind.KEYFRAME_REQUEST:
        return {"last": p.last_index, "why": p.reason}
    if kind == Kind.STATUS:
        return {"code": p.code, "text": p.text}
    return {"nonce": bytes(p.nonce), "session": p.session}


def _control_from_wire(kind: Kind, w: Any, session: int | None) -> Any:
    fields = SCHEMA[kind]
    if kind in _ARRAYS:
        if type(w) is not list or len(w) != len(fields):
            raise CodecError(f"{kind.name} payload: expected an array of {len(fields)}")
        w = {f[0]: v for f, v in zip(fields, w, strict=True)}
    if type(w) is not dict or set(w) != {f[0] for f in fields}:
        got = sorted(map(str, w)) if isinstance(w, dict) else type(w).__name__
        raise CodecError(f"{kind.name} payload: expected keys "
                         f"{sorted(f[0] for f in fields)}, got {got}")
    v = {k: _check(k, w[k], t, b) for k, t, b in fields}
    if kind == Kind.HELLO:
        return Hello(v["codec"], v["model"], v["table"], v["fps"], v["n"], session,
                     v["nonce"], v["next"], v["bundle"])
    if kind == Kind.STILL:
        if v["offset"] + len(v["data"]) > v["total"]:
            raise CodecError("STILL: chunk beyond the still's length")
        return StillChunk(v["id"], v["total"], v["offset"], v["data"])
    if kind == Kind.STILL_ACK:
        return StillAck(v["id"])
    if kind == Kind.KEYFRAME_REQUEST:
        return KeyframeRequest(v["last"], v["why"])
    if kind == Kind.STATUS:
        if v["code"] not in STATUS_CODES:
            raise CodecError(f"STATUS: unknown code {sanitise(v['code'])!r:.40}")
        return Status(v["code"], sanitise(v["text"]))
    return Challenge(v["nonce"], v["session"])


def pack_packet(pkt: Packet) -> bytes:
    """Serialise ``pkt`` (validating it the way the receiver will)."""
    kind = Kind(pkt.kind)
    p = pkt.payload
    if kind == Kind.FRAMES:
        if not 1 <= p.n_frames <= MAX_WIRE_BUNDLE or p.keymask not in (0, 1):
            raise CodecError(f"FRAMES: 1..{MAX_WIRE_BUNDLE} frames, only the first a "
                             "keyframe")
        if p.first_index != pkt.seq:
            raise CodecError("FRAMES: seq must be the first frame index")
        ts, back = pkt.timestamp_ms, 0 if p.keymask else p.back
        b0 = 0x80 | (0x40 if p.keymask else 0) | (0x20 if ts is not None else 0) \
            | (0x08 if back else 0) | (p.n_frames - 1)
        out = bytearray((b0, p.first_index & 0xFF))
        if ts is not None:
            out += (ts & 0xFFFF).to_bytes(2, "big")
        if back:
            out += _varint(back)
        data = bytes(out + p.data)
    else:
        head = bytearray(((PACKET_VERSION << 4) | int(kind),))
        if kind == Kind.HELLO:
            head += int(p.session).to_bytes(8, "big")
        data = bytes(head + _varint(pkt.seq) + msgpack.packb(_control_to_wire(kind, p),
                                                            use_bin_type=True))
    if len(data) > MAX_PACKET:
        raise CodecError(f"packet of {len(data)} bytes exceeds {MAX_PACKET}")
    # the sender never emits what the receiver would refuse
    unpack_packet(data, pkt.seq if kind == Kind.FRAMES else None)
    return data


def unpack_packet(data: bytes, expected_index: int | None = None) -> Packet:
    """Parse and validate one packet (no tag, no framing).

    Parameters
    ----------
    data : bytes
    expected_index : int, optional
        The frame index the receiver expects next: a FRAMES packet's first index is
        reconstructed as the one nearest it (default: the low byte as it is).

    Raises
    ------
    PacketVersionError
        A packet of another format version (the message names both versions).
    CodecError
        Anything malformed.
    """
    data = bytes(data)
    kind, counter, session, i = peek(data)
    n = len(data)
    if kind == Kind.FRAMES:
        b0 = data[0]
        ts = back = None
        if b0 & 0x20:
            if i + 2 > n:
                raise CodecError("FRAMES: truncated timestamp")
            ts, i = int.from_bytes(data[i:i + 2], "big"), i + 2
        if b0 & 0x08:
            back, i = _read_varint(data, i)
            if not 1 <= back <= 4096 or b0 & 0x40:
                raise CodecError("FRAMES: reference frame out of range")
        first = counter if expected_index is None else nearest_index(counter, expected_index)
        if back is not None and back > first - 1:
            raise CodecError("FRAMES: reference frame out of range")
        f = Frames(first, (b0 & 7) + 1, 1 if b0 & 0x40 else 0, back or 0, data[i:])
        return Packet(Kind.FRAMES, first, f, ts)
    try:
        w = msgpack.unpackb(data[i:], raw=False, use_list=True, strict_map_key=True,
                            max_bin_len=n, max_str_len=n, max_array_len=8, max_map_len=8,
                            max_ext_len=0)
    except (ValueError, TypeError, msgpack.ExtraData, msgpack.FormatError,
            msgpack.StackError, UnicodeDecodeError) as e:
        raise CodecError(f"{kind.name} payload is not valid msgpack ({type(e).__name__}: "
                         f"{e!s:.80})") from e
    return Packet(kind, counter, _control_from_wire(kind, w, session))
