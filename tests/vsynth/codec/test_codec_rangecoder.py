from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vsynth.codec.rangecoder import PROB_ONE, RangeDecoder, RangeEncoder
from vsynth.errors import CodecError


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.lists(st.tuples(st.integers(0, 7), st.booleans()), max_size=400),
       st.lists(st.tuples(st.integers(0, 2 ** 20), st.integers(0, 20)), max_size=6))
def test_roundtrip(bits, bypass):
    enc, probs = RangeEncoder(), [PROB_ONE // 2] * 8
    for ctx, b in bits:
        enc.bit(probs, ctx, int(b))
    for v, n in bypass:
        enc.bypass(v, n)
    data = enc.finish()
    dec, probs = RangeDecoder(data), [PROB_ONE // 2] * 8
    assert [dec.bit(probs, c) for c, _ in bits] == [int(b) for _, b in bits]
    assert [dec.bypass(n) for _, n in bypass] == [v & ((1 << n) - 1) for v, n in bypass]
    assert dec.pos >= dec.n and dec.overrun <= 4


def test_skewed_bits_cost_little():
    enc, probs = RangeEncoder(), [PROB_ONE // 2]
    for _ in range(1000):
        enc.bit(probs, 0, 0)
    # ~0.0014 bit each once adapted (15-bit probabilities; 11 bits would cost 0.022 each)
    assert len(enc.finish()) <= 5
    assert probs[0] > PROB_ONE - 40


def test_reading_far_past_the_end_raises():
    dec = RangeDecoder(b"\x12")
    with pytest.raises(CodecError):
        for _ in range(10000):
            dec.bypass(8)


@pytest.mark.parametrize("p_zero", [0.5, 0.99, 0.999, 0.01])
def test_long_runs_with_carries(p_zero):
    import random
    rng = random.Random(int(p_zero * 1000))
    ops = []
    enc, probs = RangeEncoder(), [rng.randrange(31, 2018) for _ in range(8)]
    start = list(probs)
    for j in range(6000):
        if j % 97 == 0:
            v = rng.randrange(1 << 16)
            enc.bypass(v, 16)
            ops.append((None, v))
        b = int(rng.random() > p_zero)
        enc.bit(probs, j % 8, b)
        ops.append((j % 8, b))
    dec, probs = RangeDecoder(enc.finish()), start
    for ctx, v in ops:
        assert (dec.bypass(16) if ctx is None else dec.bit(probs, ctx)) == v
