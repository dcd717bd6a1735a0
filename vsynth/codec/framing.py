"""Byte-stream framing: COBS/R, a CRC-16 and a zero delimiter.

A frame on the wire is ``COBS(packet + crc16_be(packet)) + b"\\x00"`` where the CRC is
``binascii.crc_hqx(packet, 0xFFFF) ^ 0xFFFF`` (CRC-16/GENIBUS) -- or, on an authenticated link,
``COBS(packet) + b"\\x00"``: every packet then ends in an HMAC tag
(:mod:`vsynth.codec.auth`) that refuses a corrupted packet far more surely than 16 bits of
CRC, so the CRC would be two bytes a packet for nothing (both ends frame alike: the
daemons decide by whether they have a key).  The delimiter never occurs
inside a frame, so after any corruption the :class:`Deframer` resynchronises at the next
zero byte.  Frames longer than ``max_packet`` are refused by the sender and skipped by the
receiver (which then discards bytes up to the next delimiter), so memory stays bounded
whatever arrives.  Datagram links carry packets without framing.

COBS is the reduced variant (COBS/R): when a frame's last byte is at least its final
block's length code, that byte takes the code's place and the frame is a byte shorter
(the decoder knows it by a code that runs past the frame's end).  A FRAMES packet ends in
a tag byte, over its final block's length about 85% of the time: 0.85 bytes saved of
every packet's two bytes of framing.

Why the CRC's final XOR: a body that ends in a zero byte (a CRC whose low byte is 0, one
packet in 256) is coded with a last block of its own, ``01``; a single bit error that
turns it into the delimiter leaves the body one zero shorter.  Without the final XOR
(CRC-16/CCITT-FALSE) that shorter body *always* passes the check (the CRC's register
shifted by the lost byte is the CRC of the shortened packet); with it, only by chance.
"""

from __future__ import annotations

import binascii

from vsynth.codec.packet import MAX_PACKET
from vsynth.errors import CodecError

__all__ = ["cobs_encode", "cobs_decode", "crc16", "frame", "Deframer", "max_frame_bytes"]


def crc16(data: bytes) -> int:
    """CRC-16/GENIBUS (poly 0x1021, init 0xFFFF, final XOR 0xFFFF) of ``data``."""
    return binascii.crc_hqx(data, 0xFFFF) ^ 0xFFFF


def cobs_encode(data: bytes) -> bytes:
    """Consistent Overhead Byte Stuffing, reduced (COBS/R): the result has no zero byte."""
    out = bytearray()
    last = 0        # where the final block's length code is
    for chunk in bytes(data).split(b"\x00"):
        while len(chunk) >= 254:
            out.append(255)
            out += chunk[:254]
            chunk = chunk[254:]
        last = len(out)
        out.append(len(chunk) + 1)
        out += chunk
    if len(out) - last > 1 and out[-1] >= out[last]:
        out[last] = out.pop()       # the last byte stands in for the length code
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Undo :func:`cobs_encode`; raises :class:`~vsynth.errors.CodecError` if malformed."""
    out = bytearray()
    i, n = 0, len(data)
    while i < n:
        c = data[i]
        if c == 0:
            raise CodecError(f"COBS: zero byte at offset {i}")
        j = i + c
        block = data[i + 1:min(j, n)]
        if 0 in block:
            raise CodecError("COBS: zero byte inside a block")
        out += block
        if j > n:                   # the reduced final block: its code was its last byte
            out.append(c)
            break
        i = j
        if c < 255 and i < n:
            out.append(0)
    return bytes(out)


def max_frame_bytes(max_packet: int = MAX_PACKET) -> int:
    """The longest COBS-encoded frame (without delimiter) for ``max_packet`` bytes."""
    return max_packet + 2 + (max_packet + 2) // 254 + 1


def frame(packet: bytes, max_packet: int = MAX_PACKET, crc: bool = True) -> bytes:
    """Frame one packet for a byte stream (COBS + [CRC] + delimiter)."""
    if not 0 < len(packet) <= max_packet:
        raise CodecError(f"packet of {len(packet)} bytes cannot be framed (1..{max_packet})")
    body = packet + crc16(packet).to_bytes(2, "big") if crc else packet
    return cobs_encode(body) + b"\x00"


class Deframer:
    """Split a byte stream into (CRC-checked) packets; never raises, memory bounded.

    Parameters
    ----------
    max_packet : int
        Longest packet accepted.
    crc : bool
        Frames carry a CRC-16 (checked and removed); without, the packets' own tags are
        the check.

    Attributes
    ----------
    stats : dict of str to int
        ``frames`` (good), ``crc_errors``, ``cobs_errors``, ``oversize``, ``short``,
        ``bytes_discarded``.
    """

    def __init__(self, max_packet: int = MAX_PACKET, crc: bool = True) -> None:
        self.max_packet, self.crc = max_packet, crc
        self._limit = max_frame_bytes(max_packet)
        self._buf = bytearray()
        self._discarding = False
        self.stats = {"frames": 0, "crc_errors": 0, "cobs_errors": 0, "oversize": 0,
                      "short": 0, "bytes_discarded": 0}

    def feed(self, data: bytes) -> list[bytes]:
        """Add received bytes; return the packets completed by them (CRC good)."""
        out: list[bytes] = []
        data = bytes(data)
        start = 0
        while True:
            z = data.find(b"\x00", start)
            piece = data[start:] if z < 0 else data[start:z]
            if self._discarding:
                self.stats["bytes_discarded"] += len(piece)
            elif len(self._buf) + len(piece) > self._limit:
                self.stats["oversize"] += 1
                self.stats["bytes_discarded"] += len(self._buf) + len(piece)
                self._buf.clear()
                self._discarding = True
            else:
                self._buf += piece
            if z < 0:
                return out
            if not self._discarding and self._buf:
                pkt = self._finish(bytes(self._buf))
                if pkt is not None:
                    out.append(pkt)
            self._buf.clear()
            self._discarding = False
            start = z + 1

    def _finish(self, enc: bytes) -> bytes | None:
        try:
            raw = cobs_decode(enc)
        except CodecError:
            self.stats["cobs_errors"] += 1
            return None
        if len(raw) < (3 if self.crc else 1):
            self.stats["short"] += 1
            return None
        if not self.crc:
            self.stats["frames"] += 1
            return raw
        body, crc = raw[:-2], int.from_bytes(raw[-2:], "big")
        if crc16(body) != crc:
            self.stats["crc_errors"] += 1
            return None
        self.stats["frames"] += 1
        return body
