"""The evaluation protocol: synthesise held-out (or left-out) sentences, compare with tracks.

For every test sentence the synthesiser is given that sentence's *real* phone timings, so
real and synthetic tracks are frame-aligned, and either

- ``heldout``: a codebook built from other sentences only (the test sentences were never
  in it), or
- ``loo``: the codebook of the training corpus with the test sentence's own units excluded
  (leave-one-sentence-out; the baselines are refitted without it too).

Only the speech parameters (``bs``, ``ba``; or ``c``) are synthesised. The head pose and the
photometric gain / offset are taken from the real track for the comparison — the
synthesiser does not predict where the head is; in use it keeps the head still at the
background frame, or composites into background footage that supplies it. The
synthesiser is given one *background frame* per take (:func:`background_frame`: the take's
mean pose and photometric values). With ``centre`` (the default) its speech parameters are
centred unit deviations placed at an offset that is either the codebook's pooled mean
(``pose_offset=False``, a still head) or the mean that the codebook's takes with that head
pose have (``pose_offset=True``: head turn and tilt leak into the shape parameters, and
the head's position and size in the frame predict part of that). Neither uses the test
take's own shape or appearance parameters. The metric ``rms_landmarks_mouth_px_take``
additionally reports the mouth error after moving the synthetic track to the take's own
mean (an oracle offset); it is labelled as such and not used for the targets.

Metrics per sentence (mean and 95 % t interval over sentences in the summary):

- ``corr_shape{k}``, ``corr_app{k}`` (k = 1..5) and their means ``corr_shape5_mean``,
  ``corr_app5_mean``; ``corr_all_mean`` over every shape and appearance parameter;
- ``corr_mouth{k}`` (k = 1..3), ``corr_mouth3_mean``: the mouth parameters
  (:class:`~vsynth.evaluate.metrics.MouthBasis`, a pooled PCA fitted on the training
  tracks); ``corr_mouthw{k}``, ``corr_mouthw3_mean``: the same with the PCA of
  within-take motion (each sentence's mean removed first), a diagnostic;
- ``rms_landmarks_face_px``, ``rms_landmarks_mouth_px`` (iBUG 48-67): model landmarks of the
  real track against those of the synthetic one;
- ``mouth_amplitude_ratio`` (std of the synthetic inner-lip opening over the real one's),
  ``bilabial_gap_ratio`` (smallest opening at /p b m/, synthetic over real) and
  ``av_lag_ms`` (the lag maximising the correlation of the two openings; positive: the
  synthetic mouth is late), from :func:`~vsynth.synth.lips.lip_gap` of the image landmarks
  (68-point models only);
- ``rms_pixels_face``, ``rms_pixels_mouth``: both tracks rendered through the model (no
  camera noise), RMS over channels inside the intersection of the two face masks (where
  both faces are drawn: a contour mismatch is the landmark error's business), and inside the
  mouth box (the box around both frames' mouth points, padded by ``MOUTH_PAD`` of the
  mouth width) within that mask; on every ``pixel_every``-th frame.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from vsynth.codebook import MODES, build_codebook
from vsynth.errors import VsynthError
from vsynth.evaluate.baselines import DominanceBaseline, PhoneMeanBaseline, oracle_selections
from vsynth.evaluate.metrics import (
    MOUTH,
    MouthBasis,
    amplitude_ratio,
    av_lag,
    bilabial_gap_ratio,
    correlation,
    mean_ci,
    rms_pixels,
    rms_points,
)
from vsynth.fit import load_track
from vsynth.model import FaceModel
from vsynth.speech import phones_from_textgrid, read_textgrid
from vsynth.speech.acoustic import N_EXTRA, recording_acoustics
from vsynth.synth import FALLBACK_MODE, LEARNED_MODES, Synthesiser, SynthesisOptions
from vsynth.synth.concatenate import pooled_mean, pose_mean
from vsynth.synth.features import speech_frames
from vsynth.synth.learned import LearnedModel
from vsynth.synth.lips import lip_gap

__all__ = ["EvalSentence", "Setting", "read_params", "load_sentences", "default_settings",
           "Sweep", "SPEECH_METRICS", "with_acoustics",
           "Evaluator", "METRICS", "MOUTH_PAD", "TIE", "best_setting"]

log = logging.getLogger(__name__)

#: Padding of the mouth box for pixel errors, as a fraction of the mouth width.
MOUTH_PAD = 0.15

METRICS = ([f"corr_shape{k}" for k in range(1, 6)] + ["corr_shape5_mean"]
           + [f"corr_app{k}" for k in range(1, 6)] + ["corr_app5_mean", "corr_all_mean"]
           + [f"corr_mouth{k}" for k in range(1, 4)] + ["corr_mouth3_mean"]
           + [f"corr_mouthw{k}" for k in range(1, 4)] + ["corr_mouthw3_mean"]
           + ["rms_landmarks_face_px", "rms_landmarks_mouth_px", "rms_landmarks_mouth_px_take",
              "rms_pixels_face", "rms_pixels_mouth", "mouth_amplitude_ratio",
              "bilabial_gap_ratio", "av_lag_ms"])
#: The metrics also taken over speech frames only (as ``NAME_speech``).
SPEECH_METRICS = ([k for k in METRICS if k.startswith("corr_")]
                  + ["rms_landmarks_face_px", "rms_landmarks_mouth_px", "mouth_amplitude_ratio"])
METRICS = METRICS + [f"{k}_speech" for k in SPEECH_METRICS]


@dataclass
class EvalSentence:
    """A tracked, phone-aligned sentence: parameters (n_frames, n_params), phones, the
    video it was tracked from and its words (both where known), and the acoustic frames
    (n_acoustic, n_mels + 3) of its recording where the audio-driven mode needs them
    (:func:`with_acoustics`)."""

    name: str
    params: np.ndarray
    phones: list
    source: str = ""
    words: list = field(default_factory=list)
    acoustic: np.ndarray | None = field(default=None, repr=False)


@dataclass(frozen=True)
class Setting:
    """One row of the evaluation: the synthesiser with ``options``, or a baseline."""

    label: str
    kind: str = "synth"  # synth | learned | blend | audio | phone_mean | dominance | oracle
    options: SynthesisOptions = field(default_factory=SynthesisOptions)
    pixels: bool = True
    learned: LearnedModel | None = field(default=None, compare=False, repr=False)

    def describe(self) -> dict:
        o = self.options
        d = {"label": self.label, "kind": self.kind, "mode": o.mode, "n": o.n_best,
             "context": o.context, "decay": o.decay, "smoothing": o.smoothing,
             "centre": o.centre, "overlap": o.overlap, "pose_offset": o.pose_offset}
        if self.learned is not None:
            d.update(mode=self.kind if self.kind in ("audio", "blend") else "learned",
                     learned=self.learned.config.to_dict(),
                     gain=self.learned.gain, closure=dict(self.learned.closure),
                     fast_motion=None if self.learned.fast_motion is None else
                     self.learned.fast_motion.to_record()[0])
        return d

    @classmethod
    def from_description(cls, d: dict, pixels: bool = True) -> Setting:
        """A unit-selection or baseline setting back from :meth:`describe`."""
        return cls(d["label"], d["kind"], SynthesisOptions.from_record(d), pixels)


#: A track with more than this share of frames the tracker lost is not used.
MAX_LOST = 0.2


def read_params(path: str | os.PathLike, model_id: str | None = None,
                max_lost: float = MAX_LOST) -> np.ndarray:
    """Per-frame parameters from a vsynth track file or a plain ``.npz`` with ``params``.

    Lost frames of a track file are interpolated; a track that lost more than
    ``max_lost`` of its frames raises VsynthError.
    """
    with np.load(path, allow_pickle=False) as z:
        plain = "__header__" not in z.files and "header" not in z.files
        if plain and "params" in z.files:
            return np.asarray(z["params"], np.float32)
    tr = load_track(path, model_id)  # else the tracker's own format
    P = np.array(tr.params, np.float32)
    lost = ~np.asarray(tr.converged, bool)
    if lost.mean() > max_lost:
        raise VsynthError(f"{path}: the tracker lost {lost.sum()} of {len(lost)} frames")
    if lost.any() and (~lost).sum() >= 2:  # interpolate frames the tracker lost
        t, ok = np.arange(len(P)), np.flatnonzero(~lost)
        for k in range(P.shape[1]):
            P[lost, k] = np.interp(t[lost], ok, P[ok, k])
    return P


def _clip_phones(phones, n_frames: int, fps: float) -> list:
    """Phones as (label, start, end) tuples, cut to the frames' duration."""
    dur = n_frames / fps
    out = []
    for p in phones:
        label, a, b = (p.label, p.start, p.end) if hasattr(p, "label") else p
        a, b = float(min(a, dur)), float(min(b, dur))
        if b > a or not out:
            out.append((label, a, max(a, b)))
    return out


