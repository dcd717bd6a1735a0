"""The codec table: everything encoder and decoder must share, built from the model.

A :class:`CodecTable` holds per-parameter quantiser steps, the mean face, clip ranges, the
predictor and the initial probabilities of the adaptive entropy coder.  It is built
deterministically by :meth:`CodecTable.build` from the model id, the parameter standard
deviations (square roots of the PCA eigenvalues), optional perceptual weights and the
:class:`TableSettings` (bitrate target, rate model, quantiser, predictor), and is stored
in the model file as plain arrays plus a JSON-able dict (:meth:`CodecTable.to_entries` /
:meth:`CodecTable.from_entries`).  Its :attr:`hash`
(SHA-256 of a canonical serialisation, 8 bytes) travels in the HELLO packet.

Step sizes
----------
With ``w_k`` the measured effect of parameter ``k`` on the rendered face (RMS pixel change
per unit of the parameter; all ones for an orthonormal PCA basis, the default), the image
error of independent quantisation errors ``e_k`` is ``sum_k (w_k e_k)^2``.  The classic
high-rate allocation for that weighted MSE gives every parameter the same weighted step:
``step_k = D / w_k``.  Parameters whose spread is far below the step are then (almost)
never coded (reverse water-filling falls out of the dead-zone quantiser).  ``D`` is picked
on the grid ``2**(i/16)`` as the finest step whose rate meets ``bitrate / fps`` bits a frame,
estimated from a Gaussian model of the residuals (measured by coding a training track
instead: :func:`vsynth.codec.coder.fit_table`, which runs the coder on candidate tables).
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field

import numpy as np

from vsynth.codec.quantise import gaussian_rate, quantised_gaussian_pmf
from vsynth.errors import CodecError, FormatError
from vsynth.npzfile import load_npz, save_npz

__all__ = ["CODEC_VERSION", "LINK_BITRATE", "QUANT_OFFSET", "N_BAND", "N_DELTA_CTX",
           "N_INTRA_CTX", "PRIOR_ONE", "STEP_GRID", "STEP_LIMIT", "CodecTable", "TableSettings"]

CODEC_VERSION = 3   # 3: delta bundles coded as temporal DST-VII coefficients
N_BAND = 4    # coefficient bands of a delta block: 0 (the slowest), 1, 2, >= 3
#: zero | (previous q zero or not) x band (8), sign | previous q 0/+/- (3),
#: |q| > 1, > 2, > 3, >= 4 (4)
N_DELTA_CTX = 2 * N_BAND + 7
N_INTRA_CTX = 6   # zero, sign, |q|>1, >2, >3, >=4
#: The link's payload rate (bit/s) the shipped configs ask for and the bundled speaker's
#: stream coding is fitted at: the lowest multiple of 50 whose face PSNR loss on 32 of the
#: coding's training clips is at most 0.5 dB (``tools/link_rate.py``: 0.461 dB at 985
#: bit/s of payload; 1000 gave 0.506).
LINK_BITRATE = 1050.0
#: The quantiser's rounding offset a stream coding is fitted with: the keyframes' dead
#: zone and the rate model's (a delta block's levels are chosen by rate and distortion,
#: :data:`vsynth.codec.coder.RDO_LAMBDA`).
QUANT_OFFSET = 0.3
STEP_GRID = 16    # steps per octave of the global step D
STEP_LIMIT = 1024  # global step exponents searched: -STEP_LIMIT .. STEP_LIMIT
PRIOR_ONE = 1 << 15   # priors are P(bit = 0) in 1/32768 units (the range coder's)
_KIND = "codec_table"


@dataclass(frozen=True)
class TableSettings:
    """The scalar settings a table is built from (:meth:`CodecTable.build`).

    Attributes
    ----------
    bitrate : float
        Target payload rate in bit/s (coded frames only, no packet headers).
    fps : float
        Nominal frame rate.
    rho : float
        Assumed frame-to-frame correlation of the parameters, for the rate model (unless
        the build is given measured ``delta_std``).
    offset : float
        Quantiser rounding offset (dead zone ``(1 - offset) * step``).
    keyframe_interval : int
        Frames between periodic keyframes.
    leak, momentum : float
        Predictor coefficients.
    clip_sigmas : float
        ``clip = clip_sigmas * param_std``.
    """

    bitrate: float = LINK_BITRATE
    fps: float = 25.0
    rho: float = 0.95
    offset: float = 0.4
    keyframe_interval: int = 25
    leak: float = 1.0
    momentum: float = 0.0
    clip_sigmas: float = 10.0


def _priors(pmf: np.ndarray, n_ctx: int) -> np.ndarray:
    """Initial 15-bit P(bit = 0) for each context, from a magnitude pmf (n_params, n_bins)."""
    n = pmf.shape[0]
    tail = np.cumsum(pmf[:, ::-1], axis=1)[:, ::-1]            # P(|q| >= m)
    stop = np.empty((n, 4))
    for j, m in enumerate((1, 2, 3)):
        stop[:, j] = pmf[:, m] / np.maximum(tail[:, m], 1e-300)
    stop[:, 3] = pmf[:, 4:].sum(axis=1) / np.maximum(tail[:, 4:].sum(axis=1), 1e-300)
    p_zero = pmf[:, 0]
    if n_ctx == N_DELTA_CTX:
        cols = [*([p_zero] * (2 * N_BAND)), *([np.full(n, 0.5)] * 3), *stop.T]
    else:
        cols = [p_zero, np.full(n, 0.5), *stop.T]
    p = np.stack(cols, axis=1)
    return np.clip(np.rint(p * PRIOR_ONE), 512, PRIOR_ONE - 512).astype(np.uint16)


def _h_pmf(pmf_row: np.ndarray, k: int) -> np.ndarray:
    """Regroup a magnitude pmf into [P(0), P(hi = 0), P(hi = 1), ...], hi = (m-1) >> k."""
    tail = pmf_row[1:]
    n_hi = (tail.size + (1 << k) - 1) >> k
    padded = np.zeros(n_hi << k)
    padded[:tail.size] = tail
    return np.concatenate([[pmf_row[0]], padded.reshape(n_hi, 1 << k).sum(axis=1)])


def _hb(p: np.ndarray) -> np.ndarray:
    p = np.clip(p, 1e-12, 1 - 1e-12)
    return -(p * np.log2(p) + (1 - p) * np.log2(1 - p))


def _code_len(hp: np.ndarray, k: int) -> float:
    """Expected bits of the keyframe binarisation for 'hi' pmf ``hp`` and shift ``k``.

    Zero flag and sign, ``k`` raw bits, unary "more" decisions for ``a = hi + 1`` with
    contexts m = 1, 2, 3 and a shared one for m = 4..14 (ideal adaptive cost: visits times
    the binary entropy of the pooled probability), Elias-gamma bypass bits beyond 14.
    """
    p0 = float(hp[0])
    pa = np.zeros(max(hp.size, 16))       # pa[a] = P(hi + 1 = a | nonzero), a >= 1
    pa[1:hp.size] = hp[1:] / max(1e-300, hp[1:].sum())
    ge = np.cumsum(pa[::-1])[::-1]         # P(a >= m)
    bits = float(_hb(np.array([p0]))[0]) + (1 - p0) * (1.0 + k)
    unary = 0.0
    for m in (1, 2, 3):
        v, more = ge[m], ge[m + 1]
        unary += v * float(_hb(np.array([more / max(v, 1e-300)]))[0]) if v > 0 else 0.0
    v = ge[4:15].sum()
    more = ge[5:16].sum()
    if v > 0:
        unary += v * float(_hb(np.array([more / v]))[0])
    a = np.arange(pa.size)
    esc = a > 14
    gamma = np.where(esc, 2 * np.floor(np.log2(np.maximum(a - 14, 1))) + 1, 0.0)
    return bits + (1 - p0) * (unary + float((pa * gamma).sum()))


def _intra_model(std: np.ndarray, steps: np.ndarray, offset: float
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Per-parameter low-bit shift for keyframes and the matching 'hi' pmfs (for priors).

    Keyframe residuals span the whole parameter range (``std / step`` is often 10-100), so
    their magnitude ``m >= 1`` is coded as adaptive ``hi = (m - 1) >> k`` plus ``k`` raw bits,
    ``k`` chosen to minimise the expected length under the Gaussian model.
    """
    n = std.size
    shifts = np.zeros(n, dtype=np.uint8)
    rows = []
    for i in range(n):
        ratio = std[i] / steps[i]
        if ratio > 100:
            k = int(np.floor(np.log2(ratio))) - 1
            hp = quantised_gaussian_pmf(std[i:i + 1], steps[i:i + 1] * 2.0 ** k, offset)[0]
        else:
            mi = int(np.ceil(10 * ratio)) + 4
            pmf = quantised_gaussian_pmf(std[i:i + 1], steps[i:i + 1], offset, mi)[0]
            best = min(range(0, 11), key=lambda k, pmf=pmf: _code_len(_h_pmf(pmf, k), k))
            k, hp = best, _h_pmf(pmf, best)
        shifts[i] = k
        row = np.zeros(64)
        m = min(64, hp.size)
        row[:m] = hp[:m]
        row[m - 1] += hp[m:].sum()
        rows.append(row)
    return shifts, np.stack(rows)


