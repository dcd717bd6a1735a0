"""The packet schema: ``[version, kind, seq, timestamp_ms, payload]`` in msgpack.

=================  ==================================================================
field              meaning
=================  ==================================================================
version            :data:`PACKET_VERSION`; anything else is refused
kind               :class:`Kind`
seq                packet sequence number, ``0 <= seq < 2**64`` (the replay window's key)
timestamp_ms       sender clock in ms modulo ``2**32``
payload            per kind, below
=================  ==================================================================

Payloads (declared as data in :data:`SCHEMA`):

* HELLO ``{"codec": int, "model": str, "table": bin(8), "fps": float, "n": int,
  "session": int}`` -- codec version, model id, codec table hash, frame rate, number of
  parameters, and a sender session id (new on every sender start).
* FRAMES ``[first_index, n_frames, keymask, back, data]`` -- ``n_frames`` consecutive
  coded frames from frame number ``first_index``; bit ``i`` of ``keymask`` marks a
  keyframe; the first frame is predicted from frame ``first_index - 1 - back`` (0 normally,
  more after a loss recovery; ignored when frame 0 is a keyframe).
* KEYFRAME_REQUEST ``{"last": int, "why": str}`` -- last frame decoded (-1: none).
* STATUS ``{"code": str, "text": str}`` -- one of :data:`STATUS_CODES` and a message.

:func:`unpack_packet` is bounded (every msgpack length limit is set from the packet size)
and validates every field; it raises :class:`~vsynth.errors.CodecError` on anything else.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import Any

import msgpack

from vsynth.errors import CodecError

__all__ = ["PACKET_VERSION", "MAX_PACKET", "STATUS_CODES", "SCHEMA", "Kind", "Packet",
           "Hello", "Frames", "KeyframeRequest", "Status", "PacketVersionError",
           "pack_packet", "unpack_packet"]

PACKET_VERSION = 1
MAX_PACKET = 1024          # bytes of one packet (msgpack + optional tag)
_MAX_STR = 200
_U64 = (1 << 64) - 1       # largest uint64
_U32 = (1 << 32) - 1

STATUS_CODES = ("ok", "no_camera", "tracking_lost", "sender_stopping", "model_mismatch",
                "codec_mismatch", "table_mismatch", "version_mismatch", "waiting_for_hello",
                "auth_failed", "link_lost")


class Kind(IntEnum):
    HELLO = 1
    FRAMES = 2
    KEYFRAME_REQUEST = 3
    STATUS = 4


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
class Packet:
    """One decoded packet; ``payload`` is a :class:`Hello`, :class:`Frames`, ... ."""

    kind: Kind
    seq: int
    timestamp_ms: int
    payload: Any
    version: int = PACKET_VERSION


# Declared wire format: kind -> (container, [(key or position, type, bounds)]).
SCHEMA = {
    Kind.HELLO: ("map", [("codec", int, (0, _U32)), ("model", str, _MAX_STR),
                         ("table", bytes, (8, 8)), ("fps", float, (0.0, 1000.0)),
                         ("n", int, (1, 4096)), ("session", int, (0, _U64))]),
    Kind.FRAMES: ("array", [(0, int, (0, _U64)), (1, int, (1, 64)), (2, int, (0, _U64)),
                            (3, int, (0, 4096)), (4, bytes, (0, MAX_PACKET))]),
    Kind.KEYFRAME_REQUEST: ("map", [("last", int, (-1, _U64)), ("why", str, _MAX_STR)]),
    Kind.STATUS: ("map", [("code", str, _MAX_STR), ("text", str, _MAX_STR)]),
}
_CLASSES = {Kind.HELLO: Hello, Kind.FRAMES: Frames, Kind.KEYFRAME_REQUEST: KeyframeRequest,
            Kind.STATUS: Status}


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


def _payload_to_wire(kind: Kind, p: Any) -> Any:
    if kind == Kind.HELLO:
        return {"codec": p.codec_version, "model": p.model_id, "table": bytes(p.table_hash),
                "fps": float(p.fps), "n": p.n_params, "session": p.session}
    if kind == Kind.FRAMES:
        return [p.first_index, p.n_frames, p.keymask, p.back, bytes(p.data)]
    if kind == Kind.KEYFRAME_REQUEST:
        return {"last": p.last_index, "why": p.reason}
    return {"code": p.code, "text": p.text}


def _payload_from_wire(kind: Kind, w: Any) -> Any:
    container, fields = SCHEMA[kind]
    if container == "map":
        if type(w) is not dict or set(w) != {f[0] for f in fields}:
            got = sorted(map(str, w)) if isinstance(w, dict) else type(w).__name__
            raise CodecError(f"{kind.name} payload: expected keys "
                             f"{sorted(f[0] for f in fields)}, got {got}")
        vals = [_check(k, w[k], t, b) for k, t, b in fields]
    else:
        if type(w) is not list or len(w) != len(fields):
            raise CodecError(f"{kind.name} payload: expected an array of {len(fields)}")
        vals = [_check(f"{kind.name}[{i}]", w[i], t, b) for i, t, b in fields]
    obj = _CLASSES[kind](*vals)
    if kind == Kind.FRAMES and obj.keymask >= 1 << obj.n_frames:
        raise CodecError("FRAMES: keyframe mask has bits beyond the frame count")
    if kind == Kind.FRAMES and (obj.back != 0 if obj.keymask & 1
                                else obj.back > obj.first_index - 1):
        raise CodecError("FRAMES: reference frame out of range")
    if kind == Kind.STATUS and obj.code not in STATUS_CODES:
        raise CodecError(f"STATUS: unknown code {obj.code!r:.40}")
    return obj


def pack_packet(pkt: Packet) -> bytes:
    """Serialise ``pkt`` (validating it the way the receiver will)."""
    kind = Kind(pkt.kind)
    wire = [pkt.version, int(kind), pkt.seq, pkt.timestamp_ms, _payload_to_wire(kind, pkt.payload)]
    data = msgpack.packb(wire, use_bin_type=True)
    unpack_packet(data)  # the sender never emits what the receiver would refuse
    return data


def unpack_packet(data: bytes) -> Packet:
    """Parse and validate one packet (no tag, no framing).

    Raises
    ------
    PacketVersionError
        A packet of another format version (the message names both versions).
    CodecError
        Anything malformed.
    """
    n = len(data)
    if not 0 < n <= MAX_PACKET:
        raise CodecError(f"packet of {n} bytes (allowed 1..{MAX_PACKET})")
    try:
        w = msgpack.unpackb(bytes(data), raw=False, use_list=True, strict_map_key=True,
                            max_bin_len=n, max_str_len=n,
                            max_array_len=8, max_map_len=8, max_ext_len=0)
    except (ValueError, TypeError, msgpack.ExtraData, msgpack.FormatError,
            msgpack.StackError, UnicodeDecodeError) as e:
        raise CodecError(f"packet is not valid msgpack ({type(e).__name__}: {e!s:.80})") from e
    if type(w) is not list or len(w) != 5:
        raise CodecError("packet is not a 5-element array [version, kind, seq, timestamp, "
                         "payload]")
    version, kind, seq, ts, payload = w
    if type(version) is not int:
        raise CodecError(f"packet version {version!r:.40} is not an integer")
    if version != PACKET_VERSION:
        raise PacketVersionError(f"packet format version {version} (this receiver speaks "
                                 f"version {PACKET_VERSION})")
    if type(kind) is not int or kind not in Kind._value2member_map_:
        raise CodecError(f"unknown packet kind {kind!r:.40}")
    kind = Kind(kind)
    if type(seq) is not int or not 0 <= seq <= _U64:
        raise CodecError(f"bad sequence number {seq!r:.40}")
    if type(ts) is not int or not 0 <= ts <= _U32:
        raise CodecError(f"bad timestamp {ts!r:.40}")
    return Packet(kind, seq, ts, _payload_from_wire(kind, payload), version)
