"""Fuzz the receiver with mutated packets and streams: it never raises, memory is bounded."""

from __future__ import annotations

import tracemalloc

import msgpack
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tools.harness.synthetic import smooth_trajectory
from vsynth.codec import (
    Authenticator,
    CodecTable,
    Deframer,
    Depacketiser,
    FramesEvent,
    Packetiser,
    frame,
)

STD = 3.0 * 0.85 ** np.arange(25)
TABLE = CodecTable.build("fuzz-model", STD)
TRACK = smooth_trajectory(STD, 24, seed=9)


def _session(bundle=4, auth=None):
    s = Packetiser(TABLE, bundle=bundle, auth=auth)
    pkts, refs = [], {}
    for f in TRACK:
        for p in s.push(f):
            pkts.append(p)
            if s.last_decoded is not None:
                for i, g in enumerate(s.last_decoded):
                    refs[s.last_first_index + i] = g
    return pkts, refs


PKTS, REFS = _session()
STREAM = b"\x00" + b"".join(frame(p) for p in PKTS)


@st.composite
def mutated(draw, base: bytes):
    data = bytearray(base)
    for _ in range(draw(st.integers(1, 8))):
        op = draw(st.sampled_from(["flip", "set", "insert", "delete", "splice", "huge"]))
        i = draw(st.integers(0, max(0, len(data) - 1)))
        if op == "flip" and data:
            data[i] ^= 1 << draw(st.integers(0, 7))
        elif op == "set" and data:
            data[i] = draw(st.integers(0, 255))
        elif op == "insert":
            data[i:i] = draw(st.binary(max_size=16))
        elif op == "delete":
            del data[i:i + draw(st.integers(1, 8))]
        elif op == "splice":
            other = draw(st.sampled_from(PKTS))
            data[i:i] = other[: draw(st.integers(0, len(other)))]
        else:  # a huge declared length: bin32 / str32 / array32 / map32 header
            tag = draw(st.sampled_from([0xC6, 0xDB, 0xDD, 0xDF]))
            data[i:i] = bytes([tag]) + b"\x7f\xff\xff\xff"
    return bytes(data)


def _check_frames(events):
    for e in events:
        if isinstance(e, FramesEvent):
            for f in e.frames:
                assert f.shape == (TABLE.n_params,) and np.all(np.isfinite(f))


@settings(max_examples=200, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, len(PKTS) - 1), st.data())
def test_mutated_datagrams(k, data):
    r = Depacketiser(TABLE)
    for p in PKTS[:k]:
        r.feed_datagram(p)
    bad = data.draw(mutated(PKTS[k]))
    ev = r.feed_datagram(bad)
    _check_frames(ev)
    for p in PKTS[k + 1:]:                 # keeps working afterwards
        _check_frames(r.feed_datagram(p))
    assert r.stats["internal_errors"] == 0


@settings(max_examples=200, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(mutated(STREAM), st.integers(1, 64))
def test_mutated_stream_crc_protects_frames(stream, chunk):
    """Through COBS + CRC, every frame that comes out is exactly one the sender coded."""
    r = Depacketiser(TABLE)
    for i in range(0, len(stream), chunk):
        for e in r.feed(stream[i:i + chunk]):
            if isinstance(e, FramesEvent):
                for j, f in enumerate(e.frames):
                    assert np.array_equal(f, REFS[e.first_index + j])
    assert r.stats["internal_errors"] == 0


KEY = bytes(range(32))
APKTS, AREFS = _session(bundle=2, auth=Authenticator(KEY, "sender"))


@settings(max_examples=150, deadline=None, derandomize=True)
@given(st.integers(0, len(APKTS) - 1), st.data())
def test_mutated_authenticated_datagrams_never_decode(k, data):
    r = Depacketiser(TABLE, auth=Authenticator(KEY, "receiver"))
    for p in APKTS[:k]:
        r.feed_datagram(p)
    bad = data.draw(mutated(APKTS[k]))
    ev = r.feed_datagram(bad)
    if bad != APKTS[k]:
        assert not any(isinstance(e, FramesEvent) for e in ev)
    assert r.stats["internal_errors"] == 0


@settings(max_examples=120, deadline=None, derandomize=True)
@given(st.recursive(st.none() | st.booleans() | st.integers(-2 ** 63, 2 ** 64 - 1)
                    | st.floats() | st.text(max_size=20) | st.binary(max_size=40),
                    lambda c: st.lists(c, max_size=6) | st.dictionaries(st.text(max_size=8), c,
                                                                        max_size=6),
                    max_leaves=20))
def test_arbitrary_msgpack_objects(obj):
    r = Depacketiser(TABLE)
    r.feed_datagram(PKTS[0])
    for o in (obj, [1, 2, 0, 0, obj], [1, 1, 0, 0, obj], [1, 4, 0, 0, obj], [1, 2, 5, 5,
                                                                               [0, 4, 1, 0, obj]]):
        try:
            data = msgpack.packb(o, use_bin_type=True)
        except (OverflowError, ValueError, TypeError):
            continue
        r.feed_datagram(data)
        r.feed(frame(data) if 0 < len(data) <= 1024 else data)
    assert r.stats["internal_errors"] == 0


def test_memory_bounded_on_endless_garbage():
    d = Deframer()
    r = Depacketiser(TABLE)
    rng = np.random.default_rng(0)
    tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    for _ in range(200):                                  # 10 MB, no delimiter
        d.feed(rng.integers(1, 256, 50_000, dtype=np.uint8).tobytes())
    for _ in range(50):                                   # 2.5 MB with rare delimiters
        r.feed(rng.integers(0, 256, 50_000, dtype=np.uint8).tobytes())
    peak = tracemalloc.get_traced_memory()[1] - base
    tracemalloc.stop()
    assert len(d._buf) <= 1100 and d.stats["oversize"] >= 1
    assert peak < 2_000_000, peak
    assert r.stats["internal_errors"] == 0
