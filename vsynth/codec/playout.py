"""Receiver-side playout: a jitter buffer sized from the stream, and concealment.

Decoded frames are :meth:`PlayoutBuffer.push`-ed as they arrive, with their arrival time;
the display calls :meth:`PlayoutBuffer.pop` once a frame period and always gets a frame and
a :class:`PlayoutState`:

===============  ====================================================================
GOOD             the frame as decoded
INTERPOLATED     a lost frame, linearly interpolated between its decoded neighbours
                 (when a later frame is buffered and the gap is at most ``max_interp``
                 frames; the first missing frames may have been HELD)
HELD             the frame due has not arrived: the last frame is shown again (``hold``
                 ticks), and the display waits for it rather than skip it
DECAYING         then the face moves smoothly to the rest face (``decay`` ticks)
LINK_LOST        nothing for ``lost_after`` ticks: the rest face; show "link lost"
STARTING         nothing received yet: the rest face
===============  ====================================================================

How deep.  A sender sends ``bundle`` frames a packet (it says so in HELLO, and
:meth:`PlayoutBuffer.configure` is told): the first frame of a packet is ``bundle - 1``
frame periods old when it arrives, so the display must run that far behind plus a margin
for the link's jitter.  Playback starts ``margin`` ticks after the first packet arrives
(the receiver shows the still meanwhile), which keeps ``margin`` frames in hand before each
packet arrives; ``margin`` starts at :data:`MIN_MARGIN` and grows with the measured arrival
jitter (the spread of each packet's arrival against its frame numbers), up to
:data:`MAX_MARGIN`.  A frame that comes late is held for, not skipped: the display then
runs a tick later from there on.  On a link that loses nothing no frame is late, held or
repeated.  ``depth`` (frames) fixes ``bundle + margin`` instead; a depth that cannot hold a
packet and a frame of margin is refused (:class:`PlayoutDepthError`).

The buffer holds at most ``max_frames`` frames; beyond ``depth + slack`` the oldest are
dropped so latency does not grow.  Nothing here raises on odd input: bad pushes are counted
in ``stats["rejected"]`` and ignored.
"""

from __future__ import annotations

import math
from collections import deque
from enum import StrEnum

import numpy as np

__all__ = ["PlayoutState", "PlayoutBuffer", "PlayoutDepthError", "MIN_MARGIN", "MAX_MARGIN"]

#: Frames of margin a buffer starts with, and the most the measured jitter may raise it to.
MIN_MARGIN, MAX_MARGIN = 2, 25
_JITTER_PACKETS = 64          # packets the jitter is measured over


class PlayoutState(StrEnum):
    STARTING = "starting"
    GOOD = "good"
    INTERPOLATED = "interpolated"
    HELD = "held"
    DECAYING = "decaying"
    LINK_LOST = "link_lost"


class PlayoutDepthError(ValueError):
    """A fixed playout depth that cannot play the sender's bundles."""


