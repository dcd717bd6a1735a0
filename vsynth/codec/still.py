"""A fresh still of the wearer, sent in-band: a little at a time, beside the frames.

The receiver draws faces into a still of the wearer (:mod:`vsynth.model.still`); the one
in the model file comes from another day, with other light and clothes. So the sender
encodes a frame of this session (compactly: the face inside it is drawn over anyway) and
sends it as STILL packets of at most :data:`~vsynth.codec.packet.STILL_CHUNK` bytes,
paced by a token bucket of ``rate`` bit/s, so the frames' own rate is untouched; the
receiver reassembles it (a second pass fills what a lossy link lost) and acknowledges it
with STILL_ACK, after which nothing more is sent. What the still costs on the wire is
counted on its own.

The still travels as one msgpack map, the *blob*::

    {"fmt": "av1" | "webp" | "png" | "jpeg", "params": bin (n_params float16,
     little-endian), "image": bin}

Half precision is enough for where the receiver puts the still's head: a pose of a few
hundred pixels is kept to 1/8 pixel and the scale to 5e-4 (a fifth of a pixel across a
400-pixel face), and it halves what the parameters cost (256 of a coarse still's 900
bytes for 128 parameters, not 512).

This module moves bytes only; encoding and decoding the image is the caller's
(:func:`vsynth.model.still.encode_still`, :func:`~vsynth.model.still.decode_still_image`).
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import msgpack
import numpy as np

from vsynth.codec.packet import MAX_STILL_BYTES, STILL_CHUNK, StillChunk
from vsynth.errors import CodecError

__all__ = ["StillBlob", "pack_blob", "unpack_blob", "StillSender", "StillAssembler"]

_FORMATS = ("av1", "webp", "png", "jpeg")
#: The smallest chunk worth a packet's overhead (bytes), but for a still's last one.
MIN_CHUNK = 64


@dataclass(frozen=True)
class StillBlob:
    """A still as it travels: the encoded image, its format and the face's parameters
    (n_params,) float32 (float16 on the wire)."""

    fmt: str
    params: np.ndarray
    image: bytes


def pack_blob(blob: StillBlob) -> bytes:
    """The bytes of ``blob`` (at most :data:`~vsynth.codec.packet.MAX_STILL_BYTES`)."""
    if blob.fmt not in _FORMATS:
        raise CodecError(f"still format {blob.fmt!r} (one of {', '.join(_FORMATS)})")
    data = msgpack.packb({"fmt": blob.fmt,
                          "params": np.asarray(blob.params, "<f2").tobytes(),
                          "image": bytes(blob.image)}, use_bin_type=True)
    if len(data) > MAX_STILL_BYTES:
        raise CodecError(f"a still of {len(data)} bytes (at most {MAX_STILL_BYTES})")
    return data


def unpack_blob(data: bytes, n_params: int) -> StillBlob:
    """Parse a reassembled still (bounded; every field checked).

    Raises
    ------
    CodecError
        For anything but a map of a known format, ``n_params`` finite parameters and a
        non-empty image.
    """
    try:
        w = msgpack.unpackb(data, raw=False, strict_map_key=True, max_bin_len=len(data),
                            max_str_len=16, max_array_len=0, max_map_len=3, max_ext_len=0)
    except (ValueError, TypeError, msgpack.ExtraData, msgpack.FormatError,
            msgpack.StackError, UnicodeDecodeError) as e:
        raise CodecError(f"still: not valid msgpack ({type(e).__name__})") from e
    if type(w) is not dict or set(w) != {"fmt", "params", "image"}:
        raise CodecError("still: expected the keys fmt, params, image")
    fmt, params, image = w["fmt"], w["params"], w["image"]
    if fmt not in _FORMATS or type(params) is not bytes or type(image) is not bytes \
            or not image or len(params) != 2 * n_params:
        raise CodecError(f"still: a {fmt!r:.12} image with {len(params) // 2} parameters "
                         f"(expected one of {', '.join(_FORMATS)} and {n_params})")
    p = np.frombuffer(params, "<f2").astype(np.float32)
    if not np.all(np.isfinite(p)):
        raise CodecError("still: parameters are not finite")
    return StillBlob(fmt, p, image)


class StillSender:
    """Chunks of one still, paced by a token bucket, in passes until acknowledged.

    A pass sends every chunk once; the receiver keeps what arrived, so a pass after a lossy
    one fills its gaps. Without an acknowledgement a new pass starts ``repeat_after`` s
    after the last, at most ``passes`` in all (a one-way link never acknowledges).

    Parameters
    ----------
    data : bytes
        The blob (:func:`pack_blob`).
    rate : float
        Bit/s of STILL packets on the wire (``overhead`` bytes a packet counted too).
    overhead : int
        Bytes a STILL packet adds to its chunk (header, tag).
    repeat_after : float
    passes : int
    """

    def __init__(self, data: bytes, rate: float, overhead: int = 24,
                 repeat_after: float = 2.0, passes: int = 3) -> None:
        if not 0 < len(data) <= MAX_STILL_BYTES:
            raise CodecError(f"a still of {len(data)} bytes (1..{MAX_STILL_BYTES})")
        self.data, self.rate, self.overhead = bytes(data), float(rate), int(overhead)
        self.repeat_after, self.passes = float(repeat_after), int(passes)
        self.still_id = zlib.crc32(self.data)
        self.restart()
        self._tokens = 0.0               # bytes that may go now
        self._at: float | None = None

    def restart(self) -> None:
        """Send it again from the start (a new receiver session)."""
        self.offset, self.acked, self.sent_passes = 0, False, 0
        self._ended: float | None = None

    @property
    def done(self) -> bool:
        """Acknowledged, or every pass sent (:meth:`restart` starts over)."""
        return self.acked or self.sent_passes >= self.passes

    def due(self, now: float) -> StillChunk | None:
        """The next chunk, as long as the bucket allows (at least :data:`MIN_CHUNK` bytes,
        or the rest of the still), else None. The bucket holds at most one full chunk: a
        still never goes out in a burst, and a chunk polled once a FRAMES packet carries
        what the rate earned since the last one rather than waiting for a full chunk."""
        if self.done:
            return None
        if self.offset >= len(self.data):          # a pass ended: wait, then again
            if now - self._ended < self.repeat_after:
                return None
            self.offset = 0
        if self._at is not None:
            cap = STILL_CHUNK + self.overhead
            self._tokens = min(cap, self._tokens + (now - self._at) * self.rate / 8)
        self._at = now
        rest = len(self.data) - self.offset
        n = min(STILL_CHUNK, rest, int(self._tokens) - self.overhead)
        if n < min(MIN_CHUNK, rest):
            return None
        self._tokens -= n + self.overhead
        chunk = StillChunk(self.still_id, len(self.data), self.offset,
                           self.data[self.offset:self.offset + n])
        self.offset += n
        if self.offset >= len(self.data):
            self.sent_passes += 1
            self._ended = now
        return chunk


class StillAssembler:
    """Reassembles one still at a time from its chunks (any order, repeats allowed).

    A chunk of another still (another id or length) starts over: only the newest still
    is worth having. Memory is bounded by :data:`~vsynth.codec.packet.MAX_STILL_BYTES`.
    """

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.still_id: int | None = None
        self._buf = bytearray()
        self._have = bytearray()
        self._missing = 0
        self.completed: int | None = None    # the id of the last still completed

    def add(self, c: StillChunk) -> bytes | None:
        """Add a chunk; the whole blob once its last missing byte arrives, else None."""
        if c.still_id == self.completed:
            return None
        if (c.still_id, c.total) != (self.still_id, len(self._buf)):
            self.still_id = c.still_id
            self._buf = bytearray(c.total)
            self._have = bytearray(c.total)
            self._missing = c.total
        end = c.offset + len(c.data)
        self._missing -= end - c.offset - sum(self._have[c.offset:end])
        self._buf[c.offset:end] = c.data
        self._have[c.offset:end] = b"\x01" * (end - c.offset)
        if self._missing:
            return None
        self.completed = c.still_id
        data = bytes(self._buf)
        self._buf, self._have = bytearray(), bytearray()
        self.still_id = None
        return data