def load_sentences(track_dir, align_dir, names: Sequence[str] | None = None,
                   model_id: str | None = None, fps: float = 25.0,
                   track_suffix: str = ".npz") -> list[EvalSentence]:
    """Tracks ``track_dir/NAME.npz`` with phones ``align_dir/NAME.TextGrid`` (both present)."""
    track_dir, align_dir = Path(track_dir), Path(align_dir)
    if names is None:
        names = sorted(p.name[:-len(track_suffix)] for p in track_dir.glob(f"*{track_suffix}"))
    out = []
    for name in names:
        tp, ap = track_dir / f"{name}{track_suffix}", align_dir / f"{name}.TextGrid"
        if not (tp.is_file() and ap.is_file()):
            log.warning("%s: no track or no alignment, skipped", name)
            continue
        try:
            P = read_params(tp, model_id)
        except VsynthError as e:
            log.warning("%s: skipped (%s)", name, e)
            continue
        words = read_textgrid(ap).get("words", [])
        out.append(EvalSentence(name, P, _clip_phones(phones_from_textgrid(ap), len(P), fps),
                                _track_source(tp), [tuple(w) for w in words]))
    return out


def with_acoustics(sentences: Sequence[EvalSentence], n_mels: int = 40,
                   audio_dir: str | os.PathLike | None = None) -> list[EvalSentence]:
    """The sentences with their recordings' acoustic frames (:attr:`EvalSentence.acoustic`).

    The recording is ``audio_dir/NAME.*`` (a ``.wav`` or the corpus's ``.mpg``) when
    ``audio_dir`` is a folder, ``audio_dir[NAME]`` when it is a mapping of names to files,
    else the video the track was made from (``source``). Frames already present with
    ``n_mels`` bands are kept.

    Raises
    ------
    VsynthError
        For a sentence whose recording cannot be found or read.
    """
    out = []
    for s in sentences:
        if s.acoustic is not None and s.acoustic.shape[1] == n_mels + N_EXTRA:
            out.append(s)
            continue
        out.append(replace(s, acoustic=recording_acoustics(_recording(s, audio_dir), n_mels)))
    return out


