"""Frame coding: closed-loop temporal transform coding, dead-zone quantisation, range coding.

A keyframe codes ``x - mean`` frame by frame.  The other frames of a bundle are coded
together, as one block: with ``prev`` and ``prev2`` the last two *decoded* frames (so
encoder and decoder stay in lock-step), the ``m`` frames are predicted as

    ``pred_i = mean + leak * (prev - mean) + g_i * (prev - prev2)``,
    ``g_i = m_k + m_k**2 + ... + m_k**(i+1)``  (``m_k`` the table's momentum),

and the residual block ``x - pred`` (m, n_params) is transformed along time by the
orthonormal DST-VII of length ``m`` (the transform of a drift from a known frame).  Its
coefficients are quantised with the parameter's step: the transform is orthonormal, so a
coefficient's error costs the frames the same squared error.  The encoder chooses each
level by rate-distortion optimisation (:data:`RDO_LAMBDA`, an encoder choice the decoder
never sees): of the rounded level, the next one towards zero and zero, the one with the
least squared error plus ``lambda`` step**2 per bit it costs in its contexts as they
stand.  So a small coefficient is kept where it is cheap (a coordinate that is moving
anyway, like the lips in speech) and zeroed where it would be a costly surprise (tracking
jitter in a still coordinate).  Every quantised coefficient
``q`` is binarised as zero flag, sign, unary magnitude (up to 14) and an Elias-gamma
escape (keyframes first split off ``table.intra_shift`` raw low bits), each binary
decision coded by :mod:`vsynth.codec.rangecoder` with an adaptive context of its own
parameter:

======================  ===================================================
delta-block contexts    zero flag | the previous q of this parameter (the lower
                        coefficient; for coefficient 0, the last block's) zero or not,
                        and the coefficient's band (0, 1, 2, >= 3);
                        sign | previous q zero, positive, negative;
                        "|q| > m" for m = 1, 2, 3 and m >= 4
keyframe contexts       zero flag, sign, "|q| > m" (m = 1, 2, 3, >= 4)
======================  ===================================================

A block is coded parameter by parameter, its coefficients from the lowest.  Contexts
start from the table's priors at every keyframe and adapt across the blocks and packets
of a group of pictures (a lost packet breaks the prediction chain anyway, so this costs
no robustness).  One packet's frames are one range-coded byte string; the block length is
the packet's frame count, so a sender's bundle size is part of what it sends.

Loss recovery without a keyframe: the encoder keeps its state after each of the last
``history`` bundles.  When a receiver reports the last frame it decoded
(:meth:`FrameEncoder.recover_from`), the next bundle is predicted from the state after that
frame and says so (``back`` = how many frames before the bundle its reference lies), so the
receiver, whose state is still the one after that frame, can decode it.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections import OrderedDict

import numpy as np

from vsynth.codec.quantise import quantise
from vsynth.codec.rangecoder import PROB_BITS, PROB_ONE, SHIFT, RangeDecoder, RangeEncoder
from vsynth.codec.table import (
    N_BAND,
    N_DELTA_CTX,
    N_INTRA_CTX,
    PRIOR_ONE,
    STEP_GRID,
    STEP_LIMIT,
    CodecTable,
    TableSettings,
)
from vsynth.errors import CodecError

__all__ = ["FrameEncoder", "FrameDecoder", "encode_track", "measure_bits", "train_priors",
           "fit_table", "MAX_BUNDLE", "MAX_BACK", "TRAIN_BUNDLE"]

MAX_BUNDLE = 64
MAX_BACK = 4096     # furthest reference (in frames) a bundle may name
_UNARY = 14
_MAX_GAMMA = 30
#: A bundle is sent as a keyframe when that takes under this share of the predicted
#: bundle's bytes: a keyframe also restarts the adaptive contexts, so a near tie is not
#: worth one (held-out GRID: bundles at cuts 0.31-0.64, all others 0.98 and above).
KEY_SAVING = 0.9
#: Lagrange multipliers of the delta blocks' level choice, in squared steps per bit, per
#: band (0, 1, 2, >= 3).  Smaller in the faster bands: a small fast coefficient that
#: survives is mostly the lips' motion, and zeroing it would make the far end's mouth
#: move less than the camera's.  On 32 training clips at equal face PSNR loss, against
#: plain rounding with a dead zone: 0.15 in every band saves 10% of the payload but the
#: mouth moves 0.90 as much as the camera's (0.96 unquantised); these save 7.5% at 0.935,
#: with a truer mouth (mouth-box PSNR 36.6 against 36.3 dB at the same payload).
RDO_LAMBDA = (0.15, 0.10, 0.07, 0.05)
#: The bundles the context priors are trained with: the shipped sender's (6 frames a packet)
TRAIN_BUNDLE = 6
_SIGN = 2 * N_BAND       # then 3 sign contexts, then 4 magnitude contexts
_MAG = _SIGN + 3
_PRIOR_SHIFT = PROB_BITS - 15   # table priors are in 1/32768 units


def _probs(prior: np.ndarray) -> list[int]:
    """A table prior (1/32768 units) as the range coder's adaptive models."""
    return (prior.ravel().astype(np.int64) << _PRIOR_SHIFT).tolist()