class PlayoutBuffer:
    """Jitter buffer with loss concealment (see the module docstring).

    Parameters
    ----------
    mean : ndarray, shape (n_params,)
        The rest face (decay target; shown before anything arrives).
    fps : float
        The stream's frame rate (to measure arrival jitter in frames).
    bundle : int
        Frames a packet carries (:meth:`configure` changes it).
    depth : int
        0: ``bundle`` plus the measured margin (the default); else fixed, in frames.
    max_interp : int
        Longest run of missing frames bridged by interpolation (0: two bundles).
    hold : int
        Ticks to show the last frame again when nothing newer is buffered.
    decay : int
        Ticks over which the held frame moves to the rest face.
    lost_after : int
        Ticks without any frame before the state is LINK_LOST.
    slack : int
        Extra frames tolerated above the depth before the oldest are dropped.
    max_frames : int
        Hard bound on buffered frames.
    """

    #: A frame numbered this far behind playback means the sender restarted: the buffer
    #: starts over (instead of discarding everything as late).
    RESTART_GAP = 50

    def __init__(self, mean: np.ndarray, fps: float = 25.0, bundle: int = 1, depth: int = 0,
                 max_interp: int = 0, hold: int = 5, decay: int = 20, lost_after: int = 50,
                 slack: int = 2, max_frames: int = 256) -> None:
        self.mean = np.asarray(mean, dtype=np.float32).reshape(-1).copy()
        self.n_params = self.mean.size
        self.fps = float(fps)
        self.fixed_depth = max(0, int(depth))
        self._max_interp = max(0, int(max_interp))
        self.hold, self.decay, self.lost_after = int(hold), max(1, int(decay)), int(lost_after)
        self.slack, self.max_frames = int(slack), int(max_frames)
        self.stats = {"pushed": 0, "rejected": 0, "late": 0, "dropped": 0, "restarts": 0,
                      **{s.value: 0 for s in PlayoutState}}
        self.bundle = 1
        self.configure(bundle)

    # ---- configuration ------------------------------------------------------------------
    def configure(self, bundle: int) -> None:
        """The sender's bundle size (from its HELLO); a change starts the buffer over.

        Raises
        ------
        PlayoutDepthError
            With a fixed ``depth`` below ``bundle + 1``.
        """
        bundle = max(1, int(bundle))
        if self.fixed_depth and self.fixed_depth < bundle + 1:
            raise PlayoutDepthError(f"playout.depth = {self.fixed_depth} cannot play packets "
                                    f"of {bundle} frames (at least {bundle + 1}; 0 sizes it "
                                    "from the stream)")
        changed = bundle != self.bundle
        self.bundle = bundle
        self.margin = self.fixed_depth - bundle if self.fixed_depth else MIN_MARGIN
        self._lateness: deque[float] = deque(maxlen=_JITTER_PACKETS)
        if changed or not hasattr(self, "_buf"):
            self.reset()

    @property
    def depth(self) -> int:
        """Frames the buffer aims to hold: a bundle and the margin."""
        return self.bundle + self.margin

    @property
    def max_interp(self) -> int:
        return self._max_interp or 2 * self.bundle

    def reset(self) -> None:
        """Forget everything buffered and played (e.g. a new sender session)."""
        self._buf: dict[int, np.ndarray] = {}
        self._play: int | None = None       # index of the next frame to show
        self._last: np.ndarray | None = None
        self._last_index: int | None = None
        self._outage = 0                   # ticks since the last GOOD/INTERPOLATED
        self._waited = 0                   # ticks frames waited before playback (re)starts
        self.index: int | None = None      # the frame the last tick stood for (see pop)

    @property
    def state_frames(self) -> int:
        """Frames currently buffered."""
        return len(self._buf)

    # ---- input --------------------------------------------------------------------------
    def push(self, first_index: int, frames: np.ndarray, arrival: float | None = None) -> None:
        """Add decoded frames (n, n_params) numbered from ``first_index``, arrived at
        ``arrival`` (seconds of a monotonic clock; measures the jitter)."""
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
        if arrival is not None:
            self._measure(arrival - (int(first_index) + f.shape[0] - 1) / self.fps)

    def _measure(self, lateness: float) -> None:
        """Raise the margin to the arrival jitter of the last packets (auto depth only)."""
        self._lateness.append(lateness)
        if self.fixed_depth or len(self._lateness) < 8:
            return
        spread = np.percentile(self._lateness, 95) - min(self._lateness)
        need = 1 + math.ceil(spread * self.fps - 0.25)      # a quarter frame is no jitter
        self.margin = int(np.clip(max(self.margin, need), MIN_MARGIN, MAX_MARGIN))

    # ---- output -------------------------------------------------------------------------
    def pop(self) -> tuple[np.ndarray, PlayoutState]:
        """The frame to show now (n_params,) float32 and its state; call once a tick.

        :attr:`index` is then the frame index the tick stands for: the frame shown or
        interpolated, the one a held or decaying tick waits for, None before playback and
        while the link is lost."""
        frame, state = self._pop()
        self.stats[state.value] += 1
        if state in (PlayoutState.STARTING, PlayoutState.LINK_LOST):
            self.index = None
        elif state in (PlayoutState.HELD, PlayoutState.DECAYING):
            self.index = self._play
        return frame.astype(np.float32, copy=True), state

    def _ready(self) -> bool:
        """Whether frames have waited ``margin`` ticks (playback may (re)start)."""
        if not self._buf:
            self._waited = 0
            return False
        self._waited += 1
        return self._waited > self.margin or len(self._buf) >= self.depth

    def _pop(self) -> tuple[np.ndarray, PlayoutState]:
        if self._play is None:
            if not self._ready():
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
            if self._last_index is not None and nxt - self._last_index - 1 <= self.max_interp:
                # A short gap (perhaps bridged by a held frame or two) is interpolated so
                # timing is kept.
                w = (idx - self._last_index) / (nxt - self._last_index)
                self._play, self.index = idx + 1, idx
                self._outage = 0
                return ((1 - w) * self._last + w * self._buf[nxt]).astype(np.float32), \
                    PlayoutState.INTERPOLATED
            if self._last is None or self._ready():
                return self._good(nxt)     # back after a long outage, margin in hand
        else:
            self._waited = 0
        # The frame due is not here (late, lost, or an outage): conceal, and wait for it.
        self._outage += 1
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
        self._last, self._last_index, self.index = f, idx, idx
        self._play = idx + 1
        self._outage = 0
        self._waited = 0
        return f, PlayoutState.GOOD