def _recording(s: EvalSentence, audio_dir) -> Path:
    if isinstance(audio_dir, dict):
        p = audio_dir.get(s.name)
        if p is None or not Path(p).is_file():
            raise VsynthError(f"{s.name}: no recording ({p or 'none given'})")
        return Path(p)
    if audio_dir is not None:
        for ext in (".wav", ".mpg", ".mp4", ".flac"):
            p = Path(audio_dir) / f"{s.name}{ext}"
            if p.is_file():
                return p
        raise VsynthError(f"{s.name}: no recording in {audio_dir} (NAME.wav or NAME.mpg)")
    if not s.source or not Path(s.source).is_file():
        raise VsynthError(f"{s.name}: the video it was tracked from ({s.source or 'unknown'}) "
                          "is not there to hear; give the recordings' folder")
    return Path(s.source)


def _track_source(path) -> str:
    """The video a vsynth track file was made from ("" for other files)."""
    try:
        return load_track(path).source
    except VsynthError:
        return ""


def default_settings(ns: Sequence[int] = range(1, 11), modes: Sequence[str] = MODES,
                     contexts: Sequence[int] = (0, 1, 2), pixel_contexts: Sequence[int] = (1,),
                     base: SynthesisOptions | None = None,
                     context_ns: Sequence[int] | None = None) -> list[Setting]:
    """The sweep (every mode x n x C) and the baselines.

    ``context_ns`` limits the n values swept for context widths other than 1 (the paper's
    C = 1 always gets every n in ``ns``); default: all of ``ns``.
    """
    base = base or SynthesisOptions()
    raw = replace(base, centre=False, pose_offset=False, overlap=0.0)
    out = [Setting("baseline_phone_mean", "phone_mean", raw),
           Setting("baseline_nearest", "synth", replace(raw, mode="separate", n_best=1,
                                                        context=1)),
           Setting("baseline_dominance", "dominance", raw),
           Setting("baseline_phone_mean_pose", "phone_mean", replace(raw, pose_offset=True))]
    for mode in modes:
        for c in contexts:
            for n in (ns if c == 1 or context_ns is None else context_ns):
                o = replace(base, mode=mode, n_best=int(n), context=int(c))
                out.append(Setting(f"{mode}_C{c}_n{n}", "synth", o, c in pixel_contexts))
    return out


