from __future__ import annotations

import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vsynth.codec import Deframer, cobs_decode, cobs_encode, crc16, frame
from vsynth.errors import CodecError


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.binary(max_size=1200))
def test_cobs_roundtrip(data):
    enc = cobs_encode(data)
    assert 0 not in enc
    assert cobs_decode(enc) == data
    assert len(enc) <= len(data) + len(data) // 254 + 1


def test_crc_is_genibus():
    assert crc16(b"123456789") == 0xD64E


def test_a_frame_that_loses_its_trailing_zero_fails_the_crc():
    # a body ending in 0 (a CRC whose low byte is 0) is coded with a last block "01"; a bit
    # error turning it into the delimiter shortens the body by that zero
    rng = random.Random(3)
    tried = 0
    while tried < 300:
        p = rng.randbytes(rng.randint(1, 60))
        if crc16(p) & 0xFF:
            continue
        tried += 1
        f = frame(p)
        assert f.endswith(b"\x01\x00")
        assert Deframer().feed(b"\x00" + f[:-2] + b"\x00\x00") == []


def test_cobs_r_drops_a_byte_when_the_last_is_at_least_its_block_code():
    assert cobs_encode(b"\x11\x22\x33") == b"\x33\x11\x22"     # 0x33 >= code 4
    assert cobs_encode(b"\x11\x22\x02") == b"\x04\x11\x22\x02"  # 0x02 < code 4: plain COBS
    for d in (b"\x11\x22\x33", b"\x11\x22\x02", b"\x05\x00\x07", b"\x00", b""):
        assert cobs_decode(cobs_encode(d)) == d


@settings(max_examples=100, deadline=None, derandomize=True)
@given(st.lists(st.binary(min_size=1, max_size=300), max_size=10), st.integers(1, 50))
def test_deframer_any_chunking(packets, chunk):
    stream = b"\x00" + b"".join(frame(p) for p in packets)
    d = Deframer()
    out = []
    for i in range(0, len(stream), chunk):
        out.extend(d.feed(stream[i:i + chunk]))
    assert out == packets


def test_resync_after_garbage_and_oversize():
    good = [bytes([i]) * (10 + i) for i in range(5)]
    d = Deframer(max_packet=100)
    stream = (b"garbage\x01\x02\x00" + frame(good[0]) + b"\xff" * 5000 + b"\x00" + frame(good[1])
              + cobs_encode(b"x" * 50) + b"\x00" + frame(good[2]))
    assert d.feed(stream) == good[:3]
    assert d.stats["oversize"] == 1 and d.stats["crc_errors"] + d.stats["cobs_errors"] >= 2
    assert len(d._buf) == 0


def test_bit_errors_never_pass_as_good():
    rng = random.Random(5)
    pkts = [rng.randbytes(rng.randint(5, 60)) for _ in range(3000)]
    stream = bytearray(b"".join(frame(p) for p in pkts))
    for _ in range(len(stream) * 8 // 300):   # BER ~3e-3
        i = rng.randrange(len(stream))
        stream[i] ^= 1 << rng.randrange(8)
    got = Deframer().feed(bytes(stream))
    sent = set(pkts)
    assert all(p in sent for p in got)
    assert len(got) > 1000


def test_frame_refuses_oversize():
    with pytest.raises(CodecError):
        frame(b"x" * 2000)
    with pytest.raises(CodecError):
        frame(b"")


def test_authenticated_links_frame_without_a_crc():
    """Without the CRC a frame is two bytes shorter; what a bit error damages is then
    refused by the packet's tag, never delivered as a good packet."""
    from vsynth.codec import Authenticator
    from vsynth.codec.auth import AuthError

    auth = Authenticator(b"k" * 32, "sender")
    check = Authenticator(b"k" * 32, "receiver")
    pkt = auth.sign(b"\x81\x05frames and more", b"ctx")
    assert len(frame(pkt, crc=False)) == len(frame(pkt)) - 2
    d = Deframer(crc=False)
    assert d.feed(frame(pkt, crc=False)) == [pkt]
    bad = bytearray(frame(pkt, crc=False))
    bad[5] ^= 0x10
    got = d.feed(bytes(bad))
    assert len(got) == 1 and got[0] != pkt
    with pytest.raises(AuthError):
        check.verify(got[0], b"ctx")