class _State:
    """What encoder and decoder both track: references, previous q, adaptive contexts."""

    __slots__ = ("prev", "prev2", "prev_q", "pd", "pi", "valid")

    def __init__(self, table: CodecTable) -> None:
        n = table.n_params
        self.prev = table.mean.astype(np.float64)
        self.prev2 = self.prev.copy()
        self.prev_q = [0] * n
        self.pd = _probs(table.prior_delta)
        self.pi = _probs(table.prior_intra)
        self.valid = False

    def copy(self) -> _State:
        s = object.__new__(_State)
        s.prev, s.prev2 = self.prev.copy(), self.prev2.copy()
        s.prev_q, s.pd, s.pi, s.valid = list(self.prev_q), list(self.pd), list(self.pi), self.valid
        return s


@functools.lru_cache(maxsize=MAX_BUNDLE)
def _dst7(m: int) -> np.ndarray:
    """The orthonormal DST-VII of length ``m`` (m, m): row ``f`` is frequency ``f``.

    The transform for a block predicted from the frame before it (the KLT of a random
    walk from a known start, AV1's ADST): its lowest basis rises from about zero at that
    frame, so a slow drift is one coefficient and the block joins the previous one.
    """
    f = np.arange(m)[:, None]
    i = np.arange(m)[None, :]
    t = 2.0 / np.sqrt(2 * m + 1) * np.sin(np.pi * (2 * f + 1) * (i + 1) / (2 * m + 1))
    t.setflags(write=False)
    return t


def _predict(table: CodecTable, st: _State, m: int) -> np.ndarray:
    """Prediction (m, n_params) of the ``m`` frames after the state's last one.

    Plain float64 products and sums (no ``pow``, no BLAS) here and in the reconstruction,
    so a receiver on any machine rebuilds the sender's frames bit for bit.
    """
    mean = table.mean.astype(np.float64)
    mom = table.momentum + table.momentum_k.astype(np.float64)
    base = mean + table.leak * (st.prev - mean)
    step = st.prev - st.prev2
    out = np.empty((m, mean.size))
    g, power = np.zeros_like(mom), np.ones_like(mom)
    for i in range(m):
        power = power * mom
        g = g + power
        out[i] = base + g * step
    return out


def _key_reset(table: CodecTable, st: _State) -> None:
    st.pd = _probs(table.prior_delta)
    st.pi = _probs(table.prior_intra)
    st.prev_q = [0] * table.n_params


