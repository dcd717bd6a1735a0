"""Frame coding: hierarchical closed-loop prediction, dead-zone quantisation, range coding.

A bundle (one packet's frames, one range-coded byte string) is coded out of order so that
most frames are *interpolated* between decoded neighbours, at no latency beyond the
bundle's own (:func:`vsynth.codec.predict.bundle_order`):

1. the last frame (the *anchor*, level 0) is predicted ``M`` frames ahead of the frame
   before the bundle: ``pred = prev + [d_t, d_{t-1}] @ A_M`` (``d`` the decoded frame
   differences, ``A_M`` the table's fitted anchor predictor; beyond the fitted horizons
   the momentum extrapolation ``mean + leak (prev - mean) + sum_j m_k^j (prev - prev2)``);
2. then by recursive bisection (level 1 the first midpoint, level 2 the rest) each frame
   from the table's fitted interpolator over the frames decoded before it (straight
   lines in a keyframe bundle and beyond the fitted bundle lengths).

Each level has its own step (``steps * level_steps[level]``: the anchor, the reference
of the rest, is coded finer) and its own contexts.  A keyframe bundle codes its first
frame intra (``x - mean``, ``table.intra_shift`` raw low bits) and the rest as a bundle
of ``M = N - 1`` frames whose reference is that keyframe.  Coordinates from
``table.slow_from`` on (the KLT's slow tail) are coded on the anchor only and
interpolated in between, unless the bundle's *mode flag* (chosen by the encoder, which
codes the bundle both ways and keeps the lower ``D + mode_switch * bits``, ``D`` in
squared steps) says to code them everywhere: a tracker jump needs that.

The quantised residual ``q`` of a delta frame is binarised as a significance map: a
frame flag "any nonzero" (context: level, that level's previous flag), then for each
coordinate up to the last nonzero one zero flag, sign, unary magnitude (up to 14) and an
Elias-gamma escape, and after each nonzero a "last" flag (context: level, coordinate,
first nonzero of the frame or not); the last coordinate's zero flag is implied when
nothing was nonzero before it.  Contexts per coordinate and level:

======================  ===================================================
zero flag               previous q of this coordinate (the frame coded before, any
                        level) zero or not, and how many residuals of this frame were
                        nonzero before it (0, 1, 2-4, >= 5)
sign                    previous q zero, positive, negative
magnitude               "|q| > m" for m = 1, 2, 3 and m >= 4
keyframes               zero flag, sign, "|q| > m" (m = 1, 2, 3, >= 4)
======================  ===================================================

Contexts start from the table's priors at every keyframe and adapt across the frames and
packets of a group of pictures (a lost packet breaks the prediction chain anyway, so this
costs no robustness).  Contexts depend on the decoded ``q`` alone, never on
reconstructed values, so a last-bit difference in a receiver's floating point cannot
desynchronise its entropy decoder.

Loss recovery without a keyframe: the encoder keeps its state (decoded history and
contexts) after each of the last ``history`` bundles.  When a receiver reports the last
frame it decoded (:meth:`FrameEncoder.recover_from`), the next bundle is predicted from
the state after that frame and says so (``back`` = how many frames before the bundle its
reference lies), so the receiver, whose state is still the one after that frame, can
decode it.
"""

from __future__ import annotations

import dataclasses
import math
from collections import OrderedDict
from functools import lru_cache

import numpy as np

from vsynth.codec.predict import ANCHOR_LAGS, MAX_FIT_BUNDLE, N_LEVELS, bundle_order, linear_interp
from vsynth.codec.quantise import quantise
from vsynth.codec.rangecoder import PROB_BITS, SHIFT, RangeDecoder, RangeEncoder
from vsynth.codec.table import (
    N_ACTIVITY,
    N_DELTA_CTX,
    N_FLAG_CTX,
    N_INTRA_CTX,
    N_LAST_CTX,
    PRIOR_ONE,
    STEP_GRID,
    STEP_LIMIT,
    CodecTable,
    TableSettings,
)
from vsynth.errors import CodecError

__all__ = ["FrameEncoder", "FrameDecoder", "encode_track", "measure_bits", "train_priors",
           "fit_table", "jump_at", "MAX_BUNDLE", "MAX_BACK", "JUMP_RATIO"]

MAX_BUNDLE = 64
MAX_BACK = 4096     # furthest reference (in frames) a bundle may name
_UNARY = 14
_MAX_GAMMA = 30
#: Zero-flag context offset by the number of nonzero residuals already coded in the frame
#: (0, 1, 2-4, >= 5): frames with motion move many coordinates at once.
_ACTIVITY = (0, 2, 4, 4, 4, 6)
_SIGN = 2 * N_ACTIVITY       # then 3 sign contexts, then 4 magnitude contexts
_MAG = _SIGN + 3
_PRIOR_SHIFT = PROB_BITS - 15   # table priors are in 1/32768 units
_ONE = 1 << PROB_BITS
_HISTORY = ANCHOR_LAGS + 1      # decoded frames the predictors look back on


