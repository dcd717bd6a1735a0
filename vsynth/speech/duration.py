"""Phone duration model learned from an aligned corpus.

The model is additive in log duration (so effects are multiplicative factors):

``log d = b[phone] + b[left class] + b[right class] + b[position in word]
+ b[stress] + b[syllables in word] + b[sentence-final word] + b[before pause]
+ b[after pause] + (specific terms)``

with one-hot groups fitted by ridge-regularised least squares. The broad left/right
contexts are manner classes (:data:`~vsynth.speech.phones.MANNER`), so unseen triphones
are covered; specific terms (left and right phone identity, phone x position in word,
phone x pause, manner x sentence-final) refine them where data exist and are shrunk
to zero where not. Phones never seen in training borrow the mean of their manner class. A speaking
rate divides every duration. Predictions are scaled back from the log domain by the mean
training ratio (smearing), so they estimate mean durations.

Saved as a small JSON file (kind ``vsynth.durations``, format 1).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vsynth.errors import SpeechError, missing_file
from vsynth.npzfile import atomic_write_bytes
from vsynth.speech.phones import ARPABET, MANNER, VOWELS, is_silence
from vsynth.speech.segments import Segment

__all__ = ["DurationModel", "PhoneContext", "contexts_for_words", "contexts_from_alignment",
           "default_durations", "fit_corpus", "evaluate_durations",
           "FORMAT_VERSION"]

FORMAT_VERSION = 1
KIND = "vsynth.durations"
_CLASSES = sorted(set(MANNER.values()))
_WPOS = ["single", "initial", "medial", "final"]
_STRESS = ["consonant", "unstressed", "stressed"]
_NSYL = ["1", "2", "3+"]


@dataclass(frozen=True)
class PhoneContext:
    """What the model knows of one phone in its utterance."""

    phone: str
    left: str = "sil"
    right: str = "sil"
    word_pos: str = "single"
    stress: str = "consonant"
    n_syllables: int = 1
    final_word: bool = False
    before_pause: bool = False
    after_pause: bool = False
    first_word: bool = False
    penultimate_word: bool = False


def _features(c: PhoneContext) -> list[str]:
    """The one-hot features of a phone context (broad effects, then specific ones)."""
    nsyl = _NSYL[min(c.n_syllables, 3) - 1] if c.n_syllables >= 1 else "1"
    vowel = c.phone in VOWELS
    manner = MANNER.get(c.phone, "vowel")
    f = [f"phone={c.phone}", f"left={MANNER.get(c.left, 'sil')}",
         f"right={MANNER.get(c.right, 'sil')}", f"wpos={c.word_pos}", f"stress={c.stress}",
         f"nsyl={nsyl}" + (":v" if vowel else ":c"),
         # specific effects, shrunk towards the broad ones by the ridge penalty
         f"L={c.left}", f"R={c.right}", f"{c.phone}@{c.word_pos}"]
    if c.final_word:
        f += ["final_word:v" if vowel else "final_word:c", f"final_word:{manner}"]
    if c.first_word:
        f.append("first_word:v" if vowel else "first_word:c")
    if c.penultimate_word:
        f.append("penultimate_word:v" if vowel else "penultimate_word:c")
    if c.before_pause:
        f += ["before_pause:v" if vowel else "before_pause:c", f"before_pause:{manner}",
              f"before_pause@{c.phone}"]
    if c.after_pause:
        f += ["after_pause", f"after_pause:{manner}", f"after_pause@{c.phone}"]
    return f


def _stress_of(phone: str, stressed: Sequence[str] | None, j: int) -> str:
    if phone not in VOWELS:
        return "consonant"
    if stressed is None or j >= len(stressed):
        return "stressed"
    return "unstressed" if stressed[j].endswith("0") else "stressed"


def contexts_for_words(prons: Sequence[Sequence[str]],
                       stressed: Sequence[Sequence[str] | None] | None = None,
                       pauses_after: Sequence[bool] | None = None) -> list[PhoneContext]:
    """Contexts of every phone of a word sequence (no silences in ``prons``).

    Parameters
    ----------
    prons : list of list of str
        Phones of each word (stress-free).
    stressed : list of (list of str or None), optional
        The same pronunciations with stress digits, to tell stressed vowels.
    pauses_after : list of bool, optional
        True where a pause follows the word (the last word is always utterance-final).
    """
    n = len(prons)
    stressed = stressed if stressed is not None else [None] * n
    pauses_after = list(pauses_after) if pauses_after is not None else [False] * n
    flat: list[tuple[str, int, int]] = [(p, w, j) for w, pr in enumerate(prons)
                                        for j, p in enumerate(pr)]
    out = []
    for k, (p, w, j) in enumerate(flat):
        pr = prons[w]
        last_of_word = j == len(pr) - 1
        first_of_word = j == 0
        pause_before = w == 0 or (first_of_word and pauses_after[w - 1])
        pause_after = w == n - 1 or (last_of_word and pauses_after[w])
        left = "sil" if k == 0 or (first_of_word and pause_before) else flat[k - 1][0]
        right = "sil" if k == len(flat) - 1 or (last_of_word and pause_after) else flat[k + 1][0]
        wpos = ("single" if len(pr) == 1 else "initial" if first_of_word
                else "final" if last_of_word else "medial")
        out.append(PhoneContext(
            phone=p, left=left, right=right, word_pos=wpos,
            stress=_stress_of(p, stressed[w], j),
            n_syllables=max(1, sum(q in VOWELS for q in pr)),
            final_word=w == n - 1, before_pause=last_of_word and pause_after,
            after_pause=first_of_word and pause_before, first_word=w == 0,
            penultimate_word=w == n - 2))
    return out


def contexts_from_alignment(words: Sequence[Segment], phones: Sequence[Segment],
                            lexicon=None) -> list[tuple[PhoneContext, float]]:
    """Contexts and durations of the (non-silence) phones of one aligned utterance.

    Phones are assigned to the word whose interval contains their midpoint. With a
    ``lexicon``, vowel stress comes from the dictionary pronunciation that matches.
    """
    real = [w for w in words if not is_silence(w.label) and w.label != ""]
    prons: list[list[str]] = [[] for _ in real]
    durs: list[list[float]] = [[] for _ in real]
    k = 0
    for p in phones:
        if is_silence(p.label):
            continue
        mid = 0.5 * (p.start + p.end)
        while k < len(real) - 1 and mid >= real[k].end:
            k += 1
        if not real or not (real[k].start - 1e-6 <= mid <= real[k].end + 1e-6):
            raise SpeechError(f"phone {p.label} at {p.start:.3f} s lies outside every word")
        prons[k].append(p.label)
        durs[k].append(p.duration)
    pauses = []
    for i, w in enumerate(real):
        nxt = real[i + 1].start if i + 1 < len(real) else None
        pauses.append(nxt is not None and nxt - w.end > 0.02)
    stressed = None
    if lexicon is not None:
        stressed = []
        for w, pr in zip(real, prons, strict=True):
            match = None
            try:
                for cand in lexicon.pronunciations(w.label, stress=True):
                    if [c.rstrip("012") for c in cand] == pr:
                        match = cand
                        break
            except SpeechError:
                pass
            stressed.append(match)
    keep = [i for i, pr in enumerate(prons) if pr]
    ctx = contexts_for_words([prons[i] for i in keep],
                             [stressed[i] for i in keep] if stressed else None,
                             [pauses[i] for i in keep])
    flat_d = [d for i in keep for d in durs[i]]
    return list(zip(ctx, flat_d, strict=True))


class DurationModel:
    """Predict phone durations (seconds) from phone contexts.

    Build with :meth:`fit`; persist with :meth:`save` / :meth:`load` (JSON).

    Attributes
    ----------
    coef : dict of str to float
        Log-duration effect of each feature (``"phone=AA"``, ``"left=stop"``, ...).
    intercept : float
    smear : float
        Log-domain back-transform factor.
    pause : float
        Mean duration (s) of a short pause between words.
    min_duration : float
        Floor of every prediction (s), 0.03 (three 10 ms frames).
    """

    def __init__(self, coef: dict[str, float], intercept: float, smear: float = 1.0,
                 pause: float = 0.15, min_duration: float = 0.03, info: dict | None = None):
        self.coef = dict(coef)
        self.intercept = float(intercept)
        self.smear = float(smear)
        self.pause = float(pause)
        self.min_duration = float(min_duration)
        self.info = dict(info or {})
        for p in ARPABET:  # back off unseen phones to their manner class
            if f"phone={p}" not in self.coef:
                same = [self.coef[f"phone={q}"] for q in ARPABET
                        if MANNER[q] == MANNER[p] and f"phone={q}" in self.coef]
                allp = [v for k, v in self.coef.items() if k.startswith("phone=")]
                self.coef[f"phone={p}"] = float(np.mean(same or allp or [0.0]))

    # -- fitting -------------------------------------------------------------------------
    @classmethod
    def fit(cls, examples: Iterable[tuple[PhoneContext, float]], ridge: float = 1.0,
            pauses: Sequence[float] = ()) -> DurationModel:
        """Fit the model to ``(context, duration_s)`` pairs.

        Parameters
        ----------
        examples : iterable of (PhoneContext, float)
        ridge : float
            L2 penalty on the effects (in units of examples).
        pauses : list of float
            Observed durations of short pauses between words (for :attr:`pause`).
        """
        ex = [(c, d) for c, d in examples if d > 0 and not is_silence(c.phone)]
        if len(ex) < 10:
            raise SpeechError(f"need at least 10 phone examples to fit durations, got {len(ex)}")
        feats = [_features(c) for c, _ in ex]
        names = sorted({f for fs in feats for f in fs})
        index = {n: i for i, n in enumerate(names)}
        X = np.zeros((len(ex), len(names) + 1))
        X[:, -1] = 1.0
        for r, fs in enumerate(feats):
            for f in fs:
                X[r, index[f]] = 1.0
        y = np.log(np.array([d for _, d in ex]))
        reg = np.full(len(names) + 1, float(ridge))
        reg[-1] = 0.0
        beta = np.linalg.solve(X.T @ X + np.diag(reg), X.T @ y)
        pred = X @ beta
        smear = float(np.mean(np.exp(y - pred)))
        coef = {n: float(beta[i]) for n, i in index.items()}
        pause = float(np.mean(pauses)) if len(pauses) else 0.15
        info = {"n_examples": len(ex), "ridge": ridge,
                "phones_seen": sorted({c.phone for c, _ in ex})}
        return cls(coef, float(beta[-1]), smear, pause, info=info)

    @classmethod
    def from_alignments(cls, utterances: Iterable[tuple[Sequence[Segment], Sequence[Segment]]],
                        lexicon=None, ridge: float = 1.0) -> DurationModel:
        """Fit to aligned utterances ``(words, phones)`` (see :func:`fit_corpus`)."""
        return fit_corpus(utterances, lexicon, ridge)

    # -- prediction ----------------------------------------------------------------------
    def predict_words(self, prons: Sequence[Sequence[str]],
                      pauses_after: Sequence[bool] | None = None,
                      stressed: Sequence[Sequence[str] | None] | None = None,
                      rate: float = 1.0) -> np.ndarray:
        """Durations (s) of the phones of a word sequence (see :func:`contexts_for_words`).

        Returns
        -------
        ndarray, shape (total phones,)
        """
        return self.predict(contexts_for_words(prons, stressed, pauses_after), rate=rate)

    def predict(self, contexts: Sequence[PhoneContext], rate: float = 1.0) -> np.ndarray:
        """Durations (s) of each phone; ``rate`` > 1 speaks faster.

        Returns
        -------
        ndarray, shape (n,), float64
        """
        if not rate > 0:
            raise ValueError(f"rate must be positive, got {rate}")
        out = np.empty(len(contexts))
        for i, c in enumerate(contexts):
            if is_silence(c.phone):
                out[i] = self.pause
                continue
            z = self.intercept + sum(self.coef.get(f, 0.0) for f in _features(c))
            out[i] = math.exp(z) * self.smear
        return np.maximum(out / rate, self.min_duration)

    def phone_means(self) -> dict[str, float]:
        """Predicted duration of each phone in a neutral context (for reports)."""
        return {p: float(self.predict([PhoneContext(p, "stop", "stop", "medial",
                                                   _stress_of(p, None, 0), 2)])[0])
                for p in ARPABET}

    # -- persistence ---------------------------------------------------------------------
    def to_dict(self) -> dict:
        return {"kind": KIND, "format_version": FORMAT_VERSION, "intercept": self.intercept,
                "smear": self.smear, "pause": self.pause, "min_duration": self.min_duration,
                "coef": self.coef, "info": self.info}

    def save(self, path: str | os.PathLike) -> None:
        """Write the model as JSON (atomically)."""
        atomic_write_bytes(path, (json.dumps(self.to_dict(), indent=1, sort_keys=True)
                                  + "\n").encode())

    @classmethod
    def from_dict(cls, d: dict, where: str = "duration model") -> DurationModel:
        if not isinstance(d, dict) or d.get("kind") != KIND:
            raise SpeechError(f"{where}: not a vsynth duration model")
        if d.get("format_version") != FORMAT_VERSION:
            raise SpeechError(f"{where}: format_version {d.get('format_version')!r} is not "
                              f"supported (this vsynth reads [{FORMAT_VERSION}])")
        try:
            coef = {str(k): float(v) for k, v in d["coef"].items()}
            return cls(coef, float(d["intercept"]), float(d.get("smear", 1.0)),
                       float(d.get("pause", 0.15)), float(d.get("min_duration", 0.03)),
                       d.get("info"))
        except (KeyError, TypeError, ValueError, AttributeError) as e:
            raise SpeechError(f"{where}: malformed ({type(e).__name__}: {e})") from None

    @classmethod
    def load(cls, path: str | os.PathLike) -> DurationModel:
        """Read a model written by :meth:`save`.

        Raises
        ------
        SpeechError
            If the file is missing, not JSON, or not a duration model of a known version.
        """
        path = Path(path)
        if not path.is_file():
            raise missing_file(path, SpeechError)
        try:
            d = json.loads(path.read_text())
        except (UnicodeDecodeError, json.JSONDecodeError) as e:
            raise SpeechError(f"{path}: not valid JSON ({e})") from None
        return cls.from_dict(d, str(path))


_DEFAULT: DurationModel | None = None
DEFAULT_PATH = Path(__file__).resolve().parents[1] / "data" / "durations.json"


def default_durations() -> DurationModel:
    """The built-in model (``vsynth/data/durations.json``, learned from GRID speaker s1)."""
    global _DEFAULT
    if _DEFAULT is None:
        _DEFAULT = DurationModel.load(DEFAULT_PATH)
    return _DEFAULT


def fit_corpus(utterances: Iterable[tuple[Sequence[Segment], Sequence[Segment]]],
               lexicon=None, ridge: float = 1.0) -> DurationModel:
    """Fit a :class:`DurationModel` to aligned utterances ``(words, phones)``."""
    examples: list[tuple[PhoneContext, float]] = []
    pauses: list[float] = []
    for words, phones in utterances:
        examples += contexts_from_alignment(words, phones, lexicon)
        inner = [p for p in phones[1:-1] if p.label == "sp"]
        pauses += [p.duration for p in inner]
    return DurationModel.fit(examples, ridge=ridge, pauses=pauses)


def evaluate_durations(model: DurationModel,
                       train: Iterable[tuple[Sequence[Segment], Sequence[Segment]]],
                       test: Iterable[tuple[Sequence[Segment], Sequence[Segment]]],
                       lexicon=None) -> dict:
    """RMS error (ms) of predicted phone durations on ``test`` against two baselines.

    The baseline is each phone's mean duration over ``train`` (the global mean of all
    phones for a phone unseen there).

    Returns
    -------
    dict
        ``n_test_phones``, ``rms_ms`` (model), ``baseline_rms_ms`` (per-phone mean),
        ``ratio`` (model / baseline), ``mean_abs_ms`` for both.
    """
    tr = [ex for w, p in train for ex in contexts_from_alignment(w, p, lexicon)]
    te = [ex for w, p in test for ex in contexts_from_alignment(w, p, lexicon)]
    if not te:
        raise SpeechError("no test phones to evaluate on")
    sums: dict[str, list[float]] = {}
    for c, d in tr:
        sums.setdefault(c.phone, []).append(d)
    glob = float(np.mean([d for _, d in tr])) if tr else 0.08
    means = {p: float(np.mean(v)) for p, v in sums.items()}
    truth = np.array([d for _, d in te])
    pred = model.predict([c for c, _ in te])
    base = np.array([means.get(c.phone, glob) for c, _ in te])
    rms = float(np.sqrt(np.mean((pred - truth) ** 2))) * 1000
    brms = float(np.sqrt(np.mean((base - truth) ** 2))) * 1000
    return {"n_train_phones": len(tr), "n_test_phones": len(te),
            "rms_ms": round(rms, 2), "baseline_rms_ms": round(brms, 2),
            "ratio": round(rms / brms, 4),
            "mean_abs_ms": round(float(np.mean(np.abs(pred - truth))) * 1000, 2),
            "baseline_mean_abs_ms": round(float(np.mean(np.abs(base - truth))) * 1000, 2)}
