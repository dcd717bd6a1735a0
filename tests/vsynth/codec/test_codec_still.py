"""The fresh still on the wire: blob, pacing, reassembly, acknowledgement; HELLO's bundle."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest

from vsynth.codec import (
    PACKET_VERSION,
    Authenticator,
    Depacketiser,
    Kind,
    Packetiser,
    SessionEvent,
    StillBlob,
    StillEvent,
    pack_blob,
    unpack_blob,
)
from vsynth.codec.packet import MAX_STILL_BYTES, STILL_CHUNK, StillChunk
from vsynth.codec.still import MIN_CHUNK, StillAssembler, StillSender
from vsynth.errors import CodecError

KEY = b"s" * 32


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def _blob(n_params, size=3000, seed=0):
    rng = np.random.default_rng(seed)
    return pack_blob(StillBlob("webp", rng.normal(size=n_params).astype(np.float32),
                               rng.integers(0, 256, size, np.uint8).tobytes()))


def test_blob_round_trip_and_refusals():
    b = StillBlob("webp", np.arange(5, dtype=np.float32), b"image bytes")
    back = unpack_blob(pack_blob(b), 5)
    assert back.fmt == "webp" and back.image == b.image
    np.testing.assert_array_equal(back.params, b.params)
    data = pack_blob(b)
    for bad, match in [(data, "parameters"), (data[:-3], "msgpack"),
                       (msgpack.packb({"fmt": "png"}), "keys")]:
        with pytest.raises(CodecError, match=match):
            unpack_blob(bad, 6 if bad is data else 5)
    with pytest.raises(CodecError, match="finite"):
        unpack_blob(pack_blob(StillBlob("png", np.full(2, np.nan, np.float32), b"x")), 2)
    with pytest.raises(CodecError, match="at most"):
        pack_blob(StillBlob("png", np.zeros(1, np.float32), bytes(MAX_STILL_BYTES)))


def test_a_blobs_parameters_travel_in_half_precision_close_enough_to_place_the_head():
    pose = np.array([3.79, 0.098, 153.8, 403.7], np.float32)     # scale, rotation, pixels
    rest = np.random.default_rng(1).normal(0, 10, 124).astype(np.float32)
    b = StillBlob("av1", np.r_[pose, rest], b"picture")
    data = pack_blob(b)
    assert len(data) < 2 * b.params.size + 40                      # 2 bytes a parameter
    back = unpack_blob(data, b.params.size).params
    assert back.dtype == np.float32
    assert np.abs(back[2:4] - pose[2:4]).max() <= 0.125           # 1/8 pixel up to 512
    assert np.abs(back[:2] / pose[:2] - 1).max() <= 5e-4
    assert np.abs(back[4:] - rest).max() <= 0.02


def test_the_sender_paces_its_chunks_by_the_rate():
    data = bytes(range(256)) * 12                   # 3072 bytes
    s = StillSender(data, rate=4000.0, overhead=24, passes=1)
    t, got, times = 0.0, bytearray(), []
    while not s.done:
        c = s.due(t)
        if c is not None:
            got += c.data
            times.append(t)
        t += 0.01
    assert bytes(got) == data
    wire = len(data) + 24 * len(times)
    assert times[-1] == pytest.approx(wire * 8 / 4000.0, abs=0.1)    # the rate is kept


def test_polled_once_a_frames_packet_the_still_takes_what_the_rate_earned():
    """Polled every 240 ms (a FRAMES packet of 6 frames), a chunk carries what 240 ms of
    the rate bought: no poll waits for a whole chunk, so the rate is kept, not halved."""
    data = bytes(range(256)) * 14                   # 3584 bytes
    s = StillSender(data, rate=8000.0, overhead=24, passes=1)
    t, sizes = 0.0, []
    while not s.done:
        c = s.due(t)
        if c is not None:
            sizes.append(len(c.data))
        t += 0.24
    assert sum(sizes) == len(data) and max(sizes) <= STILL_CHUNK
    assert all(n >= MIN_CHUNK for n in sizes[:-1])
    assert t == pytest.approx((len(data) + 24 * len(sizes)) * 8 / 8000.0, abs=0.5)


def test_a_second_pass_fills_what_a_lossy_link_lost_then_the_sender_stops():
    data = bytes(np.random.default_rng(3).integers(0, 256, 2000, np.uint8))
    s, a = StillSender(data, rate=1e6, repeat_after=1.0, passes=3), StillAssembler()
    n_chunks = -(-len(data) // STILL_CHUNK)
    t, got, sent, done_at = 0.0, None, 0, None
    while not s.done:
        c = s.due(t)
        t += 0.01
        if c is None:
            continue
        sent += 1
        if sent > n_chunks or sent % 2:          # the first pass loses every other chunk
            got = a.add(c) or got
            if got is not None and done_at is None:
                done_at = sent
    assert got == data and n_chunks < done_at <= 2 * n_chunks     # the second pass filled it
    assert s.sent_passes == 3 and sent == 3 * n_chunks              # no acknowledgement


def test_the_assembler_takes_chunks_in_any_order_and_starts_over_for_a_new_still():
    data = bytes(np.random.default_rng(2).integers(0, 256, 1000, np.uint8))
    chunks = [StillChunk(7, len(data), o, data[o:o + 224]) for o in range(0, 1000, 224)]
    a = StillAssembler()
    assert a.add(chunks[2]) is None and a.add(chunks[2]) is None          # a repeat
    assert a.add(StillChunk(8, 500, 0, b"x" * 224)) is None               # another still
    for c in chunks[::-1]:
        if c is not chunks[2]:
            assert a.add(c) is None          # chunk 2 went with the start over
    assert a.add(chunks[2]) == data
    assert a.add(chunks[0]) is None           # a completed still is not reported again


def test_a_still_crosses_an_authenticated_link_once_and_is_acknowledged(table):
    clock = Clock()
    s = Packetiser(table, auth=Authenticator(KEY, "sender"), bundle=6, clock=clock,
                   still_rate=8000.0)
    r = Depacketiser(table, auth=Authenticator(KEY, "receiver"), clock=clock)
    blob = _blob(table.n_params)
    events, stills = [], 0
    x = table.mean + np.zeros((200, table.n_params), np.float32)
    for i, f in enumerate(x):
        clock.t += 0.04
        out = s.push(f)
        if i == 10:
            s.send_still(blob)
        out += s.poll()
        for p in out:
            stills += p[0] == ((PACKET_VERSION << 4) | Kind.STILL)
            evs = r.feed_datagram(p, "tx")
            for c, _ in r.challenges():
                out2 = s.handle(c)
                for q in out2:
                    evs += r.feed_datagram(q, "tx")
            events += evs
        for rep in r.replies():
            s.handle(rep)
    got = [e for e in events if isinstance(e, StillEvent)]
    assert len(got) == 1 and got[0].blob == blob
    assert s.still.acked and s.stats["stills_acked"] == 1
    assert s.still.sent_passes == 1 and stills >= -(-len(blob) // STILL_CHUNK)  # one pass
    assert r.stats["still_bytes"] == s.stats["still_bytes"] > len(blob)
    sessions = [e for e in events if isinstance(e, SessionEvent)]
    assert sessions and sessions[0].bundle == 6 and sessions[0].fps == table.fps
