from __future__ import annotations

import numpy as np

from vsynth.codec import PlayoutBuffer, PlayoutState

P = 3
MEAN = np.zeros(P, np.float32)


def _f(i):
    return np.full(P, float(i), np.float32)


def test_start_needs_depth_then_plays_in_order():
    b = PlayoutBuffer(MEAN, depth=2)
    b.push(0, _f(0))
    assert b.pop()[1] == PlayoutState.STARTING
    b.push(1, _f(1))
    f, s = b.pop()
    assert s == PlayoutState.GOOD and f[0] == 0


def test_interpolates_a_lost_frame():
    b = PlayoutBuffer(MEAN, depth=2)
    b.push(0, _f(0))
    b.push(1, _f(1))
    assert b.pop()[1] == PlayoutState.GOOD
    assert b.pop()[1] == PlayoutState.GOOD
    b.push(3, _f(3))                    # frame 2 lost
    b.push(4, _f(4))
    f, s = b.pop()
    assert s == PlayoutState.INTERPOLATED and f[0] == 2.0
    f, s = b.pop()
    assert s == PlayoutState.GOOD and f[0] == 3.0


def test_outage_holds_decays_then_link_lost_then_resumes():
    b = PlayoutBuffer(MEAN + 0, depth=1, hold=3, decay=4, lost_after=10)
    b.push(0, _f(8))
    assert b.pop()[1] == PlayoutState.GOOD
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
    f, s = b.pop()
    assert s == PlayoutState.GOOD and f[0] == 5.0


def test_bad_pushes_ignored_and_memory_bounded():
    b = PlayoutBuffer(MEAN, depth=2, max_frames=16)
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
    b = PlayoutBuffer(MEAN, depth=1)
    for i in range(200):
        b.push(i, _f(i))
        b.pop()
    b.push(0, _f(0.5))
    f, s = b.pop()
    assert s == PlayoutState.GOOD and f[0] == 0.5 and b.stats["restarts"] == 1


def test_refills_to_depth_after_an_outage_then_interpolates_single_losses():
    b = PlayoutBuffer(MEAN, depth=2, hold=2, decay=2)
    b.push(0, _f(0))
    b.push(1, _f(1))
    b.pop()
    b.pop()
    for _ in range(10):
        b.pop()                                    # outage
    b.push(20, _f(20))
    assert b.pop()[1] != PlayoutState.GOOD         # one frame is not depth 2 yet
    b.push(21, _f(21))
    f, s = b.pop()
    assert s == PlayoutState.GOOD and f[0] == 20
    b.push(22, _f(22))                             # steady state again: frame k-1 shown
    assert b.pop()[0][0] == 21
    b.push(24, _f(24))                             # 23 lost
    f, s = b.pop()
    assert s == PlayoutState.GOOD and f[0] == 22
    b.push(25, _f(25))
    f, s = b.pop()
    assert s == PlayoutState.INTERPOLATED and f[0] == 23
