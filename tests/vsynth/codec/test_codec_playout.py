from __future__ import annotations

import numpy as np
import pytest

from vsynth.codec import PlayoutBuffer, PlayoutState
from vsynth.codec.playout import MIN_MARGIN, PlayoutDepthError

P = 3
MEAN = np.zeros(P, np.float32)
FPS = 25.0
GOOD = PlayoutState.GOOD


def _f(i):
    return np.full(P, float(i), np.float32)


def _stream(b: PlayoutBuffer, bundle: int, ticks: int, lost=(), jitter=None, seed=0):
    """Play a sender of ``bundle`` frames a packet into ``b``: packet k (frames
    bundle*k ..) arrives just after its last frame was taken, plus ``jitter`` (s, random
    up to it); one pop a tick. Returns the states and the frame values shown."""
    rng = np.random.default_rng(seed)
    states, shown, arrivals = [], [], []
    for k in range(ticks // bundle + 1):
        if k not in lost:
            t = ((k + 1) * bundle - 1) / FPS + 0.002 + (rng.uniform(0, jitter) if jitter
                                                         else 0.0)
            arrivals.append((t, k))
    arrivals.sort()
    for tick in range(ticks):
        now = tick / FPS
        while arrivals and arrivals[0][0] <= now:
            t, k = arrivals.pop(0)
            b.push(k * bundle, np.stack([_f(k * bundle + i) for i in range(bundle)]), t)
        f, s = b.pop()
        states.append(s)
        shown.append(float(f[0]))
    return states, shown


def _after_first_good(states, shown):
    i = states.index(GOOD)
    return states[i:], shown[i:]


@pytest.mark.parametrize("bundle", [1, 6])
def test_a_perfect_link_plays_every_frame_once_in_order(bundle):
    """HELLO's bundle sizes the buffer: at the shipped bundle and at one frame a packet,
    nothing is held, repeated, skipped or late after the first frame shown."""
    b = PlayoutBuffer(MEAN, FPS)
    b.configure(bundle)
    assert b.depth == bundle + MIN_MARGIN
    states, shown = _after_first_good(*_stream(b, bundle, 300))
    assert set(states) == {GOOD}
    assert shown == list(range(int(shown[0]), int(shown[0]) + len(shown)))
    assert b.stats["late"] == 0 and b.stats["dropped"] == 0


def test_playback_starts_a_margin_after_the_first_packet():
    b = PlayoutBuffer(MEAN, FPS, bundle=6)
    states, _ = _stream(b, 6, 20)
    first = states.index(GOOD)
    # the first packet arrives after tick 5; MIN_MARGIN ticks later the first frame shows
    assert first == 5 + MIN_MARGIN + 1
    assert states[:first] == [PlayoutState.STARTING] * first


def test_a_buffer_sized_for_one_frame_fails_on_bundles():
    """Without the bundle from HELLO a buffer sized for one frame a packet holds and jerks
    -- what a fixed depth of 2 did with the shipped bundle of 6."""
    b = PlayoutBuffer(MEAN, FPS, depth=2)
    states, _ = _after_first_good(*_stream(b, 6, 120)[0:2])
    assert states.count(GOOD) < 0.8 * len(states)


def test_a_fixed_depth_that_cannot_hold_a_bundle_is_refused():
    b = PlayoutBuffer(MEAN, FPS, depth=4)
    b.configure(3)
    assert b.depth == 4
    with pytest.raises(PlayoutDepthError, match="at least 7"):
        b.configure(6)


def test_jitter_raises_the_margin_then_plays_clean():
    b = PlayoutBuffer(MEAN, FPS, bundle=4)
    states, _ = _after_first_good(*_stream(b, 4, 600, jitter=0.15, seed=3))
    assert b.margin > MIN_MARGIN
    assert states[-200:].count(GOOD) == 200        # once the margin has grown


def test_a_lost_packet_is_interpolated_when_the_next_one_comes_in_time():
    b = PlayoutBuffer(MEAN, FPS, bundle=2, depth=6)          # 4 frames of margin
    states, shown = _after_first_good(*_stream(b, 2, 40, lost={6}))
    gap = [i for i, s in enumerate(states) if s != GOOD]
    assert [states[i] for i in gap] == [PlayoutState.INTERPOLATED] * 2
    assert [shown[i] for i in gap] == pytest.approx([12.0, 13.0])


def test_a_late_frame_is_held_for_not_skipped():
    b = PlayoutBuffer(MEAN, FPS, bundle=1)
    for i in range(10):
        b.push(i, _f(i))
    while b.pop()[0][0] != 9:
        pass
    f, s = b.pop()                              # frame 10 is late
    assert s == PlayoutState.HELD and f[0] == 9
    b.push(10, _f(10))
    f, s = b.pop()
    assert s == GOOD and f[0] == 10 and b.stats["late"] == 0


def test_outage_holds_decays_then_link_lost_then_resumes():
    b = PlayoutBuffer(MEAN + 0, FPS, depth=2, hold=3, decay=4, lost_after=10)
    b.push(0, _f(8))
    b.push(1, _f(8))
    assert b.pop()[1] == GOOD and b.pop()[1] == GOOD
    states, vals = [], []
    for _ in range(12):
        f, s = b.pop()
        states.append(s)
        vals.append(float(f[0]))
    assert states[:3] == [PlayoutState.HELD] * 3 and vals[:3] == [8.0] * 3
    assert states[3:7] == [PlayoutState.DECAYING] * 4
    assert all(a >= c for a, c in zip(vals[2:7], vals[3:8], strict=True)) and vals[6] == 0.0
    assert states[-1] == PlayoutState.LINK_LOST and vals[-1] == 0.0
    b.push(40, _f(5))
    b.push(41, _f(6))
    f, s = b.pop()
    assert s == GOOD and f[0] == 5.0


def test_bad_pushes_ignored_and_memory_bounded():
    b = PlayoutBuffer(MEAN, FPS, depth=2, max_frames=16)
    for bad in [(0, np.zeros(P + 1)), (-1, _f(0)), ("x", _f(0)), (0, np.array([np.nan] * P)),
                (0, np.zeros((0, P))), (0, object())]:
        b.push(*bad)
    assert b.stats["rejected"] == 6
    for i in range(1000):
        b.push(i * 7, _f(i))
    assert b.state_frames <= 16
    for _ in range(50):
        b.pop()
    assert b.state_frames <= b.depth + b.slack


def test_sender_restart_starts_over():
    b = PlayoutBuffer(MEAN, FPS, depth=2)
    for i in range(200):
        b.push(i, _f(i))
        b.pop()
    b.push(0, _f(0.5))
    b.push(1, _f(0.5))
    f, s = b.pop()
    assert s == GOOD and f[0] == 0.5 and b.stats["restarts"] == 1
