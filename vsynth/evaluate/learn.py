"""Choosing on validation, then training: the learned model and the mode ``say`` uses.

The training sentences are split into *fit* and *validation* sentences
(:func:`validation_split`). On the validation sentences, with a codebook and models built
from the fit sentences only, every setting is chosen:

- the paper's unit selection: driving mode, n and C (the sweep of
  :func:`~vsynth.evaluate.protocol.default_settings`), then the smoothing of the best
  (:data:`SMOOTHINGS`), by :data:`CRITERION`;
- the learned model: features, windows, regressor, regularisation and epochs (a grid of
  :class:`~vsynth.synth.learned.LearnedConfig`, each network scored every
  :data:`CHECK_EVERY` epochs), by :data:`CRITERION`; then the ridge of its take-mean
  model (:data:`OFFSET_RIDGES`; None: the codebook's pose-conditioned mean), by the mouth
  landmark error; then its output ``gain`` and lip
  ``closure`` strength, by how close the mouth's amplitude ratio and bilabial gap ratio come
  to 1 (:func:`_post_score`); then its fast motion, what the regression averages away
  (:mod:`vsynth.synth.fast_motion`, fitted to the validation residual): the cut-off and
  strength of :data:`FAST_MOTIONS`, among those that cost at most
  :data:`FAST_MOTION_BUDGET` of :data:`CRITERION`, by the one-standard-error rule: the
  best :data:`CRITERION` of those a fixed discriminator (:mod:`vsynth.evaluate.discriminate`,
  two-fold over the validation sentences) tells from the real tracks no better, beyond
  one standard error, than the hardest of them;
- the blend of the two (:data:`BLEND_WEIGHTS`, the learned model's share), by
  :data:`CRITERION` cross-validated over every fold of the split (:func:`cross_validate`);
- the default mode: of the chosen unit selection, learned model and best blend, in that
  order, each replaces the one before when its cross-validated score beats that one's by
  more than :data:`~vsynth.evaluate.protocol.TIE`.

The searches use one fold (a fifth of the sentences validate); the last two choices, between
three fixed settings, use all :data:`VALIDATION_EVERY` folds (every sentence validates
once, the learned model trained again on each fold's fit sentences): at a hundred
sentences one fold of twenty cannot tell settings a few thousandths apart.

The chosen learned configuration is then trained again on every training sentence (fit and
validation), with the chosen epochs, gain and closure, and carries the whole choice in its
``info`` (stored in the codebook). Test sentences never enter: callers pass only training
sentences.

Model selection is evaluation, so it lives here, beneath the pipelines: training the
learned model into a codebook (:func:`vsynth.pipelines.codebook.learn_file`, ``vsynth
codebook learn`` and the speaker build's learn stage) imports this module, downwards.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from vsynth.evaluate.discriminate import discriminate
from vsynth.evaluate.protocol import (
    TIE,
    EvalSentence,
    Evaluator,
    Setting,
    _landmarks,
    best_setting,
    default_settings,
)
from vsynth.model import FaceModel
from vsynth.synth.fast_motion import FastMotion, fit_fast_motion
from vsynth.synth.features import FeatureSpec, speech_frames
from vsynth.synth.learned import LearnedConfig, LearnedModel, fit_offset, train_learned
from vsynth.synth.lips import closure_geometry
from vsynth.synth.options import SynthesisOptions

__all__ = ["validation_split", "DEFAULT_GRID", "QUICK_GRID", "GAINS", "STRENGTHS", "SMOOTHINGS",
           "OFFSET_RIDGES",
           "CHECK_EVERY", "CRITERION", "Choice", "choose", "learn", "train_final", "Part",
           "split_sentences", "evaluator", "UNIT_PARTS", "sweep_part", "units_part",
           "search_part", "best_search",
           "learned_post", "learned_final", "finished", "combine", "with_info",
           "BLEND_WEIGHTS", "blend_part", "cross_validate"]

log = logging.getLogger(__name__)

#: The criterion every setting is chosen by (higher is better).
CRITERION = "corr_mouth3_mean"
#: Every ``VALIDATION_EVERY``-th training sentence (by name) from ``VALIDATION_OFFSET`` on
#: validates.
VALIDATION_EVERY, VALIDATION_OFFSET = 5, 2
#: Networks are scored on validation every this many epochs (and at the end).
CHECK_EVERY = 5
#: Output gains and closure strengths tried on validation.
GAINS = tuple(np.round(np.arange(1.0, 1.55, 0.05), 2))
STRENGTHS = (0.0, 0.25, 0.5, 0.75, 1.0)
#: Ridge penalties of the take-mean model tried on validation (None: no such model).
OFFSET_RIDGES = (None, 1e-2, 1e-1, 1.0)
#: Smoothing-spline penalties tried for the best unit-selection setting.
SMOOTHINGS = (0.0, 0.5, 1.0, 2.0)
#: The learned model's shares tried for the blend of unit selection and the learned model.
BLEND_WEIGHTS = (0.25, 0.5, 0.75)
#: Fast-motion cut-offs (Hz) and strengths tried on validation.
FAST_MOTIONS = tuple((fc, k) for fc in (4.0, 6.0, 8.0) for k in (0.5, 1.0))
#: What the fast motion may cost of the validation CRITERION: a hundredth. Added motion the
#: phones do not predict cannot raise a correlation with the real track; this is the price
#: paid for a mouth that moves like a real one rather than like the mean of many.
FAST_MOTION_BUDGET = 0.01
#: The classifier the fast motion is chosen against (the stronger of the fixed family on
#: roughness) and the fewest validation sentences it is tried with.
FAST_MOTION_CLASSIFIER, FAST_MOTION_MIN_SENTENCES = "mlp64", 6

#: The learned-model grid searched on validation.
DEFAULT_GRID = (
    LearnedConfig(kind="ridge", ridge=1e-3),
    LearnedConfig(kind="ridge", ridge=1e-2),
    LearnedConfig(kind="ridge", ridge=1e-1),
    LearnedConfig(kind="mlp", epochs=40),
    LearnedConfig(kind="mlp", epochs=40, dropout=0.4),
    LearnedConfig(kind="mlp", epochs=40, hidden=(512, 512), dropout=0.3),
    LearnedConfig(kind="mlp", epochs=40, output_window=4),
    LearnedConfig(kind="mlp", epochs=40, features=FeatureSpec(frame_window=3)),
)
#: A small grid for enrolment on the box, tests and quick looks: ridge regression, and the
#: network the whole grid chose for a 100-sentence enrolment (its narrower frame window
#: suits a few minutes of speech), as an ensemble of three: with so little speech, one
#: network's seed moves its score by a few thousandths, and the average of three is
#: steadier and better (5-fold inside a 100-sentence enrolment: 0.711 against 0.707).
QUICK_GRID = (LearnedConfig(kind="ridge", ridge=1e-2),
              LearnedConfig(kind="mlp", epochs=40, features=FeatureSpec(frame_window=3),
                            ensemble=3))


def validation_split(names: Sequence[str], every: int = VALIDATION_EVERY,
                     offset: int = VALIDATION_OFFSET) -> tuple[list[int], list[int]]:
    """Indices of the fit and validation sentences: sorted by name, every ``every``-th from
    ``offset`` validates (deterministic, independent of the input order)."""
    if every < 2:
        raise ValueError("validation needs every >= 2")
    order = sorted(range(len(names)), key=lambda i: names[i])
    val = sorted(order[offset % every::every])
    fit = sorted(set(range(len(names))) - set(val))
    return fit, val


@dataclass
class Choice:
    """What validation chose, and the table it chose from.

    Attributes
    ----------
    fit, validation : list of str
        Sentence names.
    rows : list of dict
        ``{"label", "kind", "setting", "summary"}`` of every setting scored on validation.
    unit_selection : dict
        The chosen unit-selection setting (:meth:`Setting.describe`).
    learned : dict
        ``config`` (with the chosen epochs), ``gain``, ``closure_strength``.
    blend : dict
        ``weight`` (the learned model's share) and ``score`` of the best blend, and ``cv``
        (:func:`cross_validate`), the scores the default mode is chosen by.
    default_mode : str
    """

    fit: list
    validation: list
    rows: list = field(default_factory=list)
    unit_selection: dict = field(default_factory=dict)
    learned: dict = field(default_factory=dict)
    blend: dict = field(default_factory=dict)
    default_mode: str = "separate"
    fast_motion: FastMotion | None = field(default=None, repr=False)  # the chosen one, fitted

    def summary_of(self, label: str) -> dict:
        return next(r["summary"] for r in self.rows if r["label"] == label)

    def to_dict(self, full: bool = True) -> dict:
        """JSON-able; ``full=False`` keeps only a few metrics' means per row (for the
        codebook's record)."""
        rows = self.rows if full else [
            {k: r[k] for k in ("label", "kind")}
            | {"summary": {m: r["summary"][m]["mean"] for m in _KEEP}} for r in self.rows]
        return {"criterion": CRITERION, "fit": self.fit, "validation": self.validation,
                "unit_selection": self.unit_selection, "learned": self.learned,
                "blend": self.blend, "default_mode": self.default_mode, "rows": rows}

    def choose_default(self) -> str:
        """Set and return the default mode: unit selection, replaced by the learned model
        and then by the blend each time one's cross-validated score beats the mode
        before's by more than TIE."""
        cv = self.blend["cv"]
        mode, best = self.unit_selection["mode"], cv["unit_selection"]
        for m, score in (("learned", cv["learned"]), ("blend", self.blend["score"])):
            if score > best + TIE:
                mode, best = m, score
        self.default_mode = mode
        log.info("cross-validated: unit selection %.3f, learned %s %.3f (gain %.2f closure "
                 "%.2f), blend at %.2f %.3f: default mode %s", cv["unit_selection"],
                 self.learned["label"], cv["learned"], self.learned["gain"],
                 self.learned["closure_strength"], self.blend["weight"],
                 self.blend["score"], mode)
        return mode


#: Validation metrics kept in a choice's record.
_KEEP = ("corr_mouth3_mean", "corr_mouth1", "corr_mouth2", "corr_mouth3", "corr_shape5_mean",
         "rms_landmarks_mouth_px", "mouth_amplitude_ratio", "bilabial_gap_ratio", "av_lag_ms")


def _speech(sentences: Sequence[EvalSentence]) -> list:
    """Training triples ``(speech (n_frames, D), phones, acoustic or None)``."""
    return [(np.asarray(s.params, np.float64)[:, 6:], s.phones, s.acoustic) for s in sentences]


def _with_closure(lm: LearnedModel, face: FaceModel, sentences, fps: float) -> LearnedModel:
    """``lm`` with the closure direction and target of ``sentences`` (68-point models)."""
    if face.shape.n_points != 68:
        return lm
    direction, target = closure_geometry(face.shape, [t[:2] for t in _speech(sentences)],
                                         fps)
    return replace(lm, closure_direction=direction,
                   closure=dict(lm.closure, target=target))


def _post_score(summary: dict) -> float:
    """How far amplitude and closure are from the real track's (0 is perfect)."""
    a = summary["mouth_amplitude_ratio"]["mean"]
    b = summary["bilabial_gap_ratio"]["mean"]
    pen = 0.0
    for v in (a, b):
        if np.isfinite(v):
            pen += float(np.log(max(v, 0.05)) ** 2)
    return pen


def _best_smoothing(ev: Evaluator, row: dict, choice: Choice) -> dict:
    """The unit-selection row ``row`` at the smoothing of :data:`SMOOTHINGS` that scores
    best on validation (its own kept unless another beats it by more than TIE)."""
    base = Setting.from_description(row["setting"])
    best, score = row, row["summary"][CRITERION]["mean"]
    for sm in SMOOTHINGS:
        if sm == base.options.smoothing:
            continue
        st = Setting(f"{base.label}_sm{sm:g}", "synth", replace(base.options, smoothing=sm),
                     pixels=False)
        r = ev.run([st])["settings"][0]
        _record(choice, r, "synth_smoothing")
        if r["summary"][CRITERION]["mean"] > score + TIE:
            best, score = r, r["summary"][CRITERION]["mean"]
    return best


def _record(choice: Choice, row: dict, kind: str) -> dict:
    """Keep a validation row in the choice's table; returns its summary."""
    choice.rows.append({"label": row["setting"]["label"], "kind": kind,
                        "setting": row["setting"], "summary": row["summary"]})
    return row["summary"]


def _score(ev: Evaluator, label: str, lm: LearnedModel) -> dict:
    """One learned model's validation row (an ``audio`` setting for a model that hears)."""
    return ev.run([Setting(label, "audio" if lm.hears else "learned", learned=lm)]
                  )["settings"][0]


def _choose_unit_selection(ev: Evaluator, settings: Sequence[Setting], choice: Choice
                           ) -> dict:
    """The sweep on validation, then the best setting's smoothing: the chosen row."""
    us = ev.run(list(settings))
    for r in us["settings"]:
        _record(choice, r, r["setting"]["kind"])
    best = _best_smoothing(ev, best_setting(us, CRITERION), choice)
    choice.unit_selection = dict(best["setting"], score=best["summary"][CRITERION]["mean"])
    return best


def _choose_network(ev: Evaluator, fit, grid, fps: float, choice: Choice
                    ) -> tuple[float, str, LearnedModel]:
    """Every configuration of the grid trained on the fit sentences, networks scored every
    CHECK_EVERY epochs: the best ``(score, label, model)``. An ensemble's epochs are chosen
    on its first network; the best one is then trained whole at those epochs."""
    train = _speech(fit)
    best = None
    for cfg in grid:
        checked = []

        def check(epoch, lm, cfg=cfg, checked=checked):
            if cfg.kind == "mlp" and epoch % CHECK_EVERY and epoch != cfg.epochs:
                return
            c = replace(cfg, epochs=epoch) if cfg.kind == "mlp" else cfg
            lm = replace(lm, config=c)
            summary = _record(choice, _score(ev, c.label(), lm), "learned")
            checked.append((summary[CRITERION]["mean"], c.label(), lm))
        # only the first network is checked: the others would be trained for nothing
        lm = train_learned(train, replace(cfg, ensemble=1), fps, ev.model.n_shape,
                           ev.cb.phone_map, on_epoch=check if cfg.kind == "mlp" else None)
        if cfg.kind == "ridge":
            check(0, lm)
        top = max(checked, key=lambda x: x[0])
        log.info("validation: %s -> %s %.3f", top[1], CRITERION, top[0])
        if best is None or top[0] > best[0]:
            best = top
    score, label, lm = best
    if lm.config.ensemble > 1:
        lm = train_learned(train, lm.config, fps, ev.model.n_shape, ev.cb.phone_map)
    return score, label, lm


def _choose_offset(ev: Evaluator, fit, lm: LearnedModel, label: str, fps: float,
                   choice: Choice) -> tuple[float | None, LearnedModel]:
    """The take-mean model's ridge (or none) with the smallest validation mouth error."""
    tried = []
    for ridge in OFFSET_RIDGES:
        m = replace(lm, offset=None if ridge is None else fit_offset(
            [(s.params, s.phones) for s in fit], fps, ridge))
        summary = _record(choice, _score(ev, f"{label}_offset{ridge}", m), "learned_offset")
        tried.append((summary["rms_landmarks_mouth_px"]["mean"], ridge, m))
    _, ridge, m = min(tried, key=lambda x: x[0])
    return ridge, m


def _choose_post(ev: Evaluator, lm: LearnedModel, label: str, gains, strengths,
                 choice: Choice) -> tuple[float, float, dict]:
    """The gain and closure strength whose amplitude and bilabial gap ratios come closest
    to 1 on validation (ties: the smaller): ``(gain, strength, summary)``."""
    if ev.model.shape.n_points != 68:  # without lips there is nothing to tune
        gains, strengths = (1.0,), (0.0,)
    post = []
    for g in gains:
        for st in strengths:
            m = replace(lm, gain=float(g), closure=dict(lm.closure, strength=float(st)))
            summary = _record(choice, _score(ev, f"{label}_g{g:g}_s{st:g}", m), "learned_post")
            post.append((round(_post_score(summary), 4), float(g), float(st), summary))
    _, g, st, summary = min(post, key=lambda x: x[:3])
    return g, st, summary


def choose_tail(ev: Evaluator, fit: Sequence[EvalSentence], lm: LearnedModel, label: str,
                choice: Choice, gains=GAINS, strengths=STRENGTHS, fps: float = 25.0
                ) -> tuple[LearnedModel, dict]:
    """After the grid, on validation: the chosen network's closure geometry and take-mean
    ridge (phone-driven models), its gain and closure strength (an audio-only model: its
    gain alone) and its fast motion.

    Returns ``(the model, trained on the fit sentences, with them all; the choice's
    learned record)``."""
    ridge = None
    if lm.config.phones:  # an audio-only model has no phones: no closure, no take mean
        lm = _with_closure(lm, ev.model, fit, fps)
        ridge, lm = _choose_offset(ev, fit, lm, label, fps, choice)
    g, st, summary = _choose_post(ev, lm, label, gains,
                                  strengths if lm.config.phones else (0.0,), choice)
    lm = replace(lm, gain=g, closure=dict(lm.closure, strength=st))
    lm, fast_motion, summary = _choose_fast_motion(ev, lm, label, summary, choice)
    return lm, {"label": label, "config": lm.config.to_dict(), "gain": g,
                "closure_strength": st, "offset_ridge": ridge, "fast_motion": fast_motion,
                "score": summary[CRITERION]["mean"]}


def _fast_motion_accuracy(ev: Evaluator, real: list, synth: list) -> tuple[float, float]:
    """Held-out accuracy of :data:`FAST_MOTION_CLASSIFIER` telling real mouths from synthetic
    ones, two-fold over the validation sentences (alternate sentences train and test).

    Returns ``(mean, standard error)`` over the validation sentences (each tested once)."""
    per = []
    for a, b in ((0, 1), (1, 0)):
        r = discriminate(real[a::2], synth[a::2], real[b::2], synth[b::2], ev.cb.fps,
                         kinds=(FAST_MOTION_CLASSIFIER,))
        per.extend(r[FAST_MOTION_CLASSIFIER]["per_sentence"])
    return float(np.mean(per)), float(np.std(per, ddof=1) / np.sqrt(len(per)))


def _choose_fast_motion(ev: Evaluator, lm: LearnedModel, label: str, summary: dict,
                        choice: Choice) -> tuple[LearnedModel, dict | None, dict]:
    """The fast motion of :data:`FAST_MOTIONS` (fitted to ``lm``'s validation residual, its
    amplitude following the phones' speech and pauses) chosen by the one-standard-error
    rule: of the options whose validation CRITERION is within FAST_MOTION_BUDGET of
    ``lm``'s without one (``summary``), the one the discriminator tells least well from
    the real tracks sets a bar, its accuracy plus its standard error; of the options
    under that bar, none included, the one with the best CRITERION is taken (the
    discriminator's accuracy on a few validation sentences is noisy: an option no
    better than the best beyond that noise, but cheaper, is as good a choice; none, when
    no fast motion helps beyond it). None also when there are too few validation
    sentences.

    Returns ``(lm with the fast motion, its record {cutoff_hz, strength, accuracy} or None,
    the chosen row's summary)``."""
    if len(ev.tests) < FAST_MOTION_MIN_SENTENCES:
        return replace(lm, fast_motion=None), None, summary
    kind = "audio" if lm.hears else "learned"
    plain = replace(lm, fast_motion=None)
    smooth = Setting(f"{label}_fm_none", kind, SynthesisOptions(fast_motion=False),
                     learned=plain)

    def mouth(P: np.ndarray) -> np.ndarray:
        return ev.mouth.params(_landmarks(ev.model, P))
    real, synth, residual, speech = [], [], [], []
    for s, excl in ev.tests:
        P = ev.synthetic_track(smooth, s, excl)
        residual.append(np.asarray(s.params, np.float64)[:, 6:] - P[:, 6:])
        speech.append(speech_frames(s.phones, len(P), ev.cb.fps))
        real.append(mouth(s.params))
        synth.append(mouth(P))
    base = summary[CRITERION]["mean"]
    acc, se = _fast_motion_accuracy(ev, real, synth)
    summary = dict(summary, discriminator_accuracy={"mean": acc, "se": se})
    _record(choice, {"setting": smooth.describe(), "summary": summary}, "learned_fast_motion")
    options = [(acc, se, base, None, plain, summary)]
    log.info("validation: %s without fast motion: %s %.3f, discriminator %.3f (se %.3f)",
             label, CRITERION, base, acc, se)
    fitted: dict[float, FastMotion] = {}
    for fc, k in FAST_MOTIONS:
        fitted.setdefault(fc, fit_fast_motion(residual, ev.cb.fps, fc,
                                              speech=speech if lm.config.phones else None))
        m = replace(lm, fast_motion=fitted[fc].with_strength(k))
        st = Setting(f"{label}_fm{fc:g}_{k:g}", kind, learned=m)
        tracks: dict = {}
        row = ev.run([st], tracks=tracks)["settings"][0]
        acc, se = _fast_motion_accuracy(ev, real, [mouth(P) for P in tracks[st.label]])
        row["summary"]["discriminator_accuracy"] = {"mean": acc, "se": se}
        _record(choice, row, "learned_fast_motion")
        score = row["summary"][CRITERION]["mean"]
        log.info("validation: fast motion %g Hz x %g: %s %.3f, discriminator %.3f (se %.3f)",
                 fc, k, CRITERION, score, acc, se)
        if score >= base - FAST_MOTION_BUDGET:
            options.append((acc, se, score, {"cutoff_hz": fc, "strength": k,
                                             "accuracy": acc}, m, row["summary"]))
    _, _, _, record, m, row = options[one_se_choice([o[:3] for o in options])]
    return m, record, row


def one_se_choice(options: Sequence[tuple[float, float, float]]) -> int:
    """The one-standard-error rule over ``(accuracy, its standard error, score)`` options:
    the index of the best score among those whose accuracy is at most the lowest one's
    plus that one's standard error (the first of equal scores)."""
    hardest = min(options, key=lambda o: o[0])
    under = [i for i, o in enumerate(options) if o[0] <= hardest[0] + hardest[1]]
    return max(under, key=lambda i: (options[i][2], -i))


def _fold_scores(face: FaceModel, sentences: Sequence[EvalSentence], units: dict,
                 learned: dict, fold: int, fps: float, lm: LearnedModel | None = None,
                 choice: Choice | None = None, ev: Evaluator | None = None,
                 fast_motion: FastMotion | None = None) -> dict:
    """Validation means of fold ``fold`` (:func:`split_sentences`): unit selection
    (``units``, :meth:`Setting.describe`), the learned model (``learned``, the choice's
    record; trained on the fold's fit sentences unless ``lm`` is, with ``fast_motion``, the
    searches' fold's, when the choice has one) and its blend at each of
    :data:`BLEND_WEIGHTS`. ``choice`` records the blends' rows; ``ev``, the fold's evaluator,
    is built unless given.

    Returns ``{"n", "unit_selection", "learned", "blend"}``: the fold's validation
    sentences and the three scores (``blend`` a list, one a weight).
    """
    fit, val = split_sentences(sentences, fold)
    ev = ev or Evaluator(face, fit, val, pixel_every=0, fps=fps)
    if lm is None:
        lm = train_learned(_speech(fit), LearnedConfig.from_dict(learned["config"]), fps,
                           face.n_shape, ev.cb.phone_map)
        lm = _apply_choice(_with_closure(lm, face, fit, fps), learned, fit, fps, fast_motion)
    blends = [Setting(f"blend_w{w:g}", "blend", learned=replace(
        lm, info={"choice": {"unit_selection": units, "blend": {"weight": w}}}))
        for w in BLEND_WEIGHTS]
    rows = ev.run([Setting.from_description(units, pixels=False),
                   Setting(learned["label"], "learned", learned=lm), *blends])["settings"]
    if choice is not None:
        for r in rows[2:]:
            _record(choice, r, "blend")
    means = [r["summary"][CRITERION]["mean"] for r in rows]
    log.info("fold %d of %d: unit selection %.3f, learned %.3f, blends %s", fold + 1,
             VALIDATION_EVERY, means[0], means[1], " ".join(f"{m:.3f}" for m in means[2:]))
    return {"n": len(val), "unit_selection": means[0], "learned": means[1],
            "blend": means[2:]}


def cross_validate(face: FaceModel, sentences: Sequence[EvalSentence], units: dict,
                   learned: dict, lm: LearnedModel, choice: Choice, fps: float = 25.0,
                   ev: Evaluator | None = None) -> dict:
    """The blend's share of :data:`BLEND_WEIGHTS` that scores best over every fold of the
    validation split (ties: the first), with the folds' scores of unit selection and the
    learned model. ``lm`` is the learned model of the searches' fold (trained on its fit
    sentences; ``ev`` its evaluator, if one exists); the other folds train their own.

    Returns ``{"weight", "score", "cv": {"folds", "unit_selection", "learned", "blend"}}``:
    the means over all validation sentences (``blend`` maps each weight to its score).
    """
    folds = [_fold_scores(face, sentences, units, learned, k, fps,
                          *((lm, choice, ev) if k == VALIDATION_OFFSET else ()),
                          fast_motion=lm.fast_motion)
             for k in range(VALIDATION_EVERY)]
    n = np.array([f["n"] for f in folds], float)

    def mean(values) -> float:
        return float(np.dot(n, values) / n.sum())
    blend = [mean([f["blend"][i] for f in folds]) for i in range(len(BLEND_WEIGHTS))]
    best = int(np.argmax(blend))
    return {"weight": float(BLEND_WEIGHTS[best]), "score": blend[best],
            "cv": {"folds": len(folds),
                   "unit_selection": mean([f["unit_selection"] for f in folds]),
                   "learned": mean([f["learned"] for f in folds]),
                   "blend": {f"{w:g}": b for w, b in zip(BLEND_WEIGHTS, blend, strict=True)}}}


@dataclass
class Part:
    """One piece of the validation search, run on its own (a task of the speaker build).

    Attributes
    ----------
    rows : list of dict
        The validation rows it scored, in the order the whole search scores them.
    result : dict
        JSON-able: what it chose (its best score and label, a unit-selection setting, the
        learned model's settings, ...).
    model : LearnedModel, optional
        The model it chose (trained on the fit sentences), or trained on every sentence
        (a tail: :func:`learned_tail`).
    """

    rows: list
    result: dict
    model: LearnedModel | None = None


def split_sentences(sentences: Sequence[EvalSentence], fold: int = VALIDATION_OFFSET
                    ) -> tuple[list[EvalSentence], list[EvalSentence]]:
    """The fit and validation sentences of :func:`validation_split` (its ``offset``
    ``fold``)."""
    fit_i, val_i = validation_split([s.name for s in sentences], offset=fold)
    fit = [sentences[i] for i in fit_i]
    val = [sentences[i] for i in val_i]
    if not fit or not val:
        raise ValueError("too few sentences to split off validation")
    return fit, val


def evaluator(face: FaceModel, sentences: Sequence[EvalSentence], fps: float = 25.0
              ) -> Evaluator:
    """The validation evaluator every part scores with: fit sentences in its codebook."""
    fit, val = split_sentences(sentences)
    return Evaluator(face, fit, val, pixel_every=0, fps=fps)


def _table(sentences) -> Choice:
    fit, val = split_sentences(sentences)
    return Choice([s.name for s in fit], [s.name for s in val])


#: The unit-selection sweep is scored in this many parts (contiguous runs of settings).
UNIT_PARTS = 4


def sweep_part(face: FaceModel, sentences: Sequence[EvalSentence], index: int,
               parts: int = UNIT_PARTS, unit_settings: Sequence[Setting] | None = None,
               fps: float = 25.0, ev: Evaluator | None = None) -> Part:
    """Part ``index`` of ``parts`` of the unit-selection sweep scored on validation: its
    ``rows`` are the sweep's rows (``setting``, ``summary``) of that run of settings."""
    ev = ev or evaluator(face, sentences, fps)
    settings = list(unit_settings if unit_settings is not None
                    else default_settings(pixel_contexts=()))
    bounds = np.linspace(0, len(settings), parts + 1).round().astype(int)
    mine = settings[bounds[index]:bounds[index + 1]]
    rows = ev.run(mine)["settings"] if mine else []
    return Part([{"setting": r["setting"], "summary": r["summary"]} for r in rows], {})


def units_part(face: FaceModel, sentences: Sequence[EvalSentence], swept: Sequence[Part],
               fps: float = 25.0, ev: Evaluator | None = None) -> Part:
    """The best of the sweep's parts (``swept``, in order), then its smoothing, on
    validation: ``result`` has the chosen ``unit_selection`` setting, its ``score`` and
    ``mode``; ``rows`` the whole sweep's and the smoothings'."""
    ev = ev or evaluator(face, sentences, fps)
    table = _table(sentences)
    us = {"settings": [r for p in swept for r in p.rows]}
    for r in us["settings"]:
        _record(table, r, r["setting"]["kind"])
    best = _best_smoothing(ev, best_setting(us, CRITERION), table)
    table.unit_selection = dict(best["setting"], score=best["summary"][CRITERION]["mean"])
    score = best["summary"][CRITERION]["mean"]
    log.info("validation: unit selection %s, %s %.3f", best["setting"]["label"], CRITERION,
             score)
    return Part(table.rows, {"unit_selection": table.unit_selection, "score": score,
                             "mode": best["setting"]["mode"]})


def search_part(face: FaceModel, sentences: Sequence[EvalSentence], config: LearnedConfig,
                fps: float = 25.0, ev: Evaluator | None = None) -> Part:
    """One configuration of a learned-model grid trained on the fit sentences and scored
    on validation (networks every CHECK_EVERY epochs): ``result`` has its best ``score``
    and ``label``, ``model`` the model at that epoch."""
    ev = ev or evaluator(face, sentences, fps)
    table = _table(sentences)
    fit, _ = split_sentences(sentences)
    score, label, lm = _choose_network(ev, fit, (config,), fps, table)
    return Part(table.rows, {"score": score, "label": label}, lm)


def best_search(parts: Sequence[Part]) -> Part:
    """The best of a grid's :func:`search_part` results, in grid order (the first of
    equal scores), as the whole search picks it."""
    best = None
    for p in parts:
        if best is None or p.result["score"] > best.result["score"]:
            best = p
    return best


def learned_post(face: FaceModel, sentences: Sequence[EvalSentence], searched: Sequence[Part],
                 fps: float = 25.0, gains: Sequence[float] = GAINS,
                 strengths: Sequence[float] = STRENGTHS, ev: Evaluator | None = None
                 ) -> Part:
    """After the grid (``searched``, its parts in grid order): the best configuration's
    closure, take-mean ridge, gain and closure strength on validation (an audio-only
    model: its gain alone, as :func:`~vsynth.evaluate.learn_audio.choose_audio`).
    ``result`` is the choice's ``learned`` record; ``model``, trained on the fit
    sentences, carries the chosen fast motion."""
    ev = ev or evaluator(face, sentences, fps)
    table = _table(sentences)
    fit, _ = split_sentences(sentences)
    best = best_search(searched)
    lm, learned = choose_tail(ev, fit, best.model, best.result["label"], table, gains,
                              strengths, fps)
    return Part(table.rows, learned, lm)


def learned_final(face: FaceModel, sentences: Sequence[EvalSentence],
                  searched: Sequence[Part], phone_map: np.ndarray, fps: float = 25.0) -> Part:
    """The grid's best configuration (with its best epochs) trained on every sentence,
    with its closure geometry: :func:`train_chosen` before the take mean, gain and closure
    strength that :func:`learned_post` chooses beside it (:func:`finished`)."""
    config = best_search(searched).model.config.to_dict()
    lm = train_learned(_speech(sentences), LearnedConfig.from_dict(config), fps, face.n_shape,
                       phone_map)
    return Part([], {"config": config}, _with_closure(lm, face, sentences, fps))


def finished(final: Part, post: Part, sentences: Sequence[EvalSentence],
             fps: float = 25.0) -> LearnedModel:
    """:func:`learned_final`'s model with :func:`learned_post`'s take mean, gain and
    closure strength: what :func:`train_chosen` makes of the choice."""
    chosen, lm = post.result, final.model
    if chosen["config"] != final.result["config"]:
        raise ValueError("the final model was trained with another configuration than the "
                         "one chosen")
    return _apply_choice(lm, chosen, sentences, fps, _fitted(post))


def _fitted(post: Part) -> FastMotion | None:
    """The fast motion a tail part (:func:`learned_post`) fitted, if any."""
    return None if post.model is None else post.model.fast_motion


def _apply_choice(lm: LearnedModel, chosen: dict, sentences: Sequence[EvalSentence],
                  fps: float, fast_motion: FastMotion | None = None) -> LearnedModel:
    """``lm`` with a validation choice's take mean (``offset_ridge``), gain, closure
    strength and fast motion (``fast_motion``: the one validation fitted, needed when the
    choice has one)."""
    if chosen.get("fast_motion") and fast_motion is None:
        raise ValueError("the choice has a fast motion: pass the one validation fitted")
    lm.fast_motion = fast_motion if chosen.get("fast_motion") else None
    ridge = chosen.get("offset_ridge")
    if ridge is not None:
        lm.offset = fit_offset([(s.params, s.phones) for s in sentences], fps, ridge)
    lm.gain = chosen["gain"]
    lm.closure["strength"] = chosen["closure_strength"]
    return lm


def blend_part(face: FaceModel, sentences: Sequence[EvalSentence], units: Part,
               searched: Sequence[Part], post: Part, fps: float = 25.0) -> Part:
    """After unit selection's tail (``units``) and the learned model's (``post``, of the
    grid ``searched``): the chosen unit selection, the learned model as ``post`` chose it
    and their blends at :data:`BLEND_WEIGHTS`, cross-validated (:func:`cross_validate`).
    ``result`` is the choice's ``blend`` record."""
    table = _table(sentences)
    fit, _ = split_sentences(sentences)
    lm = _apply_choice(_with_closure(best_search(searched).model, face, fit, fps),
                       post.result, fit, fps, _fitted(post))
    return Part(table.rows, cross_validate(face, sentences, units.result["unit_selection"],
                                           post.result, lm, table, fps))


def combine(sentences: Sequence[EvalSentence], units: Part, searched: Sequence[Part],
            tail: Part, blend: Part) -> Choice:
    """The whole search's :class:`Choice` from its parts."""
    choice = _table(sentences)
    choice.rows = (units.rows + [r for p in searched for r in p.rows] + tail.rows
                   + blend.rows)
    choice.unit_selection = units.result["unit_selection"]
    choice.learned = tail.result
    choice.blend = blend.result
    choice.choose_default()
    return choice


def with_info(lm: LearnedModel, sentences: Sequence[EvalSentence], choice: Choice
              ) -> LearnedModel:
    """The final model carrying its choice (:func:`train_final`'s ``info``)."""
    lm.info = {"trained_on": [s.name for s in sentences], "default_mode": choice.default_mode,
               "choice": choice.to_dict(full=False)}
    return lm


def choose(face: FaceModel, sentences: Sequence[EvalSentence],
           grid: Sequence[LearnedConfig] = DEFAULT_GRID,
           unit_settings: Sequence[Setting] | None = None, fps: float = 25.0,
           gains: Sequence[float] = GAINS, strengths: Sequence[float] = STRENGTHS
           ) -> tuple[Choice, LearnedModel]:
    """Choose every setting on validation sentences split from ``sentences``.

    Returns the choice and the chosen learned model as trained on the fit sentences.
    """
    fit, val = split_sentences(sentences)
    choice = Choice([s.name for s in fit], [s.name for s in val])
    ev = Evaluator(face, fit, val, pixel_every=0, fps=fps)
    t0 = time.process_time()
    best_us = _choose_unit_selection(ev, unit_settings if unit_settings is not None
                                     else default_settings(pixel_contexts=()), choice)
    us_score = best_us["summary"][CRITERION]["mean"]
    log.info("validation: unit selection %s, %s %.3f (%.0f s CPU)",
             best_us["setting"]["label"], CRITERION, us_score, time.process_time() - t0)
    _, label, lm = _choose_network(ev, fit, grid, fps, choice)
    lm, choice.learned = choose_tail(ev, fit, lm, label, choice, gains, strengths, fps)
    choice.fast_motion = lm.fast_motion
    choice.blend = cross_validate(face, sentences, choice.unit_selection, choice.learned, lm,
                                  choice, fps, ev)
    choice.choose_default()
    log.info("validation took %.0f s CPU", time.process_time() - t0)
    return choice, lm


def train_chosen(face: FaceModel, sentences: Sequence[EvalSentence], chosen: dict,
                 phone_map: np.ndarray, fps: float = 25.0, fast_motion: FastMotion | None = None
                 ) -> LearnedModel:
    """A validation choice (``config``, ``gain``, ``closure_strength``, ``offset_ridge``,
    ``fast_motion``: the fitted ``fast_motion``) trained on every sentence."""
    cfg = LearnedConfig.from_dict(chosen["config"])
    lm = train_learned(_speech(sentences), cfg, fps, face.n_shape, phone_map)
    return _apply_choice(_with_closure(lm, face, sentences, fps), chosen, sentences, fps,
                         fast_motion)


def train_final(face: FaceModel, sentences: Sequence[EvalSentence], choice: Choice,
                phone_map: np.ndarray, fps: float = 25.0) -> LearnedModel:
    """The chosen configuration trained on every sentence, with the chosen gain and
    closure, carrying the choice in ``info``."""
    lm = train_chosen(face, sentences, choice.learned, phone_map, fps, choice.fast_motion)
    lm.info = {"trained_on": [s.name for s in sentences], "default_mode": choice.default_mode,
               "choice": choice.to_dict(full=False)}
    return lm


def learn(face: FaceModel, sentences: Sequence[EvalSentence], phone_map: np.ndarray,
          grid: Sequence[LearnedConfig] = DEFAULT_GRID,
          unit_settings: Sequence[Setting] | None = None, fps: float = 25.0
          ) -> tuple[LearnedModel, Choice]:
    """:func:`choose` on validation, then :func:`train_final` on every sentence."""
    choice, _ = choose(face, sentences, grid, unit_settings, fps)
    return train_final(face, sentences, choice, phone_map, fps), choice