@lru_cache(maxsize=1)
def _log2_table() -> list[float]:
    """Ideal code length (bits) of a 0 decision at each probability (for the encoder's
    mode choice and the prior training)."""
    return [0.0] + [-math.log2(p / _ONE) for p in range(1, _ONE)]


@dataclasses.dataclass(frozen=True)
class _Layout:
    """Offsets of the context groups in the flat list of adaptive models."""

    n: int

    @property
    def delta(self) -> int:
        return N_INTRA_CTX * self.n

    @property
    def last(self) -> int:
        return self.delta + N_LEVELS * N_DELTA_CTX * self.n

    @property
    def flags(self) -> int:
        return self.last + N_LEVELS * N_LAST_CTX * self.n

    @property
    def mode(self) -> int:
        return self.flags + 2 * N_LEVELS

    @property
    def total(self) -> int:
        return self.flags + N_FLAG_CTX


class _Derived:
    """What the coder computes from a table once: float64 copies, per-level steps, the
    prior models in the flat layout."""

    def __init__(self, t: CodecTable) -> None:
        n = t.n_params
        self.n = n
        self.lay = _Layout(n)
        self.steps = t.steps.astype(np.float64)
        self.level = [self.steps * float(g) for g in t.level_steps]
        self.mean = t.mean.astype(np.float64)
        self.lo = self.mean - t.clip.astype(np.float64)
        self.hi = self.mean + t.clip.astype(np.float64)
        self.anchor = t.anchor.astype(np.float64)
        self.interp = t.interp.astype(np.float64)
        self.mom = t.momentum + t.momentum_k.astype(np.float64)
        self.shift = t.intra_shift.tolist()
        self.priors = (np.concatenate([t.prior_intra.ravel(), t.prior_delta.ravel(),
                                       t.prior_last.ravel(), t.prior_flags.ravel()])
                       .astype(np.int64) << _PRIOR_SHIFT).tolist()
        # Decoded values beyond these are corrupt: clip, plus the coarsest step.
        worst = max(1.0, float(t.level_steps.max()))
        self.check_lo = self.lo - worst * self.steps
        self.check_hi = self.hi + worst * self.steps


@lru_cache(maxsize=16)
def _derived(table: CodecTable) -> _Derived:
    return _Derived(table)


class _State:
    """What encoder and decoder both track: decoded history, previous q, contexts."""

    __slots__ = ("hist", "prev_q", "P", "prev_nz", "mode", "valid")

    def __init__(self, table: CodecTable) -> None:
        dv = _derived(table)
        self.hist = [dv.mean.copy()]
        self.prev_q = [0] * dv.n
        self.P = list(dv.priors)
        self.prev_nz = [0] * N_LEVELS
        self.mode = 0
        self.valid = False

    def copy(self) -> _State:
        s = object.__new__(_State)
        s.hist = list(self.hist)        # the frames themselves are never modified
        s.prev_q, s.P, s.prev_nz = list(self.prev_q), list(self.P), list(self.prev_nz)
        s.mode, s.valid = self.mode, self.valid
        return s

    def push(self, frame: np.ndarray) -> None:
        self.hist.append(frame)
        if len(self.hist) > _HISTORY:
            del self.hist[0]


class _Cost:
    """Stands in for a range encoder: ideal adaptive code length, optionally the count of
    each context's decisions (to train priors)."""

    def __init__(self, n_ctx: int | None = None) -> None:
        self.bits = 0.0
        self.log2 = _log2_table()
        self.counts = None if n_ctx is None else np.zeros((n_ctx, 2), np.int64)

    def bit(self, probs: list, i: int, bit: int) -> None:
        p = probs[i]
        if bit:
            self.bits += self.log2[_ONE - p]
            probs[i] = p - (p >> SHIFT)
        else:
            self.bits += self.log2[p]
            probs[i] = p + ((_ONE - p) >> SHIFT)
        if self.counts is not None:
            self.counts[i, bit] += 1

    def bypass(self, value: int, nbits: int) -> None:
        self.bits += nbits


# --- one value ------------------------------------------------------------------------------

def _put_mag(enc, probs: list, s: int, mb: int, q: int, shift: int = 0) -> None:
    """Sign and magnitude of a nonzero ``q``."""
    enc.bit(probs, s, 1 if q < 0 else 0)
    a = -q if q < 0 else q
    if shift:
        enc.bypass(a - 1, shift)         # the low bits, then hi + 1 as the magnitude
        a = ((a - 1) >> shift) + 1
    for m in range(1, _UNARY + 1):
        more = 1 if a > m else 0
        enc.bit(probs, mb + (m if m < 4 else 4) - 1, more)
        if not more:
            return
    v = a - _UNARY  # >= 1, Elias gamma in bypass bits
    nb = v.bit_length()
    enc.bypass((1 << nb) - 2, nb)    # nb - 1 ones then a zero
    enc.bypass(v, nb - 1)


