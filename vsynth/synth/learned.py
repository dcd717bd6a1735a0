"""The learned synthesis mode: a sliding-window regression from phones to speech parameters.

After Taylor et al., "A deep learning approach for generalized speech animation" (SIGGRAPH
2017). Each frame's phone-sequence features (:mod:`vsynth.synth.features`) predict the
face's speech parameters (shape and appearance, as deviations from the take's mean) over
an *output window* of ``2 V + 1`` frames around it; every frame is then the average of
the ``2 V + 1`` predictions that cover it, which smooths without a separate filter.
Targets are coded in an output basis: a PCA of the training deviations, appearance
weighted against shape, keeping the components that hold ``components`` of the variance.

The regressor is either ridge regression (closed form) or a small ReLU network trained by
Adam (:mod:`vsynth.synth.mlp`), optionally an ensemble of networks that differ only in
their seed. After training, two constants are set on validation sentences
(:mod:`vsynth.evaluate.learn`): ``gain``, which scales the predicted deviation (a
regression shrinks towards the mean), and the lip closure at /p b m/
(:func:`vsynth.synth.lips.close_lips`); and its fast motion
(:class:`~vsynth.synth.fast_motion.FastMotion`), what the regression averages away, added
back within a budget of correlation.

A model is plain arrays and a JSON-able header (:meth:`LearnedModel.to_record`); the
codebook stores it (:mod:`vsynth.codebook.store`).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from vsynth.errors import CodebookError
from vsynth.speech import PHONES
from vsynth.synth.audio_features import AudioSpec, audio_features, n_audio_features
from vsynth.synth.concatenate import pose_features
from vsynth.synth.fast_motion import FastMotion
from vsynth.synth.features import (
    N_PHONES,
    N_VISEMES,
    VISEME_OF,
    FeatureSpec,
    frame_phones,
    phone_features,
    phone_ids,
)
from vsynth.synth.mlp import Training, forward, train_mlp

__all__ = ["LearnedConfig", "LearnedModel", "OffsetModel", "train_learned", "fit_offset",
           "take_features", "RECORD_VERSION", "READABLE_VERSIONS", "training_targets",
           "model_features"]

log = logging.getLogger(__name__)

#: Version of the stored record (header ``version``); bump on any change of its meaning.
#: 2 added the audio window (``config.audio``) and audio-only models (``config.phones``
#: false); a version-1 record is a phone-driven version-2 record. 3 added the fast motion
#: (optional: a version-2 record is a version-3 record without one). 4 made its amplitude
#: follow speech (``speech_gain``, ``pause_gain``; a version-3 one is stationary: both 1).
RECORD_VERSION = 4
READABLE_VERSIONS = (1, 2, 3, 4)

#: One training sentence: speech parameters (n_frames, D), its phones and, for a model
#: with an audio window, its acoustic frames (n_acoustic, n_mels + 3).
TrainSentence = tuple  # (speech, phones) or (speech, phones, acoustic)


@dataclass(frozen=True)
class LearnedConfig:
    """Every training setting of the learned mode.

    Attributes
    ----------
    features : FeatureSpec
    output_window : int
        V: each frame predicts frames ``f - V .. f + V``.
    kind : str
        ``ridge`` or ``mlp``.
    ridge : float
        Ridge penalty relative to the mean feature variance (``ridge``), or the weight decay
        (``mlp``).
    hidden : tuple of int
        Hidden layer widths (``mlp``).
    dropout : float
    epochs : int
    lr : float
    batch : int
    ensemble : int
        Networks averaged (seeds ``seed .. seed + ensemble - 1``).
    seed : int
    components : float
        Variance share the output basis keeps.
    appearance_weight : float
        Share of the output basis's variance given to appearance (shape gets the rest).
    audio : AudioSpec, optional
        The recording's acoustic features in a window around each frame
        (:mod:`vsynth.synth.audio_features`): the audio-driven mode. None: phones only.
    phones : bool
        Use the phone features (False with ``audio``: the model hears, and needs no
        transcript).
    """

    features: FeatureSpec = field(default_factory=FeatureSpec)
    output_window: int = 2
    kind: str = "mlp"
    ridge: float = 1e-4
    hidden: tuple[int, ...] = (256, 256)
    dropout: float = 0.2
    epochs: int = 30
    lr: float = 1e-3
    batch: int = 128
    ensemble: int = 1
    seed: int = 0
    components: float = 0.995
    appearance_weight: float = 0.3
    audio: AudioSpec | None = None
    phones: bool = True

    def __post_init__(self):
        if not self.phones and self.audio is None:
            raise ValueError("a learned model needs phone features, audio features or both")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["hidden"] = list(self.hidden)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> LearnedConfig:
        d = dict(d)
        d["features"] = FeatureSpec(**d.get("features", {}))
        d["hidden"] = tuple(d.get("hidden", ()))
        d["audio"] = None if d.get("audio") is None else AudioSpec(**d["audio"])
        return cls(**d)

    def label(self) -> str:
        """A short name for tables."""
        f = self.features
        core = (f"ridge{self.ridge:g}" if self.kind == "ridge" else
                f"mlp{'x'.join(map(str, self.hidden))}_e{self.epochs}_d{self.dropout:g}"
                + (f"_ens{self.ensemble}" if self.ensemble > 1 else ""))
        inputs = f"W{f.frame_window}_R{f.phone_context}" if self.phones else "nophones"
        if self.audio is not None:
            a = self.audio
            inputs += f"_A{a.window_ms}s{a.step_ms}m{a.n_mels}"
        return f"learned_{core}_{inputs}_V{self.output_window}"


def model_features(config: LearnedConfig, phones, n_frames: int, fps: float,
                   phone_map: np.ndarray | None = None, typical: np.ndarray | None = None,
                   acoustic: np.ndarray | None = None) -> np.ndarray:
    """The unstandardised inputs (n_frames, n_features) of a learned model: phone features
    (:func:`~vsynth.synth.features.phone_features`) then the audio window
    (:func:`~vsynth.synth.audio_features.audio_features`), as the config asks.

    Raises
    ------
    ValueError
        For phones or acoustic frames the config needs and was not given.
    """
    cols = []
    if config.phones:
        if not phones:
            raise ValueError("this learned model needs the phones (a transcript)")
        cols.append(phone_features(phones, n_frames, fps, config.features, phone_map,
                                   typical))
    if config.audio is not None:
        if acoustic is None:
            raise ValueError("this learned model needs the recording's acoustic features")
        cols.append(audio_features(acoustic, n_frames, fps, config.audio))
    return np.concatenate(cols, 1)


@dataclass
class OffsetModel:
    """The mean face of a take, from its head pose and what it says.

    Speech parameters are predicted as deviations from the take's mean; this places them.
    A take's mean goes with its head pose (head turn and tilt leak into the shape
    parameters, as :func:`~vsynth.synth.concatenate.pose_mean` models) and with its phones
    (a sentence of open vowels has a more open mean mouth): ridge regression from
    :func:`take_features` to the take means of the training sentences.

    Attributes
    ----------
    mean, scale : ndarray, shape (F,)
        Feature standardisation.
    coef : ndarray, shape (F, D)
    intercept : ndarray, shape (D,)
    """

    mean: np.ndarray
    scale: np.ndarray
    coef: np.ndarray
    intercept: np.ndarray

    def __call__(self, phones, n_frames: int, fps: float, pose: np.ndarray) -> np.ndarray:
        """The expected mean speech parameters (D,) of a take."""
        x = (take_features(phones, n_frames, fps, pose) - self.mean) / self.scale
        return self.intercept + x @ self.coef


def take_features(phones, n_frames: int, fps: float, pose: np.ndarray) -> np.ndarray:
    """A take's head-pose features (4, :func:`~vsynth.synth.concatenate.pose_features`) and
    the share of its frames in each viseme class (N_VISEMES)."""
    k, _ = frame_phones(phones, n_frames, fps)
    vis = VISEME_OF[phone_ids(phones)]
    share = np.bincount(vis[k], minlength=N_VISEMES) / max(len(k), 1)
    return np.concatenate([pose_features(np.asarray(pose, np.float64)), share])


def fit_offset(takes: Sequence[tuple[np.ndarray, Sequence]], fps: float, ridge: float
               ) -> OffsetModel:
    """Fit an :class:`OffsetModel` to takes ``(params (n_frames, n_params), phones)`` (the
    separate layout: pose in columns 0-3, speech parameters from column 6)."""
    X = np.stack([take_features(ph, len(p), fps, np.asarray(p, np.float64)[:, :4].mean(0))
                  for p, ph in takes])
    Y = np.stack([np.asarray(p, np.float64)[:, 6:].mean(0) for p, _ in takes])
    mean, scale = X.mean(0), X.std(0)
    scale = np.where(scale > 1e-9, scale, 1.0)
    Z = (X - mean) / scale
    ym = Y.mean(0)
    coef = np.linalg.solve(Z.T @ Z + ridge * len(Z) * np.eye(Z.shape[1]), Z.T @ (Y - ym))
    return OffsetModel(mean, scale, coef, ym)


@dataclass
class LearnedModel:
    """A trained model: feature standardisation, regressors, output basis, post-settings.

    Attributes
    ----------
    config : LearnedConfig
    fps : float
    phone_map : ndarray, shape (N_PHONES,), int
        Stand-in phone of each phone (the codebook's).
    typical : ndarray, shape (N_PHONES,)
        Median training duration of each phone (s).
    x_mean, x_scale : ndarray, shape (n_features,)
    members : list of list of (W, b)
        Each ensemble member's layers (one linear layer for ridge).
    basis : ndarray, shape (K, D)
        Output basis rows, in weighted units.
    weights : ndarray, shape (D,)
        Per-parameter weight of the basis (deviation = (z @ basis) / weights).
    z_scale : float
        Scale of the coded targets.
    gain : float
        Predicted deviations are multiplied by it.
    closure : dict
        ``strength`` (0 = off), ``target`` (model-frame opening) for
        :func:`~vsynth.synth.lips.close_lips`; ``direction`` is in :attr:`closure_direction`.
    closure_direction : ndarray, shape (D,)
    offset : OffsetModel, optional
        Places the deviations for a take (default: the synthesiser's pose-conditioned
        codebook mean).
    fast_motion : FastMotion, optional
        Fast motion added to the placed parameters (None: none; see
        :mod:`vsynth.synth.fast_motion`).
    info : dict
        How the model was trained and chosen (JSON-able): sentences, validation table.
    """

    config: LearnedConfig
    fps: float
    phone_map: np.ndarray
    typical: np.ndarray
    x_mean: np.ndarray
    x_scale: np.ndarray
    members: list
    basis: np.ndarray
    weights: np.ndarray
    z_scale: float
    gain: float = 1.0
    closure: dict = field(default_factory=lambda: {"strength": 0.0, "target": 0.0})
    closure_direction: np.ndarray | None = None
    offset: OffsetModel | None = None
    fast_motion: FastMotion | None = None
    info: dict = field(default_factory=dict)

    @property
    def n_speech(self) -> int:
        return self.basis.shape[1]

    @property
    def hears(self) -> bool:
        """Whether the model reads the recording (an audio window)."""
        return self.config.audio is not None

    def features(self, phones, n_frames: int, acoustic: np.ndarray | None = None
                 ) -> np.ndarray:
        """Standardised features (n_frames, n_features), float32."""
        X = model_features(self.config, phones, n_frames, self.fps, self.phone_map,
                           self.typical, acoustic)
        return ((X - self.x_mean) / self.x_scale).astype(np.float32)

    def predict(self, phones: Sequence[tuple[str, float, float]] | None, n_frames: int,
                acoustic: np.ndarray | None = None) -> np.ndarray:
        """Speech-parameter deviations from the take's mean (n_frames, D), gain applied.

        ``phones`` may be None for an audio-only model; ``acoustic`` (n_acoustic,
        n_mels + 3) is needed by a model that hears."""
        Z = self.features(phones, n_frames, acoustic)
        out = np.mean([forward(m, Z) for m in self.members], 0)
        V, K = self.config.output_window, self.basis.shape[0]
        z = overlap_average(out.reshape(n_frames, 2 * V + 1, K)) * self.z_scale
        return self.gain * ((z @ self.basis) / self.weights)

    # ---- persistence ----------------------------------------------------------------
    def to_record(self) -> tuple[dict, dict[str, np.ndarray]]:
        """``(header, arrays)``: JSON-able settings and plain numeric arrays."""
        header = {"version": RECORD_VERSION, "config": self.config.to_dict(),
                  "fps": self.fps, "z_scale": self.z_scale, "gain": self.gain,
                  "closure": dict(self.closure), "info": self.info,
                  "fast_motion": (None if self.fast_motion is None
                                  else self.fast_motion.to_record()[0]),
                  "layers": [len(m) for m in self.members]}
        arrays = {"phone_map": self.phone_map, "typical": self.typical,
                  "x_mean": self.x_mean, "x_scale": self.x_scale, "basis": self.basis,
                  "weights": self.weights,
                  "closure_direction": (np.zeros(self.n_speech) if self.closure_direction
                                        is None else self.closure_direction)}
        for j, m in enumerate(self.members):
            for i, (W, b) in enumerate(m):
                arrays[f"m{j}_W{i}"], arrays[f"m{j}_b{i}"] = W, b
        if self.offset is not None:
            o = self.offset
            arrays.update(offset_mean=o.mean, offset_scale=o.scale, offset_coef=o.coef,
                          offset_intercept=o.intercept)
        if self.fast_motion is not None:
            arrays.update(self.fast_motion.to_record()[1])
        return header, {k: np.asarray(v) for k, v in arrays.items()}

    @classmethod
    def from_record(cls, header: dict, arrays: dict[str, np.ndarray],
                    where: str = "learned model") -> LearnedModel:
        """Rebuild a model from :meth:`to_record`'s output, checking every shape.

        Raises
        ------
        CodebookError
            For an unknown version, a missing array or inconsistent shapes.
        """
        if header.get("version") not in READABLE_VERSIONS:
            raise CodebookError(f"{where}: learned-model version {header.get('version')!r} "
                                f"is not supported (this vsynth reads {READABLE_VERSIONS}); "
                                "re-run 'vsynth codebook learn'")
        try:
            config = LearnedConfig.from_dict(header["config"])
            members = [[(np.asarray(arrays[f"m{j}_W{i}"], np.float32),
                         np.asarray(arrays[f"m{j}_b{i}"], np.float32)) for i in range(n)]
                       for j, n in enumerate(header["layers"])]
            m = cls(config=config, fps=float(header["fps"]),
                    phone_map=np.asarray(arrays["phone_map"], np.int64),
                    typical=np.asarray(arrays["typical"], np.float64),
                    x_mean=np.asarray(arrays["x_mean"], np.float32),
                    x_scale=np.asarray(arrays["x_scale"], np.float32), members=members,
                    basis=np.asarray(arrays["basis"], np.float64),
                    weights=np.asarray(arrays["weights"], np.float64),
                    z_scale=float(header["z_scale"]), gain=float(header["gain"]),
                    closure={k: float(v) for k, v in header["closure"].items()},
                    closure_direction=np.asarray(arrays["closure_direction"], np.float64),
                    offset=None if "offset_coef" not in arrays else OffsetModel(
                        *(np.asarray(arrays[f"offset_{k}"], np.float64)
                          for k in ("mean", "scale", "coef", "intercept"))),
                    fast_motion=None if header.get("fast_motion") is None
                    else FastMotion.from_record(header["fast_motion"], arrays),
                    info=dict(header.get("info", {})))
        except (KeyError, TypeError, ValueError) as e:
            raise CodebookError(f"{where}: inconsistent learned model "
                                f"({type(e).__name__}: {e})") from e
        m._check(where)
        return m

    def _check(self, where: str) -> None:
        F, (K, D) = len(self.x_mean), self.basis.shape
        V = self.config.output_window
        sizes_ok = bool(self.members) and all(
            len(mem) >= 1 and mem[0][0].shape[0] == F and mem[-1][0].shape[1] ==
            (2 * V + 1) * K and all(W.shape[1] == b.shape[0] for W, b in mem) and all(
                a[0].shape[1] == b[0].shape[0] for a, b in zip(mem[:-1], mem[1:], strict=True))
            for mem in self.members)
        c = self.config
        n_feat = (phone_features([("sil", 0.0, 0.1)], 2, self.fps, c.features).shape[1]
                  if c.phones else 0) + (0 if c.audio is None else n_audio_features(c.audio))
        checks = [(self.phone_map.shape == (N_PHONES,) and self.phone_map.min() >= 0
                   and self.phone_map.max() < N_PHONES, "phone_map"),
                  (self.typical.shape == (N_PHONES,) and np.all(self.typical > 0), "typical"),
                  (self.x_scale.shape == (F,) and F == n_feat and np.all(self.x_scale > 0),
                   "feature scaling"),
                  (sizes_ok, "layer shapes"),
                  (self.weights.shape == (D,) and np.all(self.weights > 0), "weights"),
                  (self.closure_direction.shape == (D,), "closure direction"),
                  (self.offset is None or (
                      self.offset.coef.shape == (len(self.offset.mean), D)
                      and self.offset.mean.shape == self.offset.scale.shape
                      == (4 + N_VISEMES,) and self.offset.intercept.shape == (D,)),
                   "offset model"),
                  (self.fast_motion is None or self.fast_motion.basis.shape[1] == D,
                   "fast motion"),
                  (all(np.all(np.isfinite(a)) for mem in self.members for layer in mem
                       for a in layer) and np.all(np.isfinite(self.basis)), "finite weights"),
                  (self.fps > 0 and np.isfinite(self.gain) and self.z_scale > 0, "constants")]
        bad = [what for ok, what in checks if not ok]
        if bad:
            raise CodebookError(f"{where}: inconsistent learned model: {', '.join(bad)}")


def overlap_average(windows: np.ndarray) -> np.ndarray:
    """Average overlapping output windows (n, 2V + 1, K) -> (n, K): frame ``f`` averages
    the predictions of the windows centred on ``f - V .. f + V`` that exist."""
    n, w, K = windows.shape
    V = (w - 1) // 2
    out = np.zeros((n, K), np.float64)
    count = np.zeros(n)
    for j in range(w):
        o = j - V  # window centred on f predicts f + o
        lo, hi = max(0, -o), min(n, n - o)
        out[lo + o:hi + o] += windows[lo:hi, j]
        count[lo + o:hi + o] += 1
    return out / count[:, None]


def stack_windows(Y: np.ndarray, V: int) -> np.ndarray:
    """Output windows (n, (2V + 1) K) of targets (n, K): row f holds ``Y[f - V .. f + V]``
    (held at the sentence's ends)."""
    n = len(Y)
    idx = np.clip(np.arange(n)[:, None] + np.arange(-V, V + 1)[None], 0, n - 1)
    return Y[idx].reshape(n, -1)


def training_targets(speech: np.ndarray) -> np.ndarray:
    """A take's targets: its speech parameters minus their mean (n_frames, D)."""
    s = np.asarray(speech, np.float64)
    return s - s.mean(0)


def _output_basis(devs: np.ndarray, n_shape: int, appearance_weight: float, keep: float
                  ) -> tuple[np.ndarray, np.ndarray]:
    """PCA rows (K, D) of the weighted deviations and the per-parameter weights (D,)."""
    D = devs.shape[1]
    var = devs.var(0)
    w = np.ones(D)
    if 0 < n_shape < D:  # shape and appearance blocks get fixed shares of the variance
        vs, va = var[:n_shape].sum(), var[n_shape:].sum()
        w[:n_shape] = np.sqrt((1 - appearance_weight) / max(vs, 1e-12))
        w[n_shape:] = np.sqrt(appearance_weight / max(va, 1e-12))
    else:
        w[:] = np.sqrt(1.0 / max(var.sum(), 1e-12))
    _, s, vt = np.linalg.svd(devs * w, full_matrices=False)
    share = np.cumsum(s ** 2) / max((s ** 2).sum(), 1e-300)
    K = int(min(np.searchsorted(share, keep) + 1, len(s)))
    return vt[:K], w


def typical_durations(sentences: Sequence[TrainSentence]) -> np.ndarray:
    """Median duration (s) of each phone over the sentences (0.08 s for unseen phones)."""
    durs: dict[str, list] = {}
    for s in sentences:
        for p, a, b in s[1] or ():
            durs.setdefault(p, []).append(b - a)
    return np.array([max(float(np.median(durs[p])), 1e-3) if p in durs else 0.08
                     for p in PHONES])


def train_learned(sentences: Sequence[TrainSentence], config: LearnedConfig, fps: float,
                  n_shape: int, phone_map: np.ndarray | None = None,
                  on_epoch: Callable[[int, LearnedModel], None] | None = None
                  ) -> LearnedModel:
    """Train a learned model on tracked, aligned sentences (deterministic for a config).

    Parameters
    ----------
    sentences : sequence of (speech (n_frames, D), phones[, acoustic])
        Speech parameters in the separate layout (shape then appearance), absolute; with
        ``config.audio``, the take's acoustic frames (n_acoustic, n_mels + 3) third.
    config : LearnedConfig
    fps : float
    n_shape : int
        The first ``n_shape`` of the D columns are shape parameters.
    phone_map : ndarray, shape (N_PHONES,), optional
        Stand-in phone of each phone (default: every phone itself).
    on_epoch : callable, optional
        ``on_epoch(epoch, model)`` after each epoch of the (first) network, with the
        model so far: for choosing the epoch count on validation.
    """
    if not sentences:
        raise ValueError("no training sentences")
    if config.kind not in ("ridge", "mlp"):
        raise ValueError(f"unknown learned-model kind {config.kind!r}")
    pmap = np.arange(N_PHONES) if phone_map is None else np.asarray(phone_map, np.int64)
    typical = typical_durations(sentences)
    inputs = (model_features(config, s[1], len(s[0]), fps, pmap, typical,
                             s[2] if len(s) > 2 else None) for s in sentences)
    Z, x_mean, x_scale = _standardised_inputs(inputs, sum(len(s[0]) for s in sentences))
    devs = [training_targets(s[0]) for s in sentences]
    basis, w = _output_basis(np.concatenate(devs), n_shape, config.appearance_weight,
                             config.components)
    codes = [(d * w) @ basis.T for d in devs]
    z_scale = float(np.concatenate(codes).std(0).max()) or 1.0
    V = config.output_window
    Y = np.concatenate([stack_windows(c / z_scale, V) for c in codes])
    model = LearnedModel(config, float(fps), pmap, typical, x_mean.astype(np.float32),
                         x_scale.astype(np.float32), [], basis, w, z_scale)
    log.info("learned %s: %d frames, %d features, %d outputs (%d components x %d frames)",
             config.kind, len(Z), Z.shape[1], Y.shape[1], len(basis), 2 * V + 1)
    if config.kind == "ridge":
        model.members = [_ridge(Z, Y, config.ridge)]
        return model
    for j in range(config.ensemble):
        cb = None
        if on_epoch is not None and j == 0:
            def cb(epoch, layers):
                on_epoch(epoch, replace(model, members=[layers]))
        training = Training(config.hidden, config.epochs, config.seed + j, config.lr,
                            config.batch, config.dropout, weight_decay=config.ridge)
        model.members.append(train_mlp(Z, Y, training, on_epoch=cb))
    return model


#: Rows a block of the inputs is widened to float64 in (so a fit never holds a float64
#: copy of all its inputs: at 300 sentences and an audio window they are 200 MB).
_BLOCK = 4096


def _standardised_inputs(blocks, n_rows: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The sentences' input blocks (an iterable of (n_i, F) arrays, ``n_rows`` rows in
    all) stacked as float32, then standardised in place.

    Returns
    -------
    Z : ndarray, (sum n_i, F) float32
    mean, scale : ndarray, (F,) float64
        The columns' mean and standard deviation (1 for a constant column, which stays
        at zero).
    """
    Z, at = None, 0
    for b in blocks:
        if Z is None:
            Z = np.empty((n_rows, b.shape[1]), np.float32)
        Z[at:at + len(b)] = b
        at += len(b)
    if at != n_rows:
        raise ValueError(f"inputs of {at} frames for {n_rows} targets")
    mean = sum(Z[i:i + _BLOCK].sum(0, dtype=np.float64) for i in range(0, len(Z), _BLOCK))
    mean = mean / len(Z)
    var = sum(((Z[i:i + _BLOCK] - mean) ** 2).sum(0) for i in range(0, len(Z), _BLOCK))
    scale = np.sqrt(var / len(Z))
    scale = np.where(scale > 1e-6, scale, 1.0)  # constant columns stay at zero
    for i in range(0, len(Z), _BLOCK):
        Z[i:i + _BLOCK] = (Z[i:i + _BLOCK] - mean) / scale
    return Z, mean, scale


def _ridge(Z: np.ndarray, Y: np.ndarray, alpha: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """One linear layer by ridge regression on standardised inputs (intercept unpenalised);
    the normal equations are summed in float64 blocks of rows."""
    ym = Y.mean(0)
    G = np.zeros((Z.shape[1], Z.shape[1]))
    B = np.zeros((Z.shape[1], Y.shape[1]))
    for i in range(0, len(Z), _BLOCK):
        z = Z[i:i + _BLOCK].astype(np.float64)
        G += z.T @ z
        B += z.T @ (Y[i:i + _BLOCK] - ym)
    G[np.diag_indices_from(G)] += alpha * len(Z)
    W = np.linalg.solve(G, B)
    return [(W.astype(np.float32), ym.astype(np.float32))]
