from __future__ import annotations

import numpy as np

from vsynth.codec import (
    PACKET_VERSION,
    Authenticator,
    CodecTable,
    Depacketiser,
    FramesEvent,
    LossEvent,
    Packetiser,
    StatusEvent,
    TableSettings,
    frame,
    unpack_packet,
)

KEY = b"k" * 32


class Clock:
    def __init__(self):
        self.t = 1000.0

    def __call__(self):
        return self.t


def _run(sender, receiver, x, drop=()):
    """Push frames; deliver packets except those whose index is in ``drop``."""
    events, n = [], 0
    for f in x:
        for p in sender.push(f):
            if n not in drop:
                events += receiver.feed(frame(p))
            n += 1
        for r in receiver.replies():
            for p in sender.handle(r):
                events += receiver.feed(frame(p))
    for p in sender.flush():
        events += receiver.feed(frame(p))
    return events


def _frames(events):
    return {e.first_index + i: f for e in events if isinstance(e, FramesEvent)
            for i, f in enumerate(e.frames)}


def test_lossless_end_to_end_identical(table, track):
    s, r = Packetiser(table, bundle=4), Depacketiser(table)
    refs = {}
    events = []
    for i, f in enumerate(track):
        for p in s.push(f):
            events += r.feed(frame(p))
            if hasattr(s, "last_decoded") and i % 4 == 3:
                for j, g in enumerate(s.last_decoded):
                    refs[i - 3 + j] = g
    got = _frames(events)
    assert len(got) == len(track) and all(np.array_equal(got[k], refs[k]) for k in refs)
    assert r.stats["internal_errors"] == 0 and r.stats["lost_frames"] == 0


def test_model_and_table_mismatch_refused_with_clear_status(std, track):
    mine = CodecTable.build("model-A", std)
    for other, code in [(CodecTable.build("model-B", std), "model_mismatch"),
                        (CodecTable.build("model-A", std, TableSettings(bitrate=900)),
                         "table_mismatch")]:
        r = Depacketiser(mine)
        ev = _run(Packetiser(other, bundle=1), r, track[:20])
        st = [e for e in ev if isinstance(e, StatusEvent)]
        assert st and st[0].code == code and "model" in st[0].text
        assert not _frames(ev) and r.stats["refused"] == 20


def test_frames_before_hello_wait_and_request(table, track):
    s, r = Packetiser(table, bundle=1), Depacketiser(table)
    s.hello()                                 # this HELLO is lost
    ev = []
    for f in track[:3]:
        for p in s.push(f):
            ev += r.feed(frame(p))
    assert not _frames(ev) and r.wants_keyframe
    (challenge,) = r.replies()                # frames of an unknown session: a HELLO?
    for p in s.handle(challenge):             # HELLO in reply (only that)
        ev += r.feed(frame(p))
    assert s.stats["hello_requests"] == 1 and s.handle(challenge) == []   # once a holdoff
    (request,) = r.replies()                  # the session is known: a keyframe, please
    assert s.handle(request) == []
    for p in s.push(track[3]):                # and a keyframe
        ev += r.feed(frame(p))
    assert list(_frames(ev)) == [3]


def test_loss_triggers_request_and_recovery(table, track):
    clock = Clock()
    s, r = Packetiser(table, bundle=1, clock=clock), Depacketiser(table, clock=clock)
    ev = _run(s, r, track[:60], drop={5})     # packet 5 = frame 4 (packet 0 is HELLO)
    losses = [e for e in ev if isinstance(e, LossEvent)]
    assert losses and losses[0].expected == 4
    got = _frames(ev)
    assert 4 not in got and 5 not in got       # delta after the gap: undecodable
    assert max(got) == 59 and s.stats["keyframe_requests"] == 1
    assert r.stats["undecodable"] == 1
    assert s.stats["recoveries"] == 1          # answered by a recovery bundle, no keyframe
    assert sorted(got) == [i for i in range(60) if i not in (4, 5)]


def test_recovery_bundle_decodes_identically(table, track):
    clock = Clock()
    s, r = Packetiser(table, bundle=3, clock=clock), Depacketiser(table, clock=clock)
    events, refs, sent = [], {}, 0
    for f in track[:90]:
        clock.t += 0.04
        for p in s.push(f):
            sent += 1
            if s.last_decoded is not None:
                for j, g in enumerate(s.last_decoded):
                    refs[s.last_first_index + j] = g
            if sent not in (6, 7, 15):        # lose a few FRAMES packets
                events += r.feed(frame(p))
        for q in r.replies():
            for p in s.handle(q):
                events += r.feed(frame(p))
    got = _frames(events)
    assert s.stats["recoveries"] >= 2 and r.stats["lost_frames"] >= 9
    assert all(np.array_equal(got[k], refs[k]) for k in got)
    assert len(got) >= 90 - 9 - 2 * 3