def _put(enc: RangeEncoder, probs: list, z: int, s: int, mb: int, q: int,
         shift: int = 0) -> None:
    enc.bit(probs, z, 1 if q else 0)
    if not q:
        return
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


#: Bits of a binary decision coded with probability ``i / PROB_ONE``.
_BITS = [0.0] + [-math.log2(i / PROB_ONE) for i in range(1, PROB_ONE)]


def _cost(probs: list, z: int, s: int, mb: int, q: int) -> float:
    """Bits :func:`_put` would spend on ``q`` with these contexts (no shift), unchanged."""
    p = probs[z]
    if not q:
        return _BITS[p]
    c = _BITS[PROB_ONE - p] + _BITS[PROB_ONE - probs[s] if q < 0 else probs[s]]
    a = -q if q < 0 else q
    for m in range(1, _UNARY + 1):
        p = probs[mb + (m if m < 4 else 4) - 1]
        if a <= m:
            return c + _BITS[p]
        c += _BITS[PROB_ONE - p]
    return c + 2 * (a - _UNARY).bit_length() - 1


def _choose(probs: list, z: int, s: int, mb: int, c: float, lam: float) -> int:
    """The level for a coefficient of ``c`` steps: the least squared error (in steps**2)
    plus ``lam`` times its bits, among the rounded level, the next one towards zero and
    zero."""
    a = math.floor(abs(c) + 0.5)
    if not a:
        return 0
    sign = 1 if c > 0 else -1
    best, best_j = 0, c * c + lam * _BITS[probs[z]]
    for b in (a, a - 1) if a > 1 else (a,):
        j = (abs(c) - b) ** 2 + lam * _cost(probs, z, s, mb, sign * b)
        if j < best_j:
            best, best_j = sign * b, j
    return best


def _get(dec: RangeDecoder, probs: list, z: int, s: int, mb: int, shift: int = 0) -> int:
    if not dec.bit(probs, z):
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


def _code_key(table: CodecTable, st: _State, coder, x: np.ndarray | None) -> np.ndarray:
    """Encode (``x`` given) or decode a keyframe with ``coder``; resets and updates ``st``."""
    n = table.n_params
    steps = table.steps.astype(np.float64)
    _key_reset(table, st)
    pred = table.mean.astype(np.float64)
    q = quantise(x - pred, steps, table.offset).tolist() if x is not None else [0] * n
    probs, nc, sh = st.pi, N_INTRA_CTX, table.intra_shift.tolist()
    for k in range(n):
        b = k * nc
        if x is not None:
            _put(coder, probs, b, b + 1, b + 2, q[k], sh[k])
        else:
            q[k] = _get(coder, probs, b, b + 1, b + 2, sh[k])
    recon = pred + np.asarray(q, dtype=np.float64) * steps
    st.prev, st.prev2, st.valid = recon, recon.copy(), True
    return recon[None, :]


def _code_block(table: CodecTable, st: _State, coder, x: np.ndarray | None,
                m: int) -> np.ndarray:
    """Encode (``x`` (m, n_params) given) or decode ``m`` delta frames as one block of
    temporal DST-VII coefficients with ``coder``; updates ``st``, returns the frames."""
    n = table.n_params
    steps = table.steps.astype(np.float64)
    pred = _predict(table, st, m)
    T = _dst7(m)
    # (n, m): the coefficients in steps to choose levels for, or the levels decoded
    q = ((T @ (x - pred)) / steps).T.tolist() if x is not None else [[0] * m for _ in range(n)]
    probs, pq = st.pd, st.prev_q
    for k in range(n):
        b = k * N_DELTA_CTX
        p = pq[k]
        row = q[k]
        for f in range(m):
            band = f if f < N_BAND else N_BAND - 1
            z = b + (1 if p else 0) + 2 * band
            s = b + _SIGN + (0 if not p else (1 if p > 0 else 2))
            if x is not None:
                row[f] = _choose(probs, z, s, b + _MAG, row[f], RDO_LAMBDA[band])
                _put(coder, probs, z, s, b + _MAG, row[f])
            else:
                row[f] = _get(coder, probs, z, s, b + _MAG)
            p = row[f]
    qa = np.asarray(q, dtype=np.float64).T           # (m, n)
    recon = pred.copy()
    for f in range(m):              # frequency by frequency (see _predict)
        recon += T[f][:, None] * (qa[f] * steps)[None, :]
    st.prev2 = recon[-2] if m > 1 else st.prev
    st.prev = recon[-1]
    st.prev_q = [int(v) for v in qa[0]]
    st.valid = True
    return recon