def _put(enc, probs: list, z: int, s: int, mb: int, q: int, shift: int = 0) -> None:
    enc.bit(probs, z, 1 if q else 0)
    if q:
        _put_mag(enc, probs, s, mb, q, shift)


def _get(dec: RangeDecoder, probs: list, z: int, s: int, mb: int, shift: int = 0,
         known_nonzero: bool = False) -> int:
    if not known_nonzero and not dec.bit(probs, z):
        return 0
    neg = dec.bit(probs, s)
    low = dec.bypass(shift) if shift else 0
    a = 1
    while True:
        if not dec.bit(probs, mb + (a if a < 4 else 4) - 1):
            break
        a += 1
        if a > _UNARY:
            nb = 1
            while dec.bypass(1):
                nb += 1
                if nb > _MAX_GAMMA:
                    raise CodecError("coded residual escape too long: corrupt frame data")
            a = _UNARY + ((1 << (nb - 1)) | dec.bypass(nb - 1))
            break
    if shift:
        a = (((a - 1) << shift) | low) + 1
    return -a if neg else a


# --- frames ---------------------------------------------------------------------------------

def _code_intra(table: CodecTable, st: _State, coder, x: np.ndarray | None) -> np.ndarray:
    """Encode (``x`` given) or decode a keyframe; resets the contexts to the priors."""
    dv = _derived(table)
    n = dv.n
    st.P = probs = list(dv.priors)
    q = quantise(x - dv.mean, dv.steps, table.offset).tolist() if x is not None else [0] * n
    sh = dv.shift
    for k in range(n):
        b = k * N_INTRA_CTX
        if x is not None:
            _put(coder, probs, b, b + 1, b + 2, q[k], sh[k])
        else:
            q[k] = _get(coder, probs, b, b + 1, b + 2, sh[k])
    recon = dv.mean + np.asarray(q, np.float64) * dv.steps
    st.prev_q = [0] * n
    st.prev_nz = [0] * N_LEVELS
    st.mode = 0
    st.hist = [recon]
    return recon


def _zs(base: int, pq: list, k: int, nz: int) -> tuple[int, int, int]:
    """Zero-flag, sign and magnitude context of coordinate ``k``."""
    b = base + k * N_DELTA_CTX
    p = pq[k]
    z = b + (1 if p else 0) + _ACTIVITY[nz if nz < 5 else 5]
    s = b + _SIGN + (0 if not p else (1 if p > 0 else 2))
    return z, s, b + _MAG


def _put_delta(enc, st: _State, lay: _Layout, q: list, level: int, coded: int) -> None:
    """The significance map of one delta frame's ``q`` (coordinates ``< coded``)."""
    probs, pq = st.P, st.prev_q
    base = lay.delta + level * N_DELTA_CTX * lay.n
    lbase = lay.last + level * N_LAST_CTX * lay.n
    last = max((k for k in range(coded) if q[k]), default=-1)
    enc.bit(probs, lay.flags + 2 * level + st.prev_nz[level], 1 if last >= 0 else 0)
    nz = 0
    for k in range(last + 1):
        z, s, mb = _zs(base, pq, k, nz)
        if k == coded - 1 and nz == 0:      # the frame has a nonzero: this one
            _put_mag(enc, probs, s, mb, q[k])
        else:
            _put(enc, probs, z, s, mb, q[k])
        if q[k]:
            if k < coded - 1:
                enc.bit(probs, lbase + N_LAST_CTX * k + (1 if nz else 0),
                        1 if k == last else 0)
            nz += 1


def _get_delta(dec: RangeDecoder, st: _State, lay: _Layout, level: int, coded: int
               ) -> list:
    """Decode what :func:`_put_delta` wrote; ``q`` of all ``n`` coordinates."""
    probs, pq = st.P, st.prev_q
    base = lay.delta + level * N_DELTA_CTX * lay.n
    lbase = lay.last + level * N_LAST_CTX * lay.n
    q = [0] * lay.n
    if not dec.bit(probs, lay.flags + 2 * level + st.prev_nz[level]):
        return q
    nz = 0
    for k in range(coded):
        z, s, mb = _zs(base, pq, k, nz)
        v = _get(dec, probs, z, s, mb, known_nonzero=k == coded - 1 and nz == 0)
        if v:
            q[k] = v
            stop = k == coded - 1 or dec.bit(probs, lbase + N_LAST_CTX * k +
                                             (1 if nz else 0))
            nz += 1
            if stop:
                break
    return q