@dataclass(frozen=True)
class Sweep:
    """The unit-selection settings an evaluation sweeps (and chooses from on validation).

    Attributes
    ----------
    ns, modes, contexts, context_ns
        As :func:`default_settings`.
    base : SynthesisOptions
        The options every setting starts from.
    on_test : bool
        Also measure the whole sweep on the test sentences, as a diagnostic (the paper's
        Figs. 3 and 4); nothing is chosen from it.
    """

    ns: Sequence[int] = range(1, 11)
    modes: Sequence[str] = MODES
    contexts: Sequence[int] = (0, 1, 2)
    context_ns: Sequence[int] | None = None
    base: SynthesisOptions = SynthesisOptions()
    on_test: bool = True

    def settings(self) -> list[Setting]:
        """:func:`default_settings` of the sweep, with pixel errors at C = 1."""
        return default_settings(self.ns, self.modes, self.contexts, pixel_contexts=(1,),
                                base=self.base, context_ns=self.context_ns)


def _landmarks(model: FaceModel, P: np.ndarray) -> np.ndarray:
    """Image landmarks (n_frames, n_points, 2) of separate-layout parameters, vectorised."""
    L = model.layout
    X = model.shape.instance(P[:, L["shape"]].astype(np.float64))
    q = P[:, L["pose"]].astype(np.float64)
    a, b, tx, ty = (q[:, i, None] for i in range(4))
    x, y = X[..., 0], X[..., 1]
    return np.stack([a * x - b * y + tx, b * x + a * y + ty], -1)


def background_frame(params: np.ndarray) -> np.ndarray:
    """The frame the synthesiser is given as background for a test take: the take's mean
    head pose and photometric values (speech parameters at their mean; not used)."""
    return np.asarray(params, np.float64).mean(0).astype(np.float32)


def _fit_length(tr: np.ndarray, n: int) -> np.ndarray:
    if len(tr) >= n:
        return tr[:n]
    return np.concatenate([tr, np.repeat(tr[-1:], n - len(tr), 0)])


