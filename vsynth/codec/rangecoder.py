"""A small adaptive binary range coder (the LZMA design, trimmed for short packets).

Each binary decision is coded with an adaptive probability ``p0`` (the probability of a 0
bit) held as a 15-bit integer in ``[1, 32767]``; after each bit the model moves towards
what was seen by ``1/32`` of the remaining distance (``SHIFT = 5``).  LZMA's 11 bits
saturate at ``p0 = 2017/2048``, so a decision that is (almost) always 0 -- the zero flag
of a coordinate that is never coded -- still costs 0.022 bits; at 15 bits it saturates
at ``1 - 31/32768`` (0.0014 bits).  The coder state is a
32-bit ``range`` and a 33-bit ``low`` with LZMA's cache/carry byte output.

Differences from LZMA, both to save bytes on packets of a few dozen bytes:

* the first output byte (always 0 in LZMA) is not written;
* the flush picks the value in ``[low, low + range)`` with the most trailing zero bits and
  up to 4 trailing zero bytes are not written; the decoder reads zeros past the end.

A decoder that needs more than :data:`MAX_OVERRUN` zero bytes past the end of its input
raises :class:`~vsynth.errors.CodecError` (a truncated or corrupt stream); the initial
probabilities come from a validated :class:`~vsynth.codec.CodecTable` (``[1, 32767]``).
Decoding never loops without consuming symbols: the caller decides how many decisions to
read.
"""

from __future__ import annotations

from vsynth.errors import CodecError

__all__ = ["PROB_BITS", "PROB_ONE", "SHIFT", "MAX_OVERRUN", "RangeEncoder", "RangeDecoder"]

PROB_BITS = 15
PROB_ONE = 1 << PROB_BITS  # 32768
SHIFT = 5
MAX_OVERRUN = 4
_TOP = 1 << 24
_MASK32 = 0xFFFFFFFF


class RangeEncoder:
    """Encode binary decisions; :meth:`finish` returns the bytes.

    Models are plain Python ``list`` of int probabilities that the encoder updates in
    place (``probs[i]`` is the probability of a 0 bit, in units of ``1/PROB_ONE``).
    """

    __slots__ = ("low", "range", "cache", "cache_size", "out")

    def __init__(self) -> None:
        self.low = 0
        self.range = _MASK32
        self.cache = 0
        self.cache_size = 1
        self.out = bytearray()

    def _shift_low(self) -> None:
        low = self.low
        if low < 0xFF000000 or low > _MASK32:
            carry = low >> 32
            temp = self.cache
            out = self.out
            while True:
                out.append((temp + carry) & 0xFF)
                temp = 0xFF
                self.cache_size -= 1
                if self.cache_size == 0:
                    break
            self.cache = (low >> 24) & 0xFF
        self.cache_size += 1
        self.low = (low & 0x00FFFFFF) << 8

    def bit(self, probs: list[int], i: int, bit: int) -> None:
        """Code ``bit`` (0 or 1) with the adaptive model ``probs[i]``."""
        p = probs[i]
        bound = (self.range >> PROB_BITS) * p
        if bit:
            self.low += bound
            self.range -= bound
            probs[i] = p - (p >> SHIFT)
        else:
            self.range = bound
            probs[i] = p + ((PROB_ONE - p) >> SHIFT)
        while self.range < _TOP:
            self.range = (self.range << 8) & _MASK32
            self._shift_low()

    def bypass(self, value: int, nbits: int) -> None:
        """Code the ``nbits`` low bits of ``value`` (most significant first) at p = 1/2."""
        for s in range(nbits - 1, -1, -1):
            self.range >>= 1
            if (value >> s) & 1:
                self.low += self.range
            while self.range < _TOP:
                self.range = (self.range << 8) & _MASK32
                self._shift_low()

    def finish(self) -> bytes:
        """Flush and return the coded bytes (the encoder cannot be used afterwards)."""
        # Choose the value in [low, low + range) with the most trailing zero bits.
        hi = self.low + self.range - 1
        for k in range(32, -1, -1):
            m = (1 << k) - 1
            v = (self.low + m) & ~m
            if v <= hi:
                self.low = v
                break
        for _ in range(5):
            self._shift_low()
        data = bytes(self.out[1:])  # the first byte is always 0
        # Drop at most the 4 flushed bytes' trailing zeros: the decoder reads exactly
        # len(full output) bytes, so it overruns by at most MAX_OVERRUN.
        n = len(data)
        while n > 0 and len(data) - n < MAX_OVERRUN and data[n - 1] == 0:
            n -= 1
        return data[:n]


class RangeDecoder:
    """Decode what :class:`RangeEncoder` wrote, with the same sequence of models."""

    __slots__ = ("data", "pos", "code", "range", "n")

    def __init__(self, data: bytes) -> None:
        self.data = bytes(data)
        self.n = len(self.data)
        self.pos = 0
        self.code = 0
        self.range = _MASK32
        for _ in range(4):
            self.code = (self.code << 8) | self._next()

    def _next(self) -> int:
        pos = self.pos
        self.pos = pos + 1
        if pos < self.n:
            return self.data[pos]
        if pos >= self.n + MAX_OVERRUN:
            raise CodecError(f"range-coded data ends early (all {self.n} bytes read and "
                             f"{MAX_OVERRUN} padding bytes): truncated or corrupt")
        return 0

    @property
    def overrun(self) -> int:
        """How many zero bytes past the end of the input have been read (0-4 is normal)."""
        return max(0, self.pos - self.n)

    def bit(self, probs: list[int], i: int) -> int:
        """Decode one bit with the adaptive model ``probs[i]`` (updated in place)."""
        p = probs[i]
        bound = (self.range >> PROB_BITS) * p
        if self.code < bound:
            self.range = bound
            probs[i] = p + ((PROB_ONE - p) >> SHIFT)
            b = 0
        else:
            self.code -= bound
            self.range -= bound
            probs[i] = p - (p >> SHIFT)
            b = 1
        while self.range < _TOP:
            self.range = (self.range << 8) & _MASK32
            self.code = ((self.code << 8) | self._next()) & _MASK32
        return b

    def bypass(self, nbits: int) -> int:
        """Decode ``nbits`` equiprobable bits, most significant first."""
        v = 0
        for _ in range(nbits):
            self.range >>= 1
            if self.code >= self.range:
                self.code -= self.range
                v = (v << 1) | 1
            else:
                v <<= 1
            while self.range < _TOP:
                self.range = (self.range << 8) & _MASK32
                self.code = ((self.code << 8) | self._next()) & _MASK32
        return v