def _code_delta(table: CodecTable, st: _State, coder, r: np.ndarray | None, level: int,
                coded: int) -> np.ndarray:
    """Encode (residual ``r`` given) or decode one delta frame of ``level``, coordinates
    ``< coded``; returns the dequantised residual, shape (n_params,)."""
    dv = _derived(table)
    steps = dv.level[level]
    if r is not None:
        q = [0] * dv.n
        q[:coded] = quantise(r[:coded], steps[:coded], table.offset).tolist()
        _put_delta(coder, st, dv.lay, q, level, coded)
    else:
        q = _get_delta(coder, st, dv.lay, level, coded)
    st.prev_nz[level] = 1 if any(q) else 0
    st.prev_q = q
    return np.asarray(q, np.float64) * steps


def _predict_anchor(table: CodecTable, st: _State, horizon: int) -> np.ndarray:
    """The anchor's prediction ``horizon`` frames after the last decoded frame."""
    dv = _derived(table)
    h = st.hist
    prev = h[-1]
    if horizon <= dv.anchor.shape[0]:
        d = [h[-1 - j] - h[-2 - j] if len(h) >= j + 2 else np.zeros(dv.n)
             for j in range(ANCHOR_LAGS)]
        pred = prev + np.concatenate(d) @ dv.anchor[horizon - 1]
    else:
        # momentum extrapolated over the horizon: sum_j m^j of the last step
        prev2 = h[-2] if len(h) >= 2 else prev
        gain = np.zeros(dv.n)
        mj = np.ones(dv.n)
        for _ in range(horizon):
            mj = mj * dv.mom
            gain += mj
        pred = dv.mean + table.leak * (prev - dv.mean) + gain * (prev - prev2)
    # A prediction outside the clip range is never better than its edge (the encoder
    # clips its input there), and it bounds what a decoder can reconstruct.
    return np.clip(pred, dv.lo, dv.hi)


def _interp_weights(table: CodecTable, m: int, f: int, a: int, b: int, key: bool
                    ) -> np.ndarray:
    """Weights of positions ``-2 .. m-1`` (index ``p + 2``) for frame ``f``."""
    # A keyframe bundle has no frame -2 and its reference is intra-coded: straight lines.
    if key or m > MAX_FIT_BUNDLE:
        return linear_interp(m, f, a, b)
    return _derived(table).interp[m, f, :m + 2]


def _predict_interp(table: CodecTable, st: _State, have: dict, m: int, f: int, a: int,
                    b: int, key: bool) -> np.ndarray:
    """The prediction of a bisection frame from the frames decoded around it."""
    dv = _derived(table)
    w = _interp_weights(table, m, f, a, b, key)
    ref = have[a]
    pred = ref.copy()
    for i in np.flatnonzero(w):
        p = int(i) - 2
        if p >= -1:
            src = have[p]
        else:
            src = st.hist[-2] if len(st.hist) >= 2 else have[-1]
        pred += w[i] * (src - ref)
    return np.clip(pred, dv.lo, dv.hi)


def _code_frames(table: CodecTable, st: _State, coder, x: np.ndarray | None, key: bool,
                 n_frames: int, full: bool) -> np.ndarray:
    """Encode (``x`` (n_frames, n_params) given) or decode one bundle in the hierarchical
    order; ``full``: code the slow coordinates in every frame.  Returns the decoded
    frames, shape (n_frames, n_params)."""
    dv = _derived(table)
    out = np.empty((n_frames, dv.n))
    start = 0
    if key:
        out[0] = _code_intra(table, st, coder, None if x is None else x[0])
        start = 1
    m = n_frames - start
    if m <= 0:
        return out
    have = {-1: st.hist[-1]}
    slow = dv.n if full else table.slow_from
    for f, a, b, lev in bundle_order(m):
        if b is None:
            pred, coded = _predict_anchor(table, st, m), dv.n
        else:
            pred, coded = _predict_interp(table, st, have, m, f, a, b, key), slow
        r = None if x is None else x[start + f] - pred
        rec = pred + _code_delta(table, st, coder, r, lev, coded)
        have[f] = rec
        out[start + f] = rec
    for i in range(start, n_frames):
        st.push(out[i])
    return out


def _trial(table: CodecTable, st: _State, x: np.ndarray, key: bool, full: bool
           ) -> tuple[float, float]:
    """``(D + mode_switch * bits, bits)`` of coding ``x`` one way (on a copy of the
    state), ``D`` the squared error in steps."""
    c = _Cost()
    d = _code_frames(table, st.copy(), c, x, key, len(x), full)
    err = float(np.sum(((d - x) / _derived(table).steps) ** 2))
    return err + table.mode_switch * c.bits, c.bits


#: A frame-to-frame step this many times (squared, in steps) the median of the bundle's
#: other steps is a jump (a cut, a re-detection), not motion.
JUMP_RATIO = 9.0


