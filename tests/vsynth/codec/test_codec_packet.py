from __future__ import annotations

import msgpack
import pytest

from vsynth.codec import (
    Frames,
    Hello,
    KeyframeRequest,
    Kind,
    Packet,
    PacketVersionError,
    Status,
    pack_packet,
    unpack_packet,
)
from vsynth.errors import CodecError

SAMPLES = [
    Packet(Kind.HELLO, 0, 0, Hello(1, "model-a", b"\x01" * 8, 25.0, 25, 7)),
    Packet(Kind.FRAMES, 2 ** 64 - 1, 2 ** 32 - 1, Frames(10, 4, 0b0001, 0, b"\x00\xff" * 5)),
    Packet(Kind.FRAMES, 3, 4, Frames(10, 2, 0, 9, b"")),
    Packet(Kind.KEYFRAME_REQUEST, 5, 6, KeyframeRequest(-1, "start")),
    Packet(Kind.STATUS, 5, 6, Status("tracking_lost", "no face for 2 s")),
]


@pytest.mark.parametrize("pkt", SAMPLES, ids=lambda p: p.kind.name)
def test_roundtrip(pkt):
    data = pack_packet(pkt)
    assert unpack_packet(data) == pkt
    w = msgpack.unpackb(data)
    assert len(w) == 5 and w[0] == 1 and w[1] == int(pkt.kind)


def _raw(*w):
    return msgpack.packb(list(w), use_bin_type=True)


@pytest.mark.parametrize("data,match", [
    (_raw(1, 2, 0, 0), "5-element"),
    (_raw(1, 9, 0, 0, {}), "kind"),
    (_raw(1, 2, -1, 0, [0, 1, 0, 0, b""]), "sequence"),
    (_raw(1, 2, 0, 2 ** 32, [0, 1, 0, 0, b""]), "timestamp"),
    (_raw(1, 2, 0, 0, [0, 0, 0, 0, b""]), "FRAMES"),
    (_raw(1, 2, 0, 0, [0, 65, 0, 0, b""]), "FRAMES"),
    (_raw(1, 2, 0, 0, [0, 2, 4, 0, b""]), "mask"),
    (_raw(1, 2, 0, 0, [0, 1, 0, 0, "text"]), "FRAMES"),
    (_raw(1, 2, 0, 0, [5, 1, 0, 5, b""]), "reference"),
    (_raw(1, 2, 0, 0, [5, 1, 1, 2, b""]), "reference"),
    (_raw(1, 2, 0, 0, [0, 1, 0, 0, b""]), "reference"),
    (_raw(1, 1, 0, 0, {"codec": 1}), "keys"),
    (_raw(1, 4, 0, 0, {"code": "bogus", "text": ""}), "unknown code"),
    (_raw(1, 2, 0, 0, [True, 1, 0, 0, b""]), "FRAMES"),
    (b"\xc1", "msgpack"),
    (_raw(1, 2, 0, 0, [0, 1, 0, 0, b""]) + b"\x00", "msgpack"),
    (b"", "bytes"),
    (b"\x00" * 2000, "bytes"),
])
def test_malformed_refused(data, match):
    with pytest.raises(CodecError, match=match):
        unpack_packet(data)


def test_other_version_is_a_version_error():
    with pytest.raises(PacketVersionError, match="version 2"):
        unpack_packet(_raw(2, 2, 0, 0, [0, 1, 0, 0, b""]))


@pytest.mark.parametrize("header", [
    b"\xdb\x7f\xff\xff\xff",          # str32 of 2 GiB
    b"\xc6\x7f\xff\xff\xff",          # bin32 of 2 GiB
    b"\xdd\x7f\xff\xff\xff",          # array32 of 2**31 elements
    b"\xdf\x7f\xff\xff\xff",          # map32
    b"\x95\x01\x02\x00\x00\x95\x00\x01\x01\x00\xc6\xff\xff\xff\xff",  # FRAMES data of 4 GiB
])
def test_huge_declared_lengths_fail_fast(header):
    with pytest.raises(CodecError):
        unpack_packet(header + b"\x00" * 16)


def test_sender_side_validation():
    with pytest.raises(CodecError):
        pack_packet(Packet(Kind.STATUS, 0, 0, Status("nonsense", "")))
