"""Receiver-side concealment: a small playout buffer paced by the display clock.

Decoded frames are :meth:`PlayoutBuffer.push`-ed as they arrive; the display calls
:meth:`PlayoutBuffer.pop` once a frame period and always gets a frame and a
:class:`PlayoutState`:

===============  ====================================================================
GOOD             the frame as decoded
INTERPOLATED     a lost frame, linearly interpolated between its decoded neighbours
                 (when a later frame is buffered in time and the gap is at most
                 ``max_interp`` frames; the first missing frame may have been HELD)
HELD             the outage has begun: the last frame is repeated (``hold`` ticks)
DECAYING         then it moves smoothly to the mean face (``decay`` ticks)
LINK_LOST        nothing for ``lost_after`` ticks: the mean face; show "link lost"
STARTING         nothing received yet: the mean face
===============  ====================================================================

Playback starts once ``depth`` frames are buffered (default 2: one lost frame can be
interpolated at the cost of one frame of latency; with bundles of ``B`` frames per packet
use ``depth >= B + 1``).  When frames arrive after a longer outage, playback resumes from
them once ``depth`` frames are buffered again (the outage output continues meanwhile).  The
buffer holds at most ``max_frames`` frames; beyond ``depth + slack`` the oldest are dropped
so latency does not grow.  Nothing here raises on odd input: bad pushes are counted in
``stats["rejected"]`` and ignored.
"""

from __future__ import annotations

from enum import StrEnum

import numpy as np

__all__ = ["PlayoutState", "PlayoutBuffer"]


class PlayoutState(StrEnum):
    STARTING = "starting"
    GOOD = "good"
    INTERPOLATED = "interpolated"
    HELD = "held"
    DECAYING = "decaying"
    LINK_LOST = "link_lost"


class PlayoutBuffer:
    """Jitter buffer with loss concealment.

    Parameters
    ----------
    mean : ndarray, shape (n_params,)
        The mean face (decay target).
    depth : int
        Frames buffered before playback starts (and kept as the target latency).
    max_interp : int
        Longest run of missing frames bridged by interpolation.
    hold : int
        Ticks to repeat the last frame when nothing newer is buffered.
    decay : int
        Ticks over which the held frame moves to the mean.
    lost_after : int
        Ticks without any frame before the state is LINK_LOST.
    slack : int
        Extra frames tolerated above ``depth`` before the oldest are dropped.
    max_frames : int
        Hard bound on buffered frames.
    """

    #: A frame numbered this far behind playback means the sender restarted: the buffer
    #: starts over (instead of discarding everything as late).
    RESTART_GAP = 50

    def __init__(self, mean: np.ndarray, depth: int = 2, max_interp: int = 3, hold: int = 5,
                 decay: int = 20, lost_after: int = 50, slack: int = 4,
                 max_frames: int = 256) -> None:
        self.mean = np.asarray(mean, dtype=np.float32).reshape(-1).copy()
        self.n_params = self.mean.size
        self.depth = max(1, int(depth))
        self.max_interp = max(0, int(max_interp))
        self.hold, self.decay, self.lost_after = int(hold), max(1, int(decay)), int(lost_after)
        self.slack, self.max_frames = int(slack), int(max_frames)
        self.reset()
        self.stats = {"pushed": 0, "rejected": 0, "late": 0, "dropped": 0, "restarts": 0,
                      **{s.value: 0 for s in PlayoutState}}

    def reset(self) -> None:
        """Forget everything buffered and played (e.g. a new sender session)."""
        self._buf: dict[int, np.ndarray] = {}
        self._play: int | None = None       # index of the next frame to show
        self._last: np.ndarray | None = None
        self._last_index: int | None = None
        self._outage = 0                   # ticks since the last GOOD/INTERPOLATED

    @property
    def state_frames(self) -> int:
        """Frames currently buffered."""
        return len(self._buf)

    def push(self, first_index: int, frames: np.ndarray) -> None:
        """Add decoded frames (n, n_params) numbered from ``first_index``."""
        try:
            f = np.asarray(frames, dtype=np.float32)
            if f.ndim == 1:
                f = f[None, :]
            ok = (f.ndim == 2 and f.shape[1] == self.n_params and 0 < f.shape[0] <= 64
                  and isinstance(first_index, (int, np.integer)) and first_index >= 0
                  and bool(np.all(np.isfinite(f))))
        except (TypeError, ValueError):
            ok = False
        if not ok:
            self.stats["rejected"] += 1
            return
        if self._play is not None and int(first_index) < self._play - self.RESTART_GAP:
            self.reset()
            self.stats["restarts"] += 1
        for i in range(f.shape[0]):
            idx = int(first_index) + i
            if self._play is not None and idx < self._play:
                self.stats["late"] += 1
                continue
            self._buf[idx] = f[i].copy()
            self.stats["pushed"] += 1
        while len(self._buf) > self.max_frames:
            del self._buf[min(self._buf)]
            self.stats["dropped"] += 1

    def pop(self) -> tuple[np.ndarray, PlayoutState]:
        """The frame to show now (n_params,) float32 and its state; call once a tick."""
        frame, state = self._pop()
        self.stats[state.value] += 1
        return frame.astype(np.float32, copy=True), state

    def _pop(self) -> tuple[np.ndarray, PlayoutState]:
        if self._play is None:
            if len(self._buf) < self.depth:
                return self.mean, PlayoutState.STARTING
            self._play = min(self._buf)
        # Bound latency: drop the oldest frames beyond depth + slack.
        while len(self._buf) > self.depth + self.slack:
            k = min(self._buf)
            del self._buf[k]
            self.stats["dropped"] += 1
            self._play = max(self._play, k + 1)
        idx = self._play
        if idx in self._buf:
            return self._good(idx)
        later = [k for k in self._buf if k > idx]
        if later:
            nxt = min(later)
            # A short gap (possibly already bridged by a held frame or two) is interpolated
            # so timing is kept; a long one is skipped.
            gap_ok = (self._last is not None and self._last_index is not None
                      and nxt - self._last_index - 1 <= self.max_interp)
            if gap_ok:
                a, b = self._last_index, nxt
                w = (idx - a) / (b - a)
                self._play = idx + 1
                self._outage = 0
                return ((1 - w) * self._last + w * self._buf[nxt]).astype(np.float32), \
                    PlayoutState.INTERPOLATED
            if len(self._buf) >= self.depth or self._last is None:
                # Frames are back after an outage and the buffer has refilled to ``depth``
                # (so the next single loss can be interpolated again): resume from them.
                return self._good(nxt)
            rebuffering = True
        else:
            rebuffering = False
        # Nothing newer (an outage, or frames merely late), or refilling after one.
        self._outage += 1
        if not rebuffering:
            self._play = idx + 1
        if self._last is None or self._outage > self.lost_after:
            return self.mean, PlayoutState.LINK_LOST
        if self._outage <= self.hold:
            return self._last, PlayoutState.HELD
        s = min(1.0, (self._outage - self.hold) / self.decay)
        w = 0.5 * (1.0 + np.cos(np.pi * s))          # 1 -> 0, smooth at both ends
        frame = self.mean + w * (self._last - self.mean)
        return frame.astype(np.float32), PlayoutState.DECAYING

    def _good(self, idx: int) -> tuple[np.ndarray, PlayoutState]:
        f = self._buf.pop(idx)
        for k in [k for k in self._buf if k < idx]:
            del self._buf[k]
        self._last, self._last_index = f, idx
        self._play = idx + 1
        self._outage = 0
        return f, PlayoutState.GOOD