def jump_at(table: CodecTable, ref: np.ndarray | None, x: np.ndarray) -> int | None:
    """Where the face jumps in ``x`` (n, n_params): the frame ``k`` after the largest
    step (``k = 0``: the step from ``ref``, the frame before the bundle), if that step is
    ``JUMP_RATIO`` times the median of the others; else None."""
    y = x if ref is None else np.concatenate([ref[None, :], x])
    if len(y) < 3:
        return None
    d = np.sum(((y[1:] - y[:-1]) / _derived(table).steps) ** 2, axis=1)
    k = int(np.argmax(d))
    rest = np.delete(d, k)
    if d[k] <= JUMP_RATIO * max(float(np.median(rest)), 1e-12):
        return None
    return k


#: Mean squared deviation (in level-1 steps) of the slow coordinates from a straight line
#: across the bundle beyond which coding them everywhere wins without trying: it costs a
#: few bits a value (``mode_switch`` times that is ~1.5), interpolating them ``> 4``.
LOUD = 4.0


def _slow_mode(table: CodecTable, st: _State, x: np.ndarray) -> int | None:
    """The mode flag where it is clear without the trials: 0 when the slow coordinates
    stay within the dead zone of the straight line from the reference to the bundle's
    last frame (mode 1 would code nothing more; speech moves the slow tail little), 1
    when they are far from it on average (:data:`LOUD`); None: try both."""
    dv = _derived(table)
    k = table.slow_from
    if k >= dv.n or len(x) < 2:
        return 0
    ref = st.hist[-1][k:]
    w = (np.arange(1, len(x) + 1) / len(x))[:, None]
    dev = (x[:-1, k:] - (ref + w[:-1] * (x[-1, k:] - ref))) / dv.level[1][k:]
    if np.all(np.abs(dev) < 1.0 - table.offset):
        return 0
    return 1 if float(np.mean(dev ** 2)) > LOUD else None


def _choose(table: CodecTable, st: _State, x: np.ndarray, key_bits: float
            ) -> tuple[bool, int]:
    """The encoder's choice for a bundle not due to be a keyframe: ``(key, mode)``.

    The mode flag: 1 when coding the slow coordinates in every frame costs less than
    interpolating them (tracker jumps).  A keyframe instead when the bundle costs more
    than a keyframe (``key_bits``, the last one's size) and a keyframe would cost less
    than half as much and the face jumps into the bundle's first frame (:func:`jump_at`):
    after a cut the anchor predictor extrapolates the jump, and every frame of the bundle
    pays for it.  (The margin: a keyframe also resets the contexts and the predictor's
    history, a cost the trial does not see.)
    """
    jump = jump_at(table, st.hist[-1], x) == 0
    clear = _slow_mode(table, st, x)
    if not jump and clear is not None:
        return False, clear
    options = [0, 1] if table.slow_from < table.n_params else [0]
    costs = [_trial(table, st, x, False, bool(m)) for m in options]
    mode = min(options, key=lambda m: costs[m][0])
    if costs[mode][1] > key_bits and jump and \
            _trial(table, st, x, True, False)[0] < 0.5 * costs[mode][0]:
        return True, 0
    return False, mode


def _code_bundle(table: CodecTable, st: _State, coder, x: np.ndarray | None, key: bool,
                 n_frames: int, mode: int = 0) -> np.ndarray:
    """One bundle with its mode flag (delta bundles of a table with slow coordinates);
    the encoder gives the ``mode``, the decoder reads it."""
    if key or table.slow_from >= table.n_params:
        return _code_frames(table, st, coder, x, key, n_frames, False)
    ctx = _derived(table).lay.mode + st.mode
    if x is not None:
        coder.bit(st.P, ctx, mode)
    else:
        mode = coder.bit(st.P, ctx)
    st.mode = mode
    return _code_frames(table, st, coder, x, False, n_frames, bool(mode))