class Evaluator:
    """Runs settings over test sentences and collects per-sentence metrics.

    Parameters
    ----------
    model : FaceModel
    train : list of EvalSentence
        The codebook's sentences.
    test : list of EvalSentence, optional
        Held-out sentences; ``None`` evaluates ``train`` leave-one-sentence-out
        (``loo_names`` restricts which of them are tested).
    pixel_every : int
        Pixel errors on every ``pixel_every``-th frame (0: no pixel errors).
    """

    def __init__(self, model: FaceModel, train: Sequence[EvalSentence],
                 test: Sequence[EvalSentence] | None = None, pixel_every: int = 10,
                 loo_names: Sequence[str] | None = None, mouth_k: int = 3,
                 fps: float = 25.0):
        if not train:
            raise VsynthError("no training sentences")
        self.model = model
        self.cb = build_codebook(model, [(s.name, s.params, s.phones) for s in train], fps)
        self.synth = Synthesiser(model, self.cb)
        self.protocol = "loo" if test is None else "heldout"
        if test is None:
            idx = {s.name: i for i, s in enumerate(train)}
            pick = train if loo_names is None else [s for s in train if s.name in set(loo_names)]
            self.tests = [(s, frozenset({idx[s.name]})) for s in pick]
        else:
            clash = {s.name for s in test} & set(self.cb.names)
            if clash:
                raise VsynthError(f"held-out sentences are in the codebook: {sorted(clash)[:5]}")
            self.tests = [(s, frozenset()) for s in test]
        # The mouth is iBUG 48-67; a model with other markup (tests) uses all its points.
        self.mouth_index = MOUTH if model.shape.n_points >= 68 else np.arange(
            model.shape.n_points)
        lms = [_landmarks(model, s.params) for s in train]
        self.mouth = MouthBasis(np.concatenate(lms), mouth_k, self.mouth_index)
        groups = np.concatenate([np.full(len(x), i) for i, x in enumerate(lms)])
        self.mouth_within = MouthBasis(np.concatenate(lms), mouth_k, self.mouth_index, groups)
        self.pixel_every = pixel_every
        self._phone_mean = None
        self._dominance = None
        self.size = tuple(model.settings.get("image_size", (288, 360)))

    # ---- one trajectory -------------------------------------------------------------
    def speech(self, setting: Setting, phones, exclude, rest=None, real=None,
               acoustic=None, n_frames: int | None = None) -> np.ndarray:
        """Synthetic speech parameters (n_frames, n_shape + n_appearance).

        ``rest`` (n_params,) is the background frame: its head pose places the speech
        parameters' offset when the options ask for it (``pose_offset``). ``real``
        (n_frames, n_params), the real track, is read by the ``oracle`` diagnostic only.
        ``acoustic`` (the recording's acoustic frames) and ``n_frames`` drive an ``audio``
        setting; an audio-only model is not given the phones.
        """
        o = setting.options
        if setting.kind == "audio":
            if acoustic is None:
                raise VsynthError("an audio-driven setting needs the sentences' acoustic "
                                  "frames (with_acoustics)")
            lm = setting.learned
            return self.synth.audio_trajectory(
                acoustic, n_frames, phones if lm.config.phones else None, rest, lm,
                replace(o, mode="learned"))[:, 6:]
        if setting.kind in LEARNED_MODES:  # blend: as the model's info records
            syn = Synthesiser(self.model, self.cb, learned=setting.learned)
            return syn.trajectory(phones, replace(o, mode=setting.kind), rest=rest,
                                  exclude=exclude)[:, 6:]
        if setting.kind in ("synth", "oracle"):
            sel = None
            if setting.kind == "oracle":
                sel = oracle_selections(self.synth.codebook, phones,
                                        np.asarray(real, np.float64)[:, 6:], o.n_best, exclude)
            return self.synth.trajectory(phones, o, rest=rest, exclude=exclude,
                                         selections=sel)[:, 6:]
        if setting.kind == "phone_mean":
            if self._phone_mean is None:
                self._phone_mean = PhoneMeanBaseline(self.cb, smoothing=o.smoothing)
            out = self._phone_mean.trajectory(phones, exclude)
        elif setting.kind == "dominance":
            if self._dominance is None:
                self._dominance = DominanceBaseline(self.cb)
            out = self._dominance.trajectory(phones, exclude)
        else:
            raise VsynthError(f"unknown setting kind {setting.kind!r}")
        if o.pose_offset and rest is not None:  # the same head-pose offset as ours
            out = out + (pose_mean(self.cb, "separate", rest[:4], exclude)
                         - pooled_mean(self.cb, "separate", exclude))
        return out

    def synthetic_track(self, setting: Setting, sentence: EvalSentence, exclude=frozenset()
                        ) -> np.ndarray:
        """Full separate-layout track: real pose and photometric, synthetic speech."""
        rest = background_frame(sentence.params)
        sp = _fit_length(self.speech(setting, sentence.phones, exclude, rest, sentence.params,
                                     sentence.acoustic, len(sentence.params)),
                         len(sentence.params))
        out = np.array(sentence.params, np.float32, copy=True)
        out[:, 6:] = sp
        return out

    # ---- metrics --------------------------------------------------------------------
    def _real(self, s: EvalSentence) -> dict:
        P = s.params
        lm = _landmarks(self.model, P)
        d = {"lm": lm, "mouth": self.mouth.params(lm), "mouthw": self.mouth_within.params(lm)}
        if self.pixel_every:
            fr = np.arange(0, len(P), self.pixel_every)
            d["frames"] = fr
            d["img"] = [self.model.render(P[f], size=self.size) for f in fr]
        return d

    def metrics(self, real: np.ndarray, synth: np.ndarray, cache: dict | None = None,
                pixels: bool = True, phones=None, fps: float = 25.0) -> dict:
        """Every per-sentence metric of two frame-aligned full tracks (n_frames, n_params);
        ``phones`` (the sentence's) place the bilabials."""
        L = self.model.layout
        m = {}
        rs, ss = real[:, L["shape"]], synth[:, L["shape"]]
        ra, sa = real[:, L["appearance"]], synth[:, L["appearance"]]
        cs, ca = correlation(rs[:, :5], ss[:, :5]), correlation(ra[:, :5], sa[:, :5])
        for k in range(5):
            m[f"corr_shape{k + 1}"], m[f"corr_app{k + 1}"] = float(cs[k]), float(ca[k])
        m["corr_shape5_mean"], m["corr_app5_mean"] = float(np.nanmean(cs)), float(np.nanmean(ca))
        m["corr_all_mean"] = float(np.nanmean(correlation(real[:, 6:], synth[:, 6:])))
        if cache is None:
            cache = {"lm": _landmarks(self.model, real)}
            cache["mouth"] = self.mouth.params(cache["lm"])
            cache["mouthw"] = self.mouth_within.params(cache["lm"])
        lr, ls = cache["lm"], _landmarks(self.model, synth)
        for key, basis in (("mouth", self.mouth), ("mouthw", self.mouth_within)):
            cm = correlation(cache[key], basis.params(ls))
            for k in range(len(cm)):
                m[f"corr_{key}{k + 1}"] = float(cm[k])
            m[f"corr_{key}3_mean"] = float(np.nanmean(cm))
        m["rms_landmarks_face_px"] = rms_points(lr, ls)
        m["rms_landmarks_mouth_px"] = rms_points(lr, ls, self.mouth_index)
        take = synth.copy()
        take[:, 6:] += real[:, 6:].mean(0) - synth[:, 6:].mean(0)
        m["rms_landmarks_mouth_px_take"] = rms_points(lr, _landmarks(self.model, take),
                                                      self.mouth_index)
        m.update(self._lips(lr, ls, phones, fps))
        if phones is not None:
            m.update(self._speech_only(real, synth, cache, lr, ls,
                                       speech_frames(phones, len(real), fps)))
        if pixels and "img" in cache:
            m.update(self._pixels(cache, synth, lr, ls))
        else:
            m["rms_pixels_face"] = m["rms_pixels_mouth"] = float("nan")
        return m

    def _speech_only(self, real, synth, cache, lr, ls, mask) -> dict:
        """The ``*_speech`` metrics: correlations, landmark errors and the amplitude ratio
        over the frames of ``mask`` (n_frames,) only."""
        if mask.sum() < 3:
            return {}
        L = self.model.layout
        m = {}
        r, s = real[mask], synth[mask]
        cs = correlation(r[:, L["shape"]][:, :5], s[:, L["shape"]][:, :5])
        ca = correlation(r[:, L["appearance"]][:, :5], s[:, L["appearance"]][:, :5])
        for k in range(5):
            m[f"corr_shape{k + 1}_speech"] = float(cs[k])
            m[f"corr_app{k + 1}_speech"] = float(ca[k])
        m["corr_shape5_mean_speech"] = float(np.nanmean(cs))
        m["corr_app5_mean_speech"] = float(np.nanmean(ca))
        m["corr_all_mean_speech"] = float(np.nanmean(correlation(r[:, 6:], s[:, 6:])))
        for key, basis in (("mouth", self.mouth), ("mouthw", self.mouth_within)):
            cm = correlation(cache[key][mask], basis.params(ls[mask]))
            for k in range(len(cm)):
                m[f"corr_{key}{k + 1}_speech"] = float(cm[k])
            m[f"corr_{key}3_mean_speech"] = float(np.nanmean(cm))
        m["rms_landmarks_face_px_speech"] = rms_points(lr[mask], ls[mask])
        m["rms_landmarks_mouth_px_speech"] = rms_points(lr[mask], ls[mask], self.mouth_index)
        if self.model.shape.n_points == 68:
            m["mouth_amplitude_ratio_speech"] = amplitude_ratio(lip_gap(lr[mask]),
                                                                lip_gap(ls[mask]))
        return m

    def _lips(self, lr, ls, phones, fps) -> dict:
        """Amplitude, bilabial closure and lag of the inner-lip opening (68 points only)."""
        if self.model.shape.n_points != 68:
            return {}
        gr, gs = lip_gap(lr), lip_gap(ls)
        return {"mouth_amplitude_ratio": amplitude_ratio(gr, gs),
                "bilabial_gap_ratio": (bilabial_gap_ratio(gr, gs, phones, fps)
                                       if phones is not None else float("nan")),
                "av_lag_ms": 1000.0 * av_lag(gr, gs, fps)}

    def _pixels(self, cache, synth, lr, ls) -> dict:
        fr_sse = fr_n = mo_sse = mo_n = 0.0
        H, W = self.size
        for f, img_r in zip(cache["frames"], cache["img"], strict=True):
            img_s = self.model.render(synth[f], size=self.size)
            mask = self.model.frame.coverage(lr[f], self.size) & \
                self.model.frame.coverage(ls[f], self.size)
            e, c = rms_pixels(img_r, img_s, mask)
            fr_sse, fr_n = fr_sse + e, fr_n + c
            pts = np.concatenate([lr[f, self.mouth_index], ls[f, self.mouth_index]])
            lo, hi = pts.min(0), pts.max(0)
            pad = MOUTH_PAD * (hi[0] - lo[0])
            x0, y0 = np.floor(lo - pad).astype(int)
            x1, y1 = np.ceil(hi + pad).astype(int)
            box = np.zeros_like(mask)
            box[max(y0, 0):max(min(y1, H), 0), max(x0, 0):max(min(x1, W), 0)] = True
            e, c = rms_pixels(img_r, img_s, mask & box)
            mo_sse, mo_n = mo_sse + e, mo_n + c
        return {"rms_pixels_face": float(np.sqrt(fr_sse / max(fr_n, 1))),
                "rms_pixels_mouth": float(np.sqrt(mo_sse / max(mo_n, 1)))}

    # ---- a run ----------------------------------------------------------------------
    def run(self, settings: Sequence[Setting], report=None, tracks: dict | None = None
            ) -> dict:
        """Per-sentence metrics and summaries of every setting (``tracks``, if given,
        receives each setting's synthetic tracks by label, in test order).

        Returns
        -------
        dict with ``protocol``, ``sentences`` (names) and ``settings``: a list of
        ``{"setting": ..., "per_sentence": {metric: [...]}, "summary": {metric: {mean, lo,
        hi, n}}}``.
        """
        rows = {s.label: {k: [] for k in METRICS} for s in settings}
        for i, (sent, excl) in enumerate(self.tests):
            cache = self._real(sent)
            for st in settings:
                syn = self.synthetic_track(st, sent, excl)
                if tracks is not None:
                    tracks.setdefault(st.label, []).append(syn)
                m = self.metrics(sent.params, syn, cache, pixels=st.pixels,
                                 phones=sent.phones, fps=self.cb.fps)
                for k in METRICS:
                    rows[st.label][k].append(m.get(k, float("nan")))
            if report:
                report(i + 1, len(self.tests), sent.name)
        out = []
        for st in settings:
            out.append({"setting": st.describe(), "per_sentence": rows[st.label],
                        "summary": {k: mean_ci(v) for k, v in rows[st.label].items()}})
        return {"protocol": self.protocol, "sentences": [s.name for s, _ in self.tests],
                "n_codebook_sentences": self.cb.n_sentences,
                "mouth_basis_variance_share": self.mouth.variance_share.tolist(),
                "mouth_within_basis_variance_share": self.mouth_within.variance_share.tolist(),
                "pixel_every": self.pixel_every, "settings": out}