@dataclass(frozen=True, eq=False)
class CodecTable:
    """Quantisation and coding parameters shared by encoder and decoder.

    Attributes
    ----------
    model_id : str
    fps : float
        Nominal frame rate.
    steps : ndarray of float32, shape (n_params,)
        Quantiser step of each parameter.
    mean : ndarray of float32, shape (n_params,)
        The mean face (keyframes are coded relative to it; concealment decays to it).
    clip : ndarray of float32, shape (n_params,)
        The encoder clips ``|x - mean|`` to this; the decoder refuses frames beyond it.
    prior_delta : ndarray of uint16, shape (n_params, N_DELTA_CTX)
        Initial P(bit = 0) (1/32768 units) of the delta-frame contexts.
    prior_intra : ndarray of uint16, shape (n_params, N_INTRA_CTX)
        The same for keyframes.
    offset : float
        Quantiser rounding offset (0.5 = rounding; smaller widens the dead zone).
    leak : float
        Prediction ``mean + leak * (prev - mean) + (momentum + momentum_k) * (prev - prev2)``.
    momentum : float
    keyframe_interval : int
        Frames between periodic keyframes.
    info : dict
        How the table was built (bitrate target, estimated bits a frame, rho, ...).
    intra_shift : ndarray of uint8, shape (n_params,), optional
        Keyframe magnitudes ``m >= 1`` are coded as adaptive ``(m - 1) >> shift`` plus
        ``shift`` raw bits (zeros when omitted).
    momentum_k : ndarray of float32, shape (n_params,), optional
        Per-parameter momentum added to ``momentum`` (zeros when omitted): a smooth,
        strongly moving coordinate is predicted better by extrapolating its last step.
    """

    model_id: str
    fps: float
    steps: np.ndarray
    mean: np.ndarray
    clip: np.ndarray
    prior_delta: np.ndarray
    prior_intra: np.ndarray
    offset: float = 0.4
    leak: float = 1.0
    momentum: float = 0.0
    keyframe_interval: int = 25
    info: dict = field(default_factory=dict)
    intra_shift: np.ndarray | None = None
    momentum_k: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.intra_shift is None:
            object.__setattr__(self, "intra_shift", np.zeros(np.shape(self.steps)[:1], np.uint8))
        if self.momentum_k is None:
            object.__setattr__(self, "momentum_k", np.zeros(np.shape(self.steps)[:1],
                                                            np.float32))
        n = np.asarray(self.steps).shape[0] if np.ndim(self.steps) == 1 else -1
        checks = [
            (isinstance(self.model_id, str) and 0 < len(self.model_id) <= 200,
             "model_id must be a non-empty string of at most 200 characters"),
            (n > 0, "steps must be a non-empty 1-D array"),
            (np.shape(self.mean) == (n,), "mean must have shape (n_params,)"),
            (np.shape(self.clip) == (n,), "clip must have shape (n_params,)"),
            (np.shape(self.prior_delta) == (n, N_DELTA_CTX), "prior_delta has the wrong shape"),
            (np.shape(self.prior_intra) == (n, N_INTRA_CTX), "prior_intra has the wrong shape"),
            (np.shape(self.intra_shift) == (n,), "intra_shift must have shape (n_params,)"),
            (np.shape(self.momentum_k) == (n,), "momentum_k must have shape (n_params,)"),
            (0.0 < float(self.offset) <= 0.5, "offset must be in (0, 0.5]"),
            (1 <= int(self.keyframe_interval) <= 100000, "keyframe_interval out of range"),
            (0.0 < float(self.fps) <= 1000.0, "fps out of range"),
        ]
        for ok, msg in checks:
            if not ok:
                raise CodecError(f"codec table: {msg}")
        for name, dt in (("steps", np.float32), ("mean", np.float32), ("clip", np.float32),
                         ("prior_delta", np.uint16), ("prior_intra", np.uint16),
                         ("intra_shift", np.uint8), ("momentum_k", np.float32)):
            a = np.ascontiguousarray(getattr(self, name), dtype=dt)
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        if not (np.all(np.isfinite(self.steps)) and np.all(self.steps > 0)
                and np.all(np.isfinite(self.mean)) and np.all(np.isfinite(self.clip))
                and np.all(self.clip > 0)):
            raise CodecError("codec table: steps and clip must be finite and positive, "
                             "mean finite")
        if not np.all(np.abs(self.momentum_k) <= 1.0) or not -1.0 <= self.momentum <= 1.0:
            raise CodecError("codec table: momentum outside [-1, 1]")
        if self.intra_shift.max(initial=0) > 24:
            raise CodecError("codec table: intra_shift above 24")
        for name in ("prior_delta", "prior_intra"):
            p = getattr(self, name)
            if p.min() < 1 or p.max() > PRIOR_ONE - 1:
                raise CodecError(f"codec table: {name} outside [1, {PRIOR_ONE - 1}]")
        object.__setattr__(self, "_hash", self._compute_hash())

    @property
    def n_params(self) -> int:
        return int(self.steps.shape[0])

    # --- construction ---------------------------------------------------------------------

    @classmethod
    def build(cls, model_id: str, param_std: np.ndarray,
              settings: TableSettings = TableSettings(), *, weights: np.ndarray | None = None,
              mean: np.ndarray | None = None, delta_std: np.ndarray | None = None,
              momentum_k: np.ndarray | None = None, step_exponent: int | None = None
              ) -> CodecTable:
        """Build the table for a bitrate target, deterministically.

        Parameters
        ----------
        model_id : str
        param_std : ndarray, shape (n_params,)
            Standard deviation of each parameter (sqrt of the PCA eigenvalues); zeros are
            raised to ``1e-6 * max``.
        settings : TableSettings
            Bitrate target, frame rate, rate model, quantiser and predictor.
        weights : ndarray, shape (n_params,), optional
            Measured effect of each parameter on the rendered face (RMS pixel change per
            unit); ones when omitted. Zero means "invisible": the parameter is not coded.
        mean : ndarray, shape (n_params,), optional
            Mean parameters (zeros, the PCA convention, when omitted).
        delta_std : ndarray, shape (n_params,), optional
            Measured std of frame-to-frame differences; overrides ``settings.rho``.
        momentum_k : ndarray, shape (n_params,), optional
            Per-parameter momentum (added to ``settings.momentum``).
        step_exponent : int, optional
            Use the global step ``D = 2**(step_exponent / STEP_GRID)`` instead of the
            finest one whose modelled rate meets the target (how
            :func:`~vsynth.codec.coder.fit_table` tries steps on a track).

        Returns
        -------
        CodecTable
        """
        o = settings
        std = np.asarray(param_std, dtype=np.float64)
        if (std.ndim != 1 or std.size == 0 or not np.all(np.isfinite(std)) or np.any(std < 0)
                or not std.max() > 0):
            raise CodecError("param_std must be a non-empty 1-D array of non-negative "
                             "numbers, not all zero")
        std = np.maximum(std, 1e-6 * std.max())   # a constant parameter still gets a step
        n = std.size
        w = np.ones(n) if weights is None else np.asarray(weights, dtype=np.float64)
        if w.shape != (n,) or not np.all(np.isfinite(w)) or np.any(w < 0):
            raise CodecError(f"weights must be {n} finite non-negative numbers")
        if not o.bitrate > 0:
            raise CodecError("bitrate must be positive")
        mean = np.zeros(n) if mean is None else np.asarray(mean, dtype=np.float64)
        if delta_std is None:
            dstd = std * np.sqrt(2.0 * (1.0 - float(o.rho)))
        else:
            dstd = np.asarray(delta_std, dtype=np.float64)
            if dstd.shape != (n,) or np.any(~np.isfinite(dstd)) or np.any(dstd < 0):
                raise CodecError(f"delta_std must be {n} finite non-negative numbers")
        target = float(o.bitrate) / float(o.fps)

        def steps_for(e: int) -> np.ndarray:
            d = 2.0 ** (e / STEP_GRID)
            with np.errstate(divide="ignore"):
                s = np.where(w > 0, d / np.where(w > 0, w, 1.0), np.inf)
            return np.clip(s, std * 2.0 ** -16, std * 16.0).astype(np.float32)

        def model_bits(steps: np.ndarray) -> float:
            s = steps.astype(np.float64)
            # Closed-loop residual: motion plus the previous frame's reconstruction error,
            # which sits anywhere in the dead zone when most symbols are zero.
            err_var = np.minimum(((1.0 - o.offset) * s) ** 2 / 3.0, std ** 2)
            h_delta = gaussian_rate(np.sqrt(dstd ** 2 + err_var), s, o.offset)
            h_intra = gaussian_rate(std, s, o.offset)
            g = float(o.keyframe_interval)
            return float(np.sum(((g - 1) * h_delta + h_intra) / g))

        e = step_exponent
        if e is None:
            lo, hi = -STEP_LIMIT, STEP_LIMIT   # rate(lo) > target >= rate(hi), decreasing
            while hi - lo > 1:
                mid = (lo + hi) // 2
                if model_bits(steps_for(mid)) <= target:
                    hi = mid
                else:
                    lo = mid
            e = hi
        s = steps_for(e).astype(np.float64)
        err_var = np.minimum(((1.0 - o.offset) * s) ** 2 / 3.0, std ** 2)
        pd = _priors(quantised_gaussian_pmf(np.sqrt(dstd ** 2 + err_var), s, o.offset),
                     N_DELTA_CTX)
        shifts, hpmf = _intra_model(std, s, o.offset)
        pi = _priors(hpmf, N_INTRA_CTX)
        info = {"bitrate_target": float(o.bitrate), "bits_per_frame_target": target,
                "bits_per_frame_model": round(model_bits(steps_for(e)), 3),
                "rho": float(o.rho), "global_step_exponent": e,
                "global_step": 2.0 ** (e / STEP_GRID), "weights_given": weights is not None,
                "delta_std_given": delta_std is not None}
        return cls(model_id=model_id, fps=float(o.fps), steps=s.astype(np.float32),
                   mean=mean.astype(np.float32), clip=(o.clip_sigmas * std).astype(np.float32),
                   prior_delta=pd, prior_intra=pi, offset=float(o.offset), leak=float(o.leak),
                   momentum=float(o.momentum), keyframe_interval=int(o.keyframe_interval),
                   info=info, intra_shift=shifts, momentum_k=momentum_k)

    # --- persistence ----------------------------------------------------------------------

    def to_entries(self) -> tuple[dict, dict[str, np.ndarray]]:
        """Return ``(header, arrays)``: a JSON-able dict and plain arrays for a model file.

        Arrays are named ``codec_steps``, ``codec_mean``, ``codec_clip``,
        ``codec_prior_delta``, ``codec_prior_intra``, ``codec_intra_shift``,
        ``codec_momentum_k``.
        """
        header = {"codec_version": CODEC_VERSION, "model_id": self.model_id,
                  "fps": float(self.fps), "offset": float(self.offset),
                  "leak": float(self.leak), "momentum": float(self.momentum),
                  "keyframe_interval": int(self.keyframe_interval),
                  "n_params": self.n_params, "info": dict(self.info), "hash": self.hash}
        arrays = {f"codec_{k}": np.array(getattr(self, k))
                  for k in ("steps", "mean", "clip", "prior_delta", "prior_intra",
                            "intra_shift", "momentum_k")}
        return header, arrays

    @classmethod
    def from_entries(cls, header: dict, arrays: dict[str, np.ndarray]) -> CodecTable:
        """Rebuild a table from :meth:`to_entries` output; checks version and hash."""
        try:
            if header.get("codec_version") != CODEC_VERSION:
                raise CodecError(f"codec table version {header.get('codec_version')!r} is "
                                 f"not supported (this vsynth reads {CODEC_VERSION})")
            t = cls(model_id=header["model_id"], fps=header["fps"],
                    steps=arrays["codec_steps"], mean=arrays["codec_mean"],
                    clip=arrays["codec_clip"], prior_delta=arrays["codec_prior_delta"],
                    prior_intra=arrays["codec_prior_intra"],
                    intra_shift=arrays["codec_intra_shift"],
                    momentum_k=arrays.get("codec_momentum_k"), offset=header["offset"],
                    leak=header["leak"], momentum=header["momentum"],
                    keyframe_interval=header["keyframe_interval"],
                    info=dict(header.get("info", {})))
        except KeyError as e:
            raise CodecError(f"codec table: missing entry {e}") from e
        except (TypeError, ValueError) as e:
            raise CodecError(f"codec table: bad entry ({e})") from e
        if "hash" in header and header["hash"] != t.hash:
            raise CodecError(f"codec table: stored hash {header['hash']!r} does not match "
                             f"its contents ({t.hash}); the table is corrupt")
        return t

    def save(self, path: str | os.PathLike) -> None:
        """Save as a standalone ``.npz`` (kind ``codec_table``)."""
        header, arrays = self.to_entries()
        save_npz(path, {"kind": _KIND, "format_version": 1, **header}, arrays)

    @classmethod
    def load(cls, path: str | os.PathLike) -> CodecTable:
        """Load a table written by :meth:`save`."""
        try:
            header, arrays = load_npz(path, _KIND, (1,), error=FormatError)
        except FormatError as e:
            raise CodecError(str(e)) from e
        return cls.from_entries(header, arrays)

    # --- identity -------------------------------------------------------------------------

    def _compute_hash(self) -> str:
        h = hashlib.sha256()
        meta = {"codec_version": CODEC_VERSION, "model_id": self.model_id,
                "fps": float(self.fps), "offset": float(self.offset), "leak": float(self.leak),
                "momentum": float(self.momentum),
                "keyframe_interval": int(self.keyframe_interval)}
        h.update(json.dumps(meta, sort_keys=True, separators=(",", ":")).encode())
        for name in ("steps", "mean", "clip", "prior_delta", "prior_intra", "intra_shift",
                     "momentum_k"):
            a = getattr(self, name)
            h.update(name.encode())
            h.update(a.astype(a.dtype.newbyteorder("<")).tobytes())
        return h.hexdigest()[:16]

    @property
    def hash(self) -> str:
        """16 hex digits identifying everything that affects the bitstream."""
        return self._hash  # type: ignore[attr-defined]

    @property
    def hash_bytes(self) -> bytes:
        """:attr:`hash` as 8 bytes (what the HELLO packet carries)."""
        return bytes.fromhex(self.hash)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, CodecTable) and other.hash == self.hash

    def __hash__(self) -> int:
        return hash(self.hash)

    def __repr__(self) -> str:
        return (f"CodecTable(model_id={self.model_id!r}, n_params={self.n_params}, "
                f"fps={self.fps}, hash={self.hash}, info={self.info})")