class FrameEncoder:
    """Code parameter frames into range-coded bundles.

    Parameters
    ----------
    table : CodecTable
    history : int
        Bundles whose end state is kept for :meth:`recover_from`.

    Notes
    -----
    Frames are clipped to ``mean +- clip`` and must be finite (NaN/inf raise
    :class:`~vsynth.errors.CodecError`).  A keyframe is sent first, every
    ``table.keyframe_interval`` frames (rounded up to the next bundle start: only the first
    frame of a bundle is ever a keyframe), and after :meth:`request_keyframe`.
    """

    def __init__(self, table: CodecTable, history: int = 64) -> None:
        self.table = table
        self._st = _State(table)
        self._since_key = None  # frames since the last keyframe; None = never
        self._want_key = True
        self.next_index = 0     # index of the next frame to be coded
        self.last_back = 0      # the last bundle's reference distance (0: previous frame)
        self._history: OrderedDict[int, _State] = OrderedDict()
        self._history_len = max(1, int(history))
        self._recover: tuple[int, _State] | None = None
        self.last_key_bits = 0.0  # the last keyframe bundle's bits (0: none yet)

    def request_keyframe(self) -> None:
        """Make the next frame a keyframe (e.g. on a receiver's KEYFRAME_REQUEST)."""
        self._want_key = True
        self._recover = None

    def recover_from(self, last_index: int) -> bool:
        """Predict the next bundle from the state after frame ``last_index``.

        Returns False (and requests a keyframe instead) when that state is no longer kept
        or ``last_index`` did not end a bundle.
        """
        st = self._history.get(last_index)
        if st is None or not st.valid or self.next_index - 1 - last_index > MAX_BACK:
            self.request_keyframe()
            return False
        self._recover = (last_index, st)
        return True

    def checkpoint(self) -> tuple:
        """Everything :meth:`encode` changes, for :meth:`restore` (e.g. to code a bundle
        again as two when its packet came out too large)."""
        return (self._st.copy(), self._since_key, self._want_key, self.next_index,
                self.last_back, OrderedDict(self._history), self._recover, self.last_key_bits)

    def restore(self, saved: tuple) -> None:
        """Return to a :meth:`checkpoint` (as if the bundles since were never coded)."""
        st, self._since_key, self._want_key, self.next_index, self.last_back, h, \
            self._recover, self.last_key_bits = saved
        self._st = st.copy()
        self._history = OrderedDict(h)

    def _checked(self, frames: np.ndarray) -> np.ndarray:
        """``frames`` as float64 (n, n_params), validated and clipped to the table's range."""
        t = self.table
        x = np.asarray(frames, dtype=np.float64)
        if x.ndim == 1:
            x = x[None, :]
        if x.ndim != 2 or x.shape[1] != t.n_params or not 1 <= x.shape[0] <= MAX_BUNDLE:
            raise CodecError(f"frames must have shape (1..{MAX_BUNDLE}, {t.n_params}), "
                             f"got {np.shape(frames)}")
        if not np.all(np.isfinite(x)):
            raise CodecError("frames contain NaN or inf")
        dv = _derived(t)
        return np.clip(x, dv.lo, dv.hi)

    def _next_is_key(self, n: int) -> bool:
        """Whether the next bundle (``n`` frames) starts with a keyframe; advances the
        keyframe clock."""
        # Keyframes only start bundles: a receiver that lost the previous packet can
        # decode a bundle only from its first frame.
        key = (self._want_key or self._since_key is None
               or self._since_key + 1 >= self.table.keyframe_interval)
        if key:
            self._want_key = False
            self._since_key = n - 1
        else:
            self._since_key += n
        return key

    def _code(self, x: np.ndarray, coder) -> tuple[int, np.ndarray]:
        """Code checked frames ``x`` (n, n_params) with ``coder``; keymask and decoded."""
        first = self.next_index
        back = 0
        if self._recover is not None:
            last, st = self._recover
            self._recover = None
            self._st = st.copy()
            back = first - 1 - last
        key, mode = self._next_is_key(x.shape[0]), 0
        if not key:
            key, mode = _choose(self.table, self._st, x, self.last_key_bits)
            if key:
                self._since_key = x.shape[0] - 1
        out = _code_bundle(self.table, self._st, coder, x, key, x.shape[0], mode)
        self._st.valid = True
        self.last_back = 0 if key else back
        self.next_index = first + x.shape[0]
        self._history[self.next_index - 1] = self._st.copy()
        while len(self._history) > self._history_len:
            self._history.popitem(last=False)
        return (1 if key else 0), out.astype(np.float32)

    def encode(self, frames: np.ndarray) -> tuple[int, bytes, np.ndarray]:
        """Code a bundle of consecutive frames.

        Parameters
        ----------
        frames : ndarray, shape (n, n_params) or (n_params,)
            ``1 <= n <= MAX_BUNDLE``.

        Returns
        -------
        keymask : int
            Bit 0 set when the bundle starts with a keyframe (no other bit is ever set).
        data : bytes
            The range-coded frames.
        decoded : ndarray of float32, shape (n, n_params)
            What the decoder will reconstruct (the closed-loop reference).

        Notes
        -----
        The bundle's frames are numbered from :attr:`next_index` (before the call);
        :attr:`last_back` says which frame it is predicted from
        (``first_index - 1 - last_back``); the packet must carry both.
        """
        x = self._checked(frames)
        enc = RangeEncoder()
        keymask, out = self._code(x, enc)
        data = enc.finish()
        if keymask:
            self.last_key_bits = 8.0 * len(data)
        return keymask, data, out