def test_sender_restart_is_followed(table, track):
    r = Depacketiser(table)
    ev = _run(Packetiser(table, bundle=1), r, track[:30])
    assert len(_frames(ev)) == 30
    ev = _run(Packetiser(table, bundle=1), r, track[30:40])    # new session, indices from 0
    assert sorted(_frames(ev)) == list(range(10))
    assert any(isinstance(e, StatusEvent) and "new sender session" in e.text for e in ev)
    assert r.stats["stale"] == 0


def _auth_pair(table, clock=None, **kw):
    clock = clock or Clock()
    return (Packetiser(table, auth=Authenticator(KEY, "sender"), clock=clock, **kw),
            Depacketiser(table, auth=Authenticator(KEY, "receiver"), clock=clock))


def _exchange(s, r, packets, source=None):
    """Deliver ``packets`` to ``r`` and its replies (challenges too) back, until quiet."""
    ev = []
    while packets:
        nxt = []
        for p in packets:
            ev += r.feed_datagram(p, source)
        for q in r.replies() + [c for c, _ in r.challenges()]:
            nxt += s.handle(q)
        packets = nxt
    return ev


def test_authenticated_session_needs_the_receivers_challenge(table, track):
    s, r = _auth_pair(table, bundle=2)
    first = [p for f in track[:4] for p in s.push(f)]   # HELLO (no nonce) + 2 FRAMES
    for p in first:
        assert r.feed_datagram(p, "A") == []
    assert r.session is None and r.reply_to is None
    # rate-limited per source: one to the HELLO (its session), one for the FRAMES
    (challenge, to), (probe, _) = r.challenges()
    assert to == "A" and r.stats["challenges_suppressed"] == 1
    assert unpack_packet(challenge[:-16]).payload.session == s.session
    assert unpack_packet(probe[:-16]).payload.session == 0
    ev = _exchange(s, r, s.handle(challenge), "A")       # HELLO echoing the nonce
    assert s.handle(challenge) == []                     # answered once: a newer HELLO
    assert r.session == s.session and r.reply_to == "A"
    ev += _exchange(s, r, [p for f in track[4:10] for p in s.push(f)], "A")
    assert sorted(_frames(ev)) == list(range(4, 10))     # from the keyframe on


def test_authenticated_stream_rejects_forgery_and_replay(table, track):
    s, r = _auth_pair(table, bundle=1)
    pkts = []
    ev = []
    for f in track[:10]:
        out = s.push(f)
        pkts += out
        ev += _exchange(s, r, out)
    assert len(_frames(ev)) >= 9
    n = r.stats["replays"]
    for p in pkts:                                  # replay
        assert not _frames(r.feed_datagram(p))
    assert r.stats["replays"] - n >= 9
    forged = Packetiser(table, auth=Authenticator(b"x" * 32, "sender"), bundle=1)
    ev = []
    for f in track[10:15]:
        for p in forged.push(f):
            ev += r.feed_datagram(p)
    assert not _frames(ev) and r.stats["auth_failures"] >= 5
    assert any(isinstance(e, StatusEvent) and e.code == "auth_failed" for e in ev)
    unsigned = Packetiser(table, bundle=1)
    for f in track[:3]:
        for p in unsigned.push(f):
            assert not _frames(r.feed_datagram(p))


def test_replay_to_a_restarted_receiver_is_refused(table, track):
    clock = Clock()
    s, r = _auth_pair(table, clock, bundle=2)
    recorded = []
    for f in track[:20]:
        out = s.push(f)
        recorded += out
        _exchange(s, r, out)
    recorded += s.handle(r.replies()[0]) if r.replies() else []
    fresh = Depacketiser(table, auth=Authenticator(KEY, "receiver"), clock=clock)
    ev = []
    for p in recorded:                               # every packet the link carried
        ev += fresh.feed_datagram(p, "attacker")
    assert not _frames(ev) and fresh.session is None and fresh.reply_to is None


def test_restarted_sender_with_any_clock_recovers_at_once(table, track):
    clock, box = Clock(), Clock()
    s, r = _auth_pair(table, clock, bundle=2)
    s.clock = box
    for f in track[:20]:
        clock.t += 0.04
        box.t += 0.04
        _exchange(s, r, s.push(f))
    box.t -= 60.0                                     # the box's clock stepped back
    s2 = Packetiser(table, auth=Authenticator(KEY, "sender"), clock=box, bundle=2)
    ev = []
    for f in track[20:30]:
        clock.t += 0.04
        box.t += 0.04
        ev += _exchange(s2, r, s2.push(f))
    assert r.session == s2.session and len(_frames(ev)) >= 8


def test_status_passes_through(table):
    s, r = Packetiser(table), Depacketiser(table)
    r.feed(frame(s.hello()))
    ev = r.feed(frame(s.status("no_camera", "camera unplugged\nforged")))
    assert ev == [StatusEvent("no_camera", "camera unplugged\\nforged", remote=True)]