#: Settings whose criterion is within this of the best tie (noise over a few dozen sentences).
TIE = 0.005


def best_setting(result: dict, metric: str = "corr_mouth3_mean", higher: bool = True,
                 tie: float = TIE, default: SynthesisOptions | None = None) -> dict:
    """The synthesiser setting of the sweep (not a baseline or diagnostic row) with the best
    summary ``metric``; rows with pixel errors (the C = 1 sweep) are preferred, so the
    chosen setting has every number. When the ``default`` synthesis options (mode, n, C;
    default: :class:`SynthesisOptions` in :data:`~vsynth.synth.FALLBACK_MODE`) are within
    ``tie`` of the best, they are kept: the default changes only for a real difference."""
    d = default or SynthesisOptions(mode=FALLBACK_MODE)
    rows = [r for r in result["settings"] if r["setting"]["kind"] == "synth"
            and r["setting"]["label"] == "{mode}_C{context}_n{n}".format(**r["setting"])]
    full = [r for r in rows if np.isfinite(r["summary"]["rms_pixels_face"]["mean"])]
    rows = full or rows
    key = np.array([r["summary"][metric]["mean"] for r in rows], np.float64)
    key = np.where(np.isfinite(key), key if higher else -key, -np.inf)
    for r, k in zip(rows, key, strict=True):
        s = r["setting"]
        if (s["mode"], s["n"], s["context"]) == (d.mode, d.n_best, d.context) \
                and k >= key.max() - tie:
            return r
    return rows[int(np.argmax(key))]