def _code_frames(table: CodecTable, st: _State, coder, x: np.ndarray | None, n: int,
                 key: bool) -> np.ndarray:
    """Encode (``x`` (n, n_params) given) or decode a bundle of ``n`` frames, the first a
    keyframe when ``key``; updates ``st`` and returns the frames (n, n_params)."""
    if not key:
        return _code_block(table, st, coder, x, n)
    first = _code_key(table, st, coder, None if x is None else x[0])
    if n == 1:
        return first
    return np.concatenate([first, _code_block(table, st, coder,
                                              None if x is None else x[1:], n - 1)])


def _code_bundle(table: CodecTable, st: _State, x: np.ndarray, key: bool
                 ) -> tuple[bytes, np.ndarray]:
    """Range-code the frames ``x`` (n, n_params) from state ``st`` (updated), the first one
    a keyframe when ``key``; returns the bytes and the reconstruction (n, n_params)."""
    enc = RangeEncoder()
    out = _code_frames(table, st, enc, x, x.shape[0], key)
    return enc.finish(), out.astype(np.float32)


class FrameEncoder:
    """Code parameter frames into range-coded bundles.

    Parameters
    ----------
    table : CodecTable
    history : int
        Bundle-end states kept for :meth:`recover_from`.
    keyframe_interval : int, optional
        Frames between keyframes that nothing else asked for (default the table's, which
        its rate model assumed; a sender sets its own refresh).

    Notes
    -----
    Frames are clipped to ``mean +- clip`` and must be finite (NaN/inf raise
    :class:`~vsynth.errors.CodecError`).  A keyframe is sent first, every
    ``keyframe_interval`` frames (rounded up to the next bundle start: only the first
    frame of a bundle is ever a keyframe), after :meth:`request_keyframe`, and wherever
    a bundle codes in clearly fewer bytes as a keyframe than predicted (``KEY_SAVING``: a
    cut, a tracker jump).
    """

    def __init__(self, table: CodecTable, history: int = 64,
                 keyframe_interval: int | None = None) -> None:
        self.table = table
        self.keyframe_interval = int(keyframe_interval or table.keyframe_interval)
        self._st = _State(table)
        self._since_key = None  # frames since the last keyframe; None = never
        self._want_key = True
        self.next_index = 0     # index of the next frame to be coded
        self.last_back = 0      # the last bundle's reference distance (0: previous frame)
        self._history: OrderedDict[int, _State] = OrderedDict()
        self._history_len = max(1, int(history))
        self._recover: tuple[int, _State] | None = None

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

    def encode(self, frames: np.ndarray, max_bytes: int | None = None
               ) -> tuple[int, bytes, np.ndarray]:
        """Code a bundle of consecutive frames.

        Parameters
        ----------
        frames : ndarray, shape (n, n_params) or (n_params,)
            ``1 <= n <= MAX_BUNDLE``.
        max_bytes : int, optional
            When the bundle codes in more bytes, its first half is coded instead (again
            until it fits or is one frame): a packet never outgrows its limit, whatever
            the motion.

        Returns
        -------
        keymask : int
            1 when the bundle's first frame is a keyframe, else 0.
        data : bytes
            The range-coded frames.
        decoded : ndarray of float32, shape (k, n_params)
            What the decoder will reconstruct (the closed-loop reference) of the first
            ``k <= n`` frames, the ones coded (``k < n`` only under ``max_bytes``: the
            caller codes the others next).

        Notes
        -----
        The bundle's frames are numbered from :attr:`next_index` (before the call);
        :attr:`last_back` says which frame it is predicted from
        (``first_index - 1 - last_back``); the packet must carry both.
        """
        t = self.table
        x = np.asarray(frames, dtype=np.float64)
        if x.ndim == 1:
            x = x[None, :]
        if x.ndim != 2 or x.shape[1] != t.n_params or not 1 <= x.shape[0] <= MAX_BUNDLE:
            raise CodecError(f"frames must have shape (1..{MAX_BUNDLE}, {t.n_params}), "
                             f"got {np.shape(frames)}")
        if not np.all(np.isfinite(x)):
            raise CodecError("frames contain NaN or inf")
        m = t.mean.astype(np.float64)
        c = t.clip.astype(np.float64)
        x = np.clip(x, m - c, m + c)
        first = self.next_index
        back = 0
        if self._recover is not None:
            last, st = self._recover
            self._recover = None
            self._st = st.copy()
            back = first - 1 - last
        due = self._want_key or self._since_key is None or \
            self._since_key + 1 >= self.keyframe_interval
        n = x.shape[0]
        st, data, out, key = self._code(x, due)
        while max_bytes is not None and len(data) > max_bytes and n > 1:
            n = (n + 1) // 2
            st, data, out, key = self._code(x[:n], due)
        self._st = st
        if key:
            self._want_key = False
            self._since_key = n - 1
        else:
            self._since_key += n
        self.last_back = 0 if key else back
        self.next_index = first + n
        self._history[self.next_index - 1] = self._st.copy()
        while len(self._history) > self._history_len:
            self._history.popitem(last=False)
        return int(key), data, out

    def _code(self, x: np.ndarray, due: bool) -> tuple[_State, bytes, np.ndarray, bool]:
        """Code ``x`` from the current state (left unchanged): the new state, the bytes,
        the reconstruction and whether it is a keyframe."""
        st = self._st.copy()
        data, out = _code_bundle(self.table, st, x, due)
        if not due:
            # A cut or a tracker jump: a keyframe is then clearly cheaper than the
            # prediction (and ends any error the prediction would carry).
            st_key = self._st.copy()
            data_key, out_key = _code_bundle(self.table, st_key, x, True)
            if len(data_key) < KEY_SAVING * len(data):
                return st_key, data_key, out_key, True
        return st, data, out, due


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

    def decode(self, keymask: int, n: int, data: bytes, first_index: int | None = None,
               back: int = 0) -> np.ndarray:
        """Decode ``n`` frames.

        Parameters
        ----------
        keymask : int
            Bit ``i`` set when frame ``i`` is a keyframe.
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
        t = self.table
        if not (isinstance(n, int) and 1 <= n <= MAX_BUNDLE):
            raise CodecError(f"bundle frame count {n!r} outside 1..{MAX_BUNDLE}")
        if keymask not in (0, 1) or isinstance(keymask, bool):
            raise CodecError(f"keyframe mask {keymask!r}: only a bundle's first frame can "
                             "be a keyframe")
        if not keymask & 1 and not self._st.valid:
            raise CodecError("delta frames without a reference: waiting for a keyframe")
        if first_index is not None and not self.can_decode(keymask, first_index, back):
            raise CodecError(f"bundle at frame {first_index} is predicted from frame "
                             f"{first_index - 1 - back}, the decoder holds frame "
                             f"{self.last_index}: waiting for a keyframe or recovery")
        st = self._st.copy()
        dec = RangeDecoder(data)
        lo = t.mean.astype(np.float64) - t.clip - t.steps
        hi = t.mean.astype(np.float64) + t.clip + t.steps
        r = _code_frames(t, st, dec, None, n, bool(keymask & 1))
        bad = ~np.all((r >= lo) & (r <= hi), axis=1)
        if bad.any():
            raise CodecError(f"frame {int(np.argmax(bad))} of the bundle decodes outside "
                             "the model's range: corrupt data")
        if dec.pos < dec.n:
            raise CodecError(f"{dec.n - dec.pos} unread bytes after the coded frames: "
                             "corrupt data")
        self._st = st
        if first_index is not None:
            self.last_index = first_index + n - 1
        elif self.last_index is not None:
            self.last_index += n
        return r.astype(np.float32)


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


class _Counter:
    """Stands in for a range encoder and counts the decisions of each context (adapting
    the contexts as the encoder does, so the levels chosen are the encoder's)."""

    def __init__(self, n_delta: int, n_intra: int) -> None:
        self.n_delta = n_delta
        self.delta = np.zeros((n_delta, 2), dtype=np.int64)
        self.intra = np.zeros((n_intra, 2), dtype=np.int64)

    def bit(self, probs: list, i: int, bit: int) -> None:
        (self.delta if len(probs) == self.n_delta else self.intra)[i, bit] += 1
        p = probs[i]
        probs[i] = p - (p >> SHIFT) if bit else p + ((PROB_ONE - p) >> SHIFT)

    def bypass(self, value: int, nbits: int) -> None:
        pass


def train_priors(table: CodecTable, frames, weight: float = 8.0,
                 bundle: int = TRAIN_BUNDLE) -> CodecTable:
    """A copy of ``table`` whose context priors are fitted to ``frames``.

    The frames are coded in bundles of ``bundle`` with the table's steps and keyframe
    interval (rounded up to a bundle start, as a sender does) and every context's
    decisions counted; the prior becomes ``(n0 + weight p) / (n + weight)`` with ``p`` the
    table's (model) prior, so rarely visited contexts keep the model value.

    Parameters
    ----------
    table : CodecTable
    frames : ndarray, shape (n_frames, n_params), or list of such arrays
        One track, or several (each starts with a keyframe, as a clip does).
    weight : float
        Pseudo-count of the model prior.
    bundle : int
        Frames a bundle (the block length the priors learn).

    Returns
    -------
    CodecTable
    """
    tracks = [frames] if isinstance(frames, np.ndarray) else list(frames)
    m, c = table.mean.astype(np.float64), table.clip.astype(np.float64)
    cnt = _Counter(table.prior_delta.size, table.prior_intra.size)
    n_frames = 0
    for fr in tracks:
        x = np.asarray(fr, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != table.n_params:
            raise CodecError(f"frames must have shape (n, {table.n_params})")
        x = np.clip(x, m - c, m + c)
        st = _State(table)
        since = None
        for i in range(0, x.shape[0], bundle):
            b = x[i:i + bundle]
            key = since is None or since + 1 >= table.keyframe_interval
            since = len(b) - 1 if key else since + len(b)
            _code_frames(table, st, cnt, b, len(b), key)
        n_frames += x.shape[0]

    def fit(prior: np.ndarray, counts: np.ndarray) -> np.ndarray:
        p = prior.ravel().astype(np.float64) / PRIOR_ONE
        p0 = (counts[:, 0] + weight * p) / (counts.sum(axis=1) + weight)
        return np.clip(np.rint(p0 * PRIOR_ONE), 64, PRIOR_ONE - 64).astype(
            np.uint16).reshape(prior.shape)

    info = dict(table.info, priors_trained_on=int(n_frames), priors_bundle=int(bundle))
    return dataclasses.replace(table, prior_delta=fit(table.prior_delta, cnt.delta),
                               prior_intra=fit(table.prior_intra, cnt.intra), info=info)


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
        return measure_bits(train_priors(at(e), train), train, bundle=bundle)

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
    return train_priors(dataclasses.replace(best, info=info), train)
