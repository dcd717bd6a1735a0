from __future__ import annotations

import numpy as np

from vsynth.codec import (
    Authenticator,
    CodecTable,
    FramesEvent,
    LossEvent,
    Receiver,
    Sender,
    StatusEvent,
    frame,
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
    s, r = Sender(table, bundle=4), Receiver(table)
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
                        (CodecTable.build("model-A", std, bitrate=900), "table_mismatch")]:
        r = Receiver(mine)
        ev = _run(Sender(other), r, track[:20])
        st = [e for e in ev if isinstance(e, StatusEvent)]
        assert st and st[0].code == code and "model" in st[0].text
        assert not _frames(ev) and r.stats["refused"] == 20


def test_frames_before_hello_wait_and_request(table, track):
    s, r = Sender(table), Receiver(table)
    s.hello()                                 # this HELLO is lost
    ev = []
    for f in track[:3]:
        for p in s.push(f):
            ev += r.feed(frame(p))
    assert not _frames(ev) and r.wants_keyframe
    (req,) = r.replies()
    for p in s.handle(req):                   # HELLO in reply
        ev += r.feed(frame(p))
    for p in s.push(track[3]):                # and a keyframe
        ev += r.feed(frame(p))
    assert list(_frames(ev)) == [3]


def test_loss_triggers_request_and_recovery(table, track):
    clock = Clock()
    s, r = Sender(table, clock=clock), Receiver(table, clock=clock)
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
    s, r = Sender(table, bundle=3, clock=clock), Receiver(table, clock=clock)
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
    r = Receiver(table)
    ev = _run(Sender(table), r, track[:30])
    assert len(_frames(ev)) == 30
    ev = _run(Sender(table), r, track[30:40])    # new session, indices restart at 0
    assert sorted(_frames(ev)) == list(range(10))
    assert any(isinstance(e, StatusEvent) and "new sender session" in e.text for e in ev)
    assert r.stats["stale"] == 0


def test_authenticated_stream_rejects_forgery_and_replay(table, track):
    s = Sender(table, auth=Authenticator(KEY, "sender"))
    r = Receiver(table, auth=Authenticator(KEY, "receiver"))
    pkts = []
    for f in track[:10]:
        pkts += s.push(f)
    ev = []
    for p in pkts:
        ev += r.feed_datagram(p)
    assert len(_frames(ev)) == 10
    for p in pkts:                                  # replay
        assert not _frames(r.feed_datagram(p))
    assert r.stats["replays"] == len(pkts)
    forged = Sender(table, auth=Authenticator(b"x" * 32, "sender"))
    ev = []
    for f in track[10:15]:
        for p in forged.push(f):
            ev += r.feed_datagram(p)
    assert not _frames(ev) and r.stats["auth_failures"] >= 5
    assert any(isinstance(e, StatusEvent) and e.code == "auth_failed" for e in ev)
    unsigned = Sender(table)
    for f in track[:3]:
        for p in unsigned.push(f):
            assert not _frames(r.feed_datagram(p))


def test_status_passes_through(table):
    s, r = Sender(table), Receiver(table)
    ev = r.feed(frame(s.status("no_camera", "camera unplugged")))
    assert ev == [StatusEvent("no_camera", "camera unplugged", remote=True)]


def test_replies_rate_limited(table):
    clock = Clock()
    r = Receiver(table, clock=clock)
    assert len(r.replies()) == 1 and r.replies() == []
    clock.t += 0.6
    assert len(r.replies()) == 1


def test_other_packet_version_reported_clearly(table, track):
    import msgpack
    r = Receiver(table)
    ev = r.feed_datagram(msgpack.packb([2, 2, 0, 0, [0, 1, 1, 0, b""]]))
    assert ev and ev[0].code == "version_mismatch" and "version 2" in ev[0].text
    ev = _run(Sender(table), r, track[:8])          # a good peer still gets through
    assert len(_frames(ev)) == 8


def test_sender_survives_garbage_replies(table):
    s = Sender(table)
    for junk in (b"", b"\x00", b"\x95\x01\x03\x00\x00\x80", bytes(range(256)), b"\xc1" * 9):
        assert s.handle(junk) == []
    assert s.stats["bad_replies"] == 5
