from __future__ import annotations

import msgpack
import pytest

from vsynth.codec import (
    PACKET_VERSION,
    Challenge,
    Frames,
    Hello,
    KeyframeRequest,
    Kind,
    Packet,
    PacketVersionError,
    Status,
    pack_packet,
    sanitise,
    unpack_packet,
)
from vsynth.codec.packet import MAX_STILL_BYTES, STILL_CHUNK, StillAck, StillChunk, nearest_index
from vsynth.errors import CodecError

SAMPLES = [
    Packet(Kind.HELLO, 0, Hello(1, "model-a", b"\x01" * 8, 25.0, 25, 2 ** 64 - 1,
                                b"\x02" * 8, 12345, 6)),
    Packet(Kind.FRAMES, 10, Frames(10, 4, 1, 0, b"\x00\xff" * 5), 65535),
    Packet(Kind.FRAMES, 200, Frames(200, 8, 0, 9, b"")),
    Packet(Kind.KEYFRAME_REQUEST, 300, KeyframeRequest(-1, "start")),
    Packet(Kind.STATUS, 5, Status("tracking_lost", "no face for 2 s")),
    Packet(Kind.CHALLENGE, 0, Challenge(b"\x07" * 8)),
    Packet(Kind.CHALLENGE, 5, Challenge(b"\x07" * 8, 2**64 - 1)),
    Packet(Kind.STILL, 7, StillChunk(2 ** 32 - 1, 3000, 2800, b"\x05" * 200)),
    Packet(Kind.STILL_ACK, 8, StillAck(12)),
]
V = PACKET_VERSION << 4


@pytest.mark.parametrize("pkt", SAMPLES, ids=lambda p: p.kind.name)
def test_roundtrip(pkt):
    data = pack_packet(pkt)
    assert unpack_packet(data, pkt.seq if pkt.kind == Kind.FRAMES else None) == pkt


def test_frames_header_is_two_bytes():
    data = pack_packet(Packet(Kind.FRAMES, 1000, Frames(1000, 6, 0, 0, b"abc")))
    assert data == bytes((0x80 | 5, 1000 & 0xFF)) + b"abc"
    # the receiver reconstructs the full index from its expectation (up to +-127 away)
    for expected in (1000, 900, 1127):
        assert unpack_packet(data, expected).seq == 1000


def test_nearest_index():
    assert nearest_index(5, 10) == 5 and nearest_index(2, 250) == 258
    assert nearest_index(250, 3) == 250 and nearest_index(0, 0) == 0


def _ctl(kind, payload, version=PACKET_VERSION, seq=0):
    return bytes(((version << 4) | kind, seq)) + msgpack.packb(payload, use_bin_type=True)


@pytest.mark.parametrize("data,match", [
    (_ctl(9, {}), "kind"),
    (bytes((0x90, 0)), "reserved"),
    (bytes((0x88, 0)), "varint"),                    # back-reference flag, no varint
    (bytes((0xC8, 5, 1)), "reference"),              # a keyframe with a back-reference
    (bytes((0x88, 2, 5)), "reference"),              # reference before frame 0
    (bytes((0xA0, 0, 1)), "timestamp"),
    (bytes((V | 1, 0, 1)), "HELLO header"),
    (bytes((V | 1,)) + bytes(8) + _ctl(1, [1, "m"])[1:], "array of 8"),
    (_ctl(4, {"code": "bogus", "text": ""}), "unknown code"),
    (_ctl(4, {"code": "ok"}), "keys"),
    (_ctl(3, {"last": -2, "why": ""}), "last"),
    (_ctl(5, {"nonce": b"short", "session": 1}), "bytes"),
    (_ctl(5, {"nonce": b"x" * 8}), "session"),
    (bytes((V | 4, 0, 0xC1)), "msgpack"),
    (_ctl(4, {"code": "ok", "text": ""}) + b"\x00", "msgpack"),
    (bytes((V | 4, 0x80)), "varint"),
    (_ctl(6, [1, 100, 90, b"x" * 11]), "beyond"),                 # a chunk past the end
    (_ctl(6, [1, MAX_STILL_BYTES + 1, 0, b"x"]), "total"),
    (_ctl(6, [1, 4000, 0, b"x" * (STILL_CHUNK + 1)]), "data"),
    (_ctl(6, {"id": 1}), "array of 4"),
    (_ctl(7, {"id": -1}), "id"),
    (b"", "bytes"),
    (b"\x80", "bytes"),
    (b"\x80" * 2000, "bytes"),
])
def test_malformed_refused(data, match):
    with pytest.raises(CodecError, match=match):
        unpack_packet(data)


def test_other_versions_are_version_errors():
    with pytest.raises(PacketVersionError, match=f"version {PACKET_VERSION + 1}"):
        unpack_packet(_ctl(4, {"code": "ok", "text": ""}, version=PACKET_VERSION + 1))
    old = msgpack.packb([1, 2, 0, 0, [0, 1, 1, 0, b""]])      # a version-1 packet
    with pytest.raises(PacketVersionError, match="version 1"):
        unpack_packet(old)


@pytest.mark.parametrize("body", [
    b"\xdb\x7f\xff\xff\xff",          # str32 of 2 GiB
    b"\xc6\x7f\xff\xff\xff",          # bin32 of 2 GiB
    b"\xdd\x7f\xff\xff\xff",          # array32 of 2**31 elements
    b"\xdf\x7f\xff\xff\xff",          # map32
])
def test_huge_declared_lengths_fail_fast(body):
    with pytest.raises(CodecError):
        unpack_packet(bytes((V | 4, 0)) + body + b"\x00" * 16)


def test_sender_side_validation():
    with pytest.raises(CodecError):
        pack_packet(Packet(Kind.STATUS, 0, Status("nonsense", "")))
    with pytest.raises(CodecError):
        pack_packet(Packet(Kind.FRAMES, 0, Frames(0, 9, 0, 0, b"")))   # > 8 frames


def test_status_text_from_the_wire_is_sanitised():
    evil = "ok\nvsynth.receive: ERROR: forged line\x1b[2J\r\x00"
    pkt = unpack_packet(pack_packet(Packet(Kind.STATUS, 1, Status("ok", evil))))
    assert pkt.payload.text == sanitise(evil)
    assert pkt.payload.text.isprintable() and "\\n" in pkt.payload.text
    assert "\\x1b" in pkt.payload.text and "\\x00" in pkt.payload.text