class FrameDecoder:
    """Decode bundles written by :class:`FrameEncoder` (the same table).

    Parameters
    ----------
    table : CodecTable

    Notes
    -----
    The decoder's state is always the one after the last frame it decoded
    (:attr:`last_index`); a delta bundle decodes only if its reference is that frame
    (:meth:`can_decode`).  A bundle that fails any check leaves the state unchanged.
    """

    def __init__(self, table: CodecTable) -> None:
        self.table = table
        self._st = _State(table)
        self.last_index: int | None = None

    @property
    def synchronised(self) -> bool:
        """True once a keyframe has been decoded (and :meth:`invalidate` not called)."""
        return self._st.valid

    def invalidate(self) -> None:
        """Forget the reference: wait for the next keyframe."""
        self._st.valid = False
        self.last_index = None

    def can_decode(self, keymask: int, first_index: int, back: int) -> bool:
        """Whether a bundle starting at ``first_index`` with reference distance ``back``
        (or starting with a keyframe) decodes from the current state."""
        if keymask & 1:
            return True
        return self._st.valid and self.last_index == first_index - 1 - back

    def _check_call(self, keymask: int, n: int, first_index: int | None, back: int) -> None:
        if not (isinstance(n, int) and 1 <= n <= MAX_BUNDLE):
            raise CodecError(f"bundle frame count {n!r} outside 1..{MAX_BUNDLE}")
        if not (isinstance(keymask, int) and 0 <= keymask < (1 << n)):
            raise CodecError(f"keyframe mask {keymask!r} does not fit {n} frames")
        if keymask & ~1:
            raise CodecError(f"keyframe mask {keymask:#x}: only a bundle's first frame can "
                             "be a keyframe")
        if not keymask & 1 and not self._st.valid:
            raise CodecError("delta frames without a reference: waiting for a keyframe")
        if first_index is not None and not self.can_decode(keymask, first_index, back):
            raise CodecError(f"bundle at frame {first_index} is predicted from frame "
                             f"{first_index - 1 - back}, the decoder holds frame "
                             f"{self.last_index}: waiting for a keyframe or recovery")

    def decode(self, keymask: int, n: int, data: bytes, first_index: int | None = None,
               back: int = 0) -> np.ndarray:
        """Decode ``n`` frames.

        Parameters
        ----------
        keymask : int
            Bit 0 set when the bundle starts with a keyframe.
        n : int
            Number of frames, ``1 <= n <= MAX_BUNDLE``.
        data : bytes
        first_index : int, optional
            Index of the first frame; with it, the reference (``first_index - 1 - back``)
            is checked against :attr:`last_index`.
        back : int

        Returns
        -------
        frames : ndarray of float32, shape (n, n_params)
        """
        self._check_call(keymask, n, first_index, back)
        st = self._st.copy()
        dec = RangeDecoder(data)
        out = _code_bundle(self.table, st, dec, None, bool(keymask & 1), n)
        dv = _derived(self.table)
        bad = np.flatnonzero(~np.all((out >= dv.check_lo) & (out <= dv.check_hi), axis=1))
        if bad.size:
            raise CodecError(f"frame {int(bad[0])} of the bundle decodes outside the model's "
                             "range: corrupt data")
        if dec.pos < dec.n:
            raise CodecError(f"{dec.n - dec.pos} unread bytes after the coded frames: "
                             "corrupt data")
        st.valid = True
        self._st = st
        if first_index is not None:
            self.last_index = first_index + n - 1
        elif self.last_index is not None:
            self.last_index += n
        return out.astype(np.float32)


def encode_track(table: CodecTable, frames: np.ndarray, bundle: int = 4
                 ) -> tuple[np.ndarray, int]:
    """Code ``frames`` (n_frames, n_params) in bundles of ``bundle``, as a sender does.

    Returns
    -------
    decoded : ndarray of float32, shape (n_frames, n_params)
        What the decoder reconstructs (the encoder's reference).
    nbytes : int
        Range-coded bytes (the FRAMES payloads' data, no packet headers).
    """
    enc = FrameEncoder(table)
    x = np.asarray(frames, dtype=np.float32)
    out, nbytes = [], 0
    for i in range(0, x.shape[0], bundle):
        _, data, ref = enc.encode(x[i:i + bundle])
        out.append(ref)
        nbytes += len(data)
    return np.concatenate(out), nbytes


def measure_bits(table: CodecTable, frames: np.ndarray, bundle: int = 4) -> float:
    """Coded bits a frame for ``frames`` (n_frames, n_params) in bundles of ``bundle``
    (range-coded bytes only, see :func:`encode_track`)."""
    return 8.0 * encode_track(table, frames, bundle)[1] / len(frames)


def _count(table: CodecTable, tracks: list[np.ndarray], bundle: int) -> np.ndarray:
    """Decisions (n_ctx, 2) of every context when ``tracks`` are coded as a sender does."""
    cnt = _Cost(_derived(table).lay.total)
    for x in tracks:
        enc = FrameEncoder(table, history=1)
        for i in range(0, len(x), bundle):
            enc._code(enc._checked(x[i:i + bundle]), cnt)
    return cnt.counts