def test_replies_rate_limited(table):
    clock = Clock()
    s, r = Packetiser(table), Depacketiser(table, clock=clock)
    r.feed_datagram(s.hello())
    assert len(r.replies()) == 1 and r.replies() == []
    clock.t += 0.6
    assert len(r.replies()) == 1


def test_other_packet_version_reported_clearly(table, track):
    import msgpack
    r = Depacketiser(table)
    other = PACKET_VERSION + 1
    ev = r.feed_datagram(bytes(((other << 4) | 4, 0)) + msgpack.packb({"code": "ok",
                                                                        "text": ""}))
    assert ev and ev[0].code == "version_mismatch" and f"version {other}" in ev[0].text
    ev = _run(Packetiser(table, bundle=1), r, track[:8])   # a good peer still gets through
    assert len(_frames(ev)) == 8


def test_sender_survives_garbage_replies(table):
    s = Packetiser(table)
    for junk in (b"", b"\x00", b"\x95\x01\x03\x00\x00\x80", bytes(range(256)), b"\xc1" * 9,
                 bytes(((PACKET_VERSION << 4) | 5, 0)) + b"\x81"):
        assert s.handle(junk) == []
    assert s.stats["bad_replies"] == 6


def test_frames_carry_the_timestamp_of_their_last_frame(table, track):
    """``push(frame, timestamp)``: the FRAMES packet is stamped with its last frame's
    capture time, not the time it is coded; without a timestamp, with the clock's."""
    clock = Clock()
    s = Packetiser(table, bundle=2, clock=clock, timestamps=True)
    r = Depacketiser(table, clock=clock)
    ev = []
    for i, f in enumerate(track[:4]):
        for p in s.push(f, timestamp=990.0 + i * 0.04):      # camera time, 10 s ago
            ev += r.feed(frame(p))
    clock.t += 0.5
    for p in s.push(track[4]) + s.flush():
        ev += r.feed(frame(p))
    stamps = [e.timestamp_ms for e in ev if isinstance(e, FramesEvent)]
    assert stamps == [990_040, 990_120, 1_000_500]


def test_a_cut_ends_the_bundle_and_the_next_one_starts_with_a_keyframe(std, track):
    table = CodecTable.build("test-model-1", std, TableSettings(keyframe_interval=1000))
    x = np.concatenate([track[:15], track[200:215] + 2.0 * std])     # a cut at frame 15
    s = Packetiser(table, bundle=6, jump_scale=0.2 * std)
    r = Depacketiser(table)
    events = _run(s, r, x)
    bundles = [(e.first_index, len(e.frames)) for e in events if isinstance(e, FramesEvent)]
    assert bundles == [(0, 6), (6, 6), (12, 3), (15, 6), (21, 6), (27, 3)]
    assert s.stats["jumps"] == 1 and len(_frames(events)) == 30
    keys = [unpack_packet(p).payload.keymask for p in _packets_of(table, x, 0.2 * std)]
    assert keys == [1, 0, 0, 1, 0, 0]
    # without a scale to measure jumps by, bundles are never split
    plain = Packetiser(table, bundle=6)
    assert [len(e.frames) for e in _run(plain, Depacketiser(table), x)
            if isinstance(e, FramesEvent)] == [6] * 5


def _packets_of(table, x, scale):
    """The FRAMES packets (unauthenticated) a sender makes of ``x``."""
    s = Packetiser(table, bundle=6, jump_scale=scale)
    out = [p for f in x for p in s.push(f)] + s.flush()
    return [p for p in out if p[0] & 0x80]


def test_motion_too_large_for_one_packet_goes_as_shorter_bundles():
    """64 coordinates swinging over their whole range at fine steps: the bundles are split
    so that no packet outgrows MAX_PACKET, and the receiver decodes every frame the sender
    coded."""
    from tools.harness.synthetic import smooth_trajectory
    from vsynth.codec import MAX_PACKET
    table = CodecTable.build("m", np.ones(64), TableSettings(bitrate=20000.0))
    x = table.mean + smooth_trajectory(table.clip / 2, 120, seed=5)
    s, r = Packetiser(table, auth=Authenticator(KEY, "sender"), bundle=8), \
        Depacketiser(table, auth=Authenticator(KEY, "receiver"))
    sizes, refs, events = [], {}, []
    for f in x:
        for p in s.push(f):
            sizes.append(len(p))
            events += r.feed(frame(p))
        if s.last_decoded is not None:
            refs.update({s.last_first_index + j: g for j, g in enumerate(s.last_decoded)})
        for q in r.replies():
            for p in s.handle(q):
                events += r.feed(frame(p))
    got = _frames(events)
    bundles = [len(e.frames) for e in events if isinstance(e, FramesEvent)]
    assert max(sizes) <= MAX_PACKET and len(bundles) > len(x) / 8 and min(bundles) < 8
    assert set(got) == set(refs) and len(got) >= 110
    assert all(np.array_equal(got[i], refs[i]) for i in got)