def _split_priors(table: CodecTable, flat: np.ndarray) -> dict[str, np.ndarray]:
    """Flat per-context priors back into the table's arrays (the :class:`_Layout`)."""
    lay = _derived(table).lay
    parts = {"prior_intra": (0, lay.delta), "prior_delta": (lay.delta, lay.last),
             "prior_last": (lay.last, lay.flags), "prior_flags": (lay.flags, lay.total)}
    return {k: flat[a:b].reshape(getattr(table, k).shape) for k, (a, b) in parts.items()}


def train_priors(table: CodecTable, frames, weight: float = 8.0, bundle: int = 6,
                 passes: int = 2) -> CodecTable:
    """A copy of ``table`` whose context priors are fitted to ``frames``.

    The frames are coded with the table (its steps, keyframe interval, bundles of
    ``bundle``) and every context's decisions counted; the prior becomes
    ``(n0 + weight p) / (n + weight)`` with ``p`` the table's prior, so rarely visited
    contexts keep it.  Repeated ``passes`` times: the encoder's mode choice depends on the
    priors.

    Parameters
    ----------
    table : CodecTable
    frames : ndarray, shape (n_frames, n_params), or list of such arrays
        One track, or several (each starts with a keyframe, as a clip does).
    weight : float
        Pseudo-count of the previous prior.
    bundle : int
        Frames a packet, as the sender will code them.
    passes : int

    Returns
    -------
    CodecTable
    """
    tracks = [frames] if isinstance(frames, np.ndarray) else list(frames)
    for fr in tracks:
        if np.ndim(fr) != 2 or np.shape(fr)[1] != table.n_params:
            raise CodecError(f"frames must have shape (n, {table.n_params})")
    n_frames = sum(len(fr) for fr in tracks)
    t = table
    for _ in range(passes):
        counts = _count(t, tracks, bundle)
        p = np.asarray(_derived(t).priors, np.float64) / (PRIOR_ONE << _PRIOR_SHIFT)
        p0 = (counts[:, 0] + weight * p) / (counts.sum(axis=1) + weight)
        flat = np.clip(np.rint(p0 * PRIOR_ONE), 64, PRIOR_ONE - 64).astype(np.uint16)
        info = dict(table.info, priors_trained_on=int(n_frames), priors_bundle=int(bundle))
        t = dataclasses.replace(t, info=info, **_split_priors(t, flat))
    return t


def fit_table(model_id: str, param_std: np.ndarray, train: np.ndarray,
              settings: TableSettings = TableSettings(), *, mean: np.ndarray | None = None,
              bundle: int = 4) -> CodecTable:
    """:meth:`CodecTable.build` with the global step chosen by coding a training track.

    Each candidate step gets context priors fitted to ``train`` (:func:`train_priors`) and
    is measured by coding ``train`` in bundles of ``bundle`` frames; the finest step whose
    measured rate meets ``settings.bitrate`` is kept (searched from the rate model's
    choice outwards, then bisected).

    Parameters
    ----------
    model_id : str
    param_std : ndarray, shape (n_params,)
    train : ndarray, shape (n_frames, n_params)
        A real or synthetic track.
    settings : TableSettings
    mean : ndarray, shape (n_params,), optional
    bundle : int

    Returns
    -------
    CodecTable
        Its ``info`` adds ``bits_per_frame_train`` and ``train_bundle``.
    """
    def at(e: int | None) -> CodecTable:
        return CodecTable.build(model_id, param_std, settings, mean=mean, step_exponent=e)

    e = at(None).info["global_step_exponent"]
    train = np.asarray(train, dtype=np.float32)
    n = np.asarray(param_std).size
    if train.ndim != 2 or train.shape[1] != n or train.shape[0] < 2:
        raise CodecError(f"train must have shape (n_frames >= 2, {n})")
    target = float(settings.bitrate) / float(settings.fps)

    def measured(e: int) -> float:
        return measure_bits(train_priors(at(e), train, bundle=bundle), train, bundle=bundle)

    # Search near the model's answer first: widen until bracketed, then bisect.
    lo, hi = e - STEP_GRID, e + STEP_GRID
    while measured(lo) <= target and lo > -STEP_LIMIT:
        lo -= 4 * STEP_GRID
    while measured(hi) > target and hi < STEP_LIMIT:
        hi += 4 * STEP_GRID
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if measured(mid) <= target:
            hi = mid
        else:
            lo = mid
    best = at(hi)
    info = dict(best.info, bits_per_frame_train=round(measured(hi), 3),
                train_bundle=int(bundle))
    return train_priors(dataclasses.replace(best, info=info), train, bundle=bundle)
