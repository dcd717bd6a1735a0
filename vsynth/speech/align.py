"""HMM forced alignment with pocketsphinx (bundled en-us model, 16 kHz, 10 ms frames).

The recogniser runs in forced-alignment mode twice, as pocketsphinx requires: a word pass
(``set_align_text``), which may insert optional silences between words, then a phone pass
(``set_alignment``) that gives phone and state boundaries.

With known word boundaries (``word_bounds``, e.g. from a GRID ``.align``) each word is
aligned on its own span of audio, so the word boundaries are the given ones and only the
phone boundaries inside each word come from the recogniser; cepstral mean normalisation
uses the statistics of the whole utterance.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from vsynth.errors import SpeechError
from vsynth.speech.audio import to_int16
from vsynth.speech.lexicon import Lexicon, default_lexicon
from vsynth.speech.phones import VOWELS, normalise_phone
from vsynth.speech.segments import Segment
from vsynth.speech.text import normalise_text

__all__ = ["Aligner", "Alignment", "align_audio", "prepare_words", "SAMPLE_RATE"]

log = logging.getLogger(__name__)

#: The rate of pocketsphinx's bundled en-us acoustic model.
SAMPLE_RATE = 16000
_FRAME = 0.01
_NAME = re.compile(r"^@(.*?)(?:\((\d+)\))?$")


class Alignment(NamedTuple):
    """The result of a forced alignment: word and phone segments over the whole audio.

    ``words`` holds the transcript tokens and ``sil`` (edges) / ``sp`` (pauses between
    words); ``phones`` holds phones of :data:`~vsynth.speech.PHONES`. Both tiers cover
    ``0 .. duration`` without gaps. ``prons`` is the pronunciation chosen for each word.
    """

    words: list[Segment]
    phones: list[Segment]
    prons: list[list[str]]


def prepare_words(words: str | Sequence[str]) -> list[str]:
    """Normalise a transcript (text, or a token list such as GRID words) to lexicon tokens.

    ``sil``, ``sp`` and empty tokens are dropped.
    """
    if isinstance(words, str):
        words = words.split()
    toks = [w for w in words if w and w.lower() not in ("sil", "sp", "<sil>")]
    return normalise_text(" ".join(toks))


def _resample(audio: np.ndarray, sample_rate: int) -> np.ndarray:
    a = np.asarray(audio)
    if a.ndim == 2:  # (n, channels) -> mono
        a = a.mean(axis=1) if a.dtype != np.int16 else (a.mean(axis=1) / 32768.0)
    if a.ndim != 1:
        raise SpeechError(f"audio must be 1-D mono or (n, channels), got shape {a.shape}")
    if int(sample_rate) != SAMPLE_RATE:
        from math import gcd

        from scipy.signal import resample_poly

        f = a.astype(np.float32) / (32768.0 if a.dtype == np.int16 else 1.0)
        g = gcd(int(sample_rate), SAMPLE_RATE)
        a = resample_poly(f, SAMPLE_RATE // g, int(sample_rate) // g).astype(np.float32)
    return to_int16(a)


class Aligner:
    """A reusable forced aligner (one pocketsphinx decoder, created on first use).

    Parameters
    ----------
    lexicon : Lexicon, optional
        Pronunciations; every variant is offered to the recogniser, which picks one.
    time_offset : float
        Seconds added to every recogniser boundary (0 by default).
    max_edge_stop : float or None
        Longest duration (s) a plosive next to silence may keep. The closure of a stop
        after (or before) silence is silent too, so the recogniser often gives it part of
        the pause (GRID "place" gets P closures of 0.4-0.7 s); the excess is handed back to
        the silence. ``None`` keeps the recogniser's boundaries. Not applied with given
        word boundaries.
    **config
        Extra pocketsphinx configuration (e.g. ``beam=1e-60``).
    """

    def __init__(self, lexicon: Lexicon | None = None, time_offset: float = 0.0,
                 max_edge_stop: float | None = 0.08, **config):
        self.lexicon = lexicon or default_lexicon()
        self.time_offset = float(time_offset)
        self.max_edge_stop = max_edge_stop
        self.config = {"loglevel": "FATAL", **config}
        self._decoder = None
        self._cmn0 = ""
        self._known: dict[str, list[list[str]]] = {}
        #: Utterances whose phone pass failed and were aligned word by word instead.
        self.n_word_by_word = 0
        #: Words whose phones were shared out evenly because the recogniser failed on them.
        self.n_split_words = 0

    @property
    def decoder(self):
        """The pocketsphinx decoder (about 0.5 s to load the model the first time)."""
        if self._decoder is None:
            import pocketsphinx

            self._decoder = pocketsphinx.Decoder(**self.config)
            self._cmn0 = self._decoder.get_cmn(False)
        return self._decoder

    def _reset(self) -> None:
        """Put the decoder in the same state before every utterance.

        Feature extraction and live cepstral mean normalisation carry state from one
        utterance to the next, which would make results depend on the order clips are
        aligned in (and so on the worker scheduling); they are re-initialised.
        """
        self.decoder.reinit_feat()
        self.decoder.set_cmn(self._cmn0)

    def _register(self, token: str) -> list[list[str]]:
        if token not in self._known:
            prons = self.lexicon.pronunciations(token)
            for k, pron in enumerate(prons):
                name = f"@{token}" if k == 0 else f"@{token}({k + 1})"
                self.decoder.add_word(name, " ".join(pron), False)
            self._known[token] = prons
        return self._known[token]

    def _word_pass(self, pcm: bytes, text: str) -> list[tuple[str, int, int]]:
        d = self.decoder
        d.set_align_text(text)
        d.start_utt()
        d.process_raw(pcm, full_utt=True)
        d.end_utt()
        segs = d.seg()
        if segs is None:
            raise RuntimeError("the word pass found no path through the transcript")
        return [(s.word, s.start_frame, s.end_frame + 1) for s in segs]

    def _phone_pass(self, pcm: bytes):
        d = self.decoder
        d.set_alignment()
        d.start_utt()
        d.process_raw(pcm, full_utt=True)
        d.end_utt()
        al = d.get_alignment()
        if al is None:
            raise RuntimeError("the phone pass produced no alignment")
        out = []
        for w in al:
            phones = [(p.name, p.start, p.start + p.duration) for p in w]
            out.append((w.name, w.start, w.start + w.duration, phones))
        return out

    def _pass(self, pcm: bytes, text: str):
        self._word_pass(pcm, text)
        return self._phone_pass(pcm)

    def _decode(self, pcm16: np.ndarray, tokens: list[str]):
        """Word pass then phone pass; if the phone pass fails, align phones word by word.

        pocketsphinx's phone pass is constrained by the word pass's segmentation and
        occasionally finds no path through it ("Alignment failed in frame N"); the word
        boundaries of the word pass are then kept and each word's phones are aligned
        inside its own span.
        """
        pcm = pcm16.tobytes()
        text = " ".join(f"@{t}" for t in tokens)
        try:
            segs = self._word_pass(pcm, text)
        except RuntimeError as e:
            raise SpeechError(f"forced alignment failed for {' '.join(tokens)!r}: "
                              f"{e}") from None
        try:
            return self._phone_pass(pcm)
        except RuntimeError as first:
            log.debug("phone pass failed (%s); aligning word by word", first)
        self.n_word_by_word += 1
        bounds = [(a * _FRAME, b * _FRAME) for name, a, b in segs if _NAME.match(name)]
        return self._align_bounded(pcm16, tokens, bounds)

    def align(self, audio: np.ndarray, sample_rate: int, words: str | Sequence[str],
              word_bounds: Sequence[tuple[float, float]] | None = None) -> Alignment:
        """Align a transcript to audio.

        Parameters
        ----------
        audio : ndarray, shape (n_samples,)
            Mono float in [-1, 1] or int16, at ``sample_rate``.
        sample_rate : int
            Resampled to 16 kHz if different.
        words : str or list of str
            The transcript (normalised with :func:`normalise_text`); ``sil``/``sp`` tokens
            are ignored, so the labels of a GRID ``.align`` can be passed as they are.
        word_bounds : list of (start_s, end_s) or of Segment, optional
            One span per transcript word: each word is aligned inside its span. Segments
            ``(label, start, end)`` may include ``sil``/``sp``, which are skipped, so the
            result of :func:`~vsynth.speech.read_align` can be passed as it is.

        Returns
        -------
        Alignment

        Raises
        ------
        SpeechError
            If a word cannot be pronounced, the audio is too short, or alignment fails.
        """
        tokens = prepare_words(words)
        if not tokens:
            raise SpeechError("empty transcript")
        for t in tokens:
            self._register(t)
        pcm16 = _resample(audio, sample_rate)
        self._reset()
        duration = len(pcm16) / SAMPLE_RATE
        n_phones = sum(len(self._known[t][0]) for t in tokens)
        if duration < 0.03 * n_phones:
            raise SpeechError(f"audio of {duration:.2f} s is too short for {n_phones} phones")
        if word_bounds is not None:
            word_bounds = _spans(word_bounds)
        if word_bounds is None:
            raw = self._decode(pcm16, tokens)
        else:
            raw = self._align_bounded(pcm16, tokens, word_bounds)
        return self._collect(raw, tokens, duration, trim=word_bounds is None)

    def _align_bounded(self, pcm16: np.ndarray, tokens: list[str],
                       bounds: Sequence[tuple[float, float]]):
        if len(bounds) != len(tokens):
            raise SpeechError(f"{len(bounds)} word spans given for {len(tokens)} words "
                              f"({' '.join(tokens)})")
        d = self.decoder
        # Cepstral means of the whole utterance, so short word spans are normalised alike.
        d.set_align_text(" ".join(f"@{t}" for t in tokens))
        d.start_utt()
        d.process_raw(pcm16.tobytes(), full_utt=True)
        d.end_utt()
        cmn = d.get_cmn(False)
        # The word search needs room to finish: each span is followed by a short pad of
        # the quietest audio of the utterance. Words are forced to start at frame 0.
        pad = _quiet_pad(pcm16)
        raw = []
        for tok, (s, e) in zip(tokens, bounds, strict=True):
            i0, i1 = int(round(s * SAMPLE_RATE)), int(round(e * SAMPLE_RATE))
            f0 = int(round(s / _FRAME))
            f1 = max(int(round(e / _FRAME)), f0 + 1)
            chunk = np.concatenate([pcm16[i0:i1], pad]).tobytes()
            prons = self._known[tok]
            if len(prons[0]) == 1:  # one phone: it is the span, nothing to align
                raw.append((f"@{tok}", f0, f1, [(prons[0][0], f0, f1)]))
                continue
            try:
                d.set_cmn(cmn)
                got = self._pass(chunk, f"@{tok}")
                entries = [g for g in got if g[0].startswith("@")]
            except RuntimeError as err:
                log.debug("word %r in %.3f..%.3f s: %s", tok, s, e, err)
                entries = []
            if len(entries) != 1:
                # The recogniser found no path for the word alone (it happens for a few
                # short words): share the span among its phones, vowels counting double.
                log.debug("word %r in %.3f..%.3f s did not align; splitting its span",
                          tok, s, e)
                self.n_split_words += 1
                raw.append((f"@{tok}", f0, f1, _split_span(prons[0], f0, f1)))
                continue
            name, _, _, phones = entries[0]
            # The word fills its span exactly: boundaries are clipped into it, keeping at
            # least one frame per phone, and the first / last phone reach the span edges.
            n = len(phones)
            cuts = [f0]
            for j, (_, _, b) in enumerate(phones[:-1]):
                lo = cuts[-1] + 1
                hi = f1 - (n - 1 - j)
                cuts.append(min(max(b + f0, lo), max(hi, lo)))
            cuts.append(max(f1, cuts[-1] + 1))
            phones = [(p, cuts[j], cuts[j + 1]) for j, (p, _, _) in enumerate(phones)]
            raw.append((name, f0, cuts[-1], phones))
        return raw

    def _collect(self, raw, tokens: list[str], duration: float, trim: bool = True
                 ) -> Alignment:
        off = self.time_offset
        n_frames = int(round(duration / _FRAME))
        words: list[Segment] = []
        phones: list[Segment] = []
        prons: list[list[str]] = []
        k = 0

        def sil(a: float, b: float):
            if b <= a:
                return
            for tier in (words, phones):
                lab = "sil" if not tier or a <= 0.0 else "sp"
                if tier and tier[-1].label in ("sil", "sp"):
                    tier[-1] = Segment(tier[-1].label, tier[-1].start, b)
                else:
                    tier.append(Segment(lab, a, b))

        t = 0.0
        for name, f0, f1, ph in raw:
            m = _NAME.match(name)
            a = min(max(f0 * _FRAME + off, t), n_frames * _FRAME)
            if m is None:  # <sil>, <s>, </s>, fillers
                sil(t, max(a, f1 * _FRAME + off))
                t = max(t, f1 * _FRAME + off)
                continue
            tok, variant = m.group(1), int(m.group(2) or 1)
            if k >= len(tokens) or tok != tokens[k]:
                raise SpeechError(f"aligner returned word {tok!r} out of order")
            sil(t, a)
            t = a
            pron = []
            for j, (p, _pa, pb) in enumerate(ph):
                b = pb * _FRAME + off if j < len(ph) - 1 else f1 * _FRAME + off
                b = max(b, t)
                phones.append(Segment(normalise_phone(p), t, b))
                pron.append(phones[-1].label)
                t = b
            words.append(Segment(tok, a, t))
            expect = self._known[tok][variant - 1]
            if pron != expect:
                raise SpeechError(f"aligner phones {pron} differ from lexicon {expect}")
            prons.append(pron)
            k += 1
        if k != len(tokens):
            raise SpeechError(f"aligner returned {k} of {len(tokens)} words")
        end = max(duration, t)
        sil(t, end)
        # The last silence is an utterance edge.
        for tier in (words, phones):
            if tier[-1].label == "sp" and tier[-1].end >= end - 1e-9:
                tier[-1] = Segment("sil", tier[-1].start, tier[-1].end)
        if trim and self.max_edge_stop is not None:
            words, phones = _trim_edge_stops(words, phones, float(self.max_edge_stop))
        words = [Segment(w.label, round(w.start, 6), round(w.end, 6)) for w in words]
        phones = [Segment(p.label, round(p.start, 6), round(p.end, 6)) for p in phones]
        return Alignment(words, phones, prons)


def _spans(bounds) -> list[tuple[float, float]]:
    out = []
    for b in bounds:
        if len(b) == 3:
            if str(b[0]).lower() in ("sil", "sp", ""):
                continue
            b = b[1:]
        if len(b) != 2 or not float(b[1]) >= float(b[0]):
            raise SpeechError(f"bad word span {tuple(b)!r}")
        out.append((float(b[0]), float(b[1])))
    return out


_STOPS = frozenset(["P", "B", "T", "D", "K", "G"])


def _trim_edge_stops(words: list[Segment], phones: list[Segment], cap: float
                     ) -> tuple[list[Segment], list[Segment]]:
    """Give the silent part of over-long plosives next to a pause back to the pause.

    A plosive at the very start or end of the audio gets a new ``sil`` segment.
    """
    ph = list(phones)
    moved: dict[float, float] = {}  # old word-boundary time -> new time
    out: list[Segment] = []
    for i, p in enumerate(ph):
        if p.label not in _STOPS or p.duration <= cap:
            out.append(p)
            continue
        before = i == 0 or ph[i - 1].label in ("sil", "sp")
        after = i + 1 == len(ph) or ph[i + 1].label in ("sil", "sp")
        if before:
            new = p.end - cap
            moved[p.start] = new
            if out and out[-1].label in ("sil", "sp"):
                out[-1] = out[-1]._replace(end=new)
            else:
                out.append(Segment("sil", p.start, new))
            out.append(p._replace(start=new))
        elif after:
            new = p.start + cap
            moved[p.end] = new
            out.append(p._replace(end=new))
            if i + 1 < len(ph):
                ph[i + 1] = ph[i + 1]._replace(start=new)
            else:
                out.append(Segment("sil", new, p.end))
        else:
            out.append(p)
    if not moved:
        return words, phones
    real = [w._replace(start=moved.get(w.start, w.start), end=moved.get(w.end, w.end))
            for w in words if w.label not in ("sil", "sp")]
    wout: list[Segment] = []
    t = out[0].start
    for w in real:
        if w.start > t + 1e-9:
            wout.append(Segment("sil" if not wout else "sp", t, w.start))
        wout.append(w)
        t = w.end
    if out[-1].end > t + 1e-9:
        wout.append(Segment("sil", t, out[-1].end))
    return wout, out


def _split_span(pron: list[str], f0: int, f1: int) -> list[tuple[str, int, int]]:
    """Share frames ``f0..f1`` among the phones, vowels weighted 2, consonants 1."""
    w = np.array([2.0 if p in VOWELS else 1.0 for p in pron])
    n = len(pron)
    edges = f0 + np.round(np.concatenate([[0], np.cumsum(w)]) / w.sum() * (f1 - f0))
    edges = edges.astype(int)
    for j in range(1, n + 1):  # at least one frame each
        edges[j] = max(edges[j], edges[j - 1] + 1)
    edges[n] = max(edges[n], f1)
    return [(p, int(edges[j]), int(edges[j + 1])) for j, p in enumerate(pron)]


def _quiet_pad(pcm16: np.ndarray, seconds: float = 0.15) -> np.ndarray:
    """The lowest-energy stretch of ``seconds`` in the utterance (its background noise)."""
    n = int(seconds * SAMPLE_RATE)
    if len(pcm16) <= n:
        return np.zeros(n, dtype=np.int16)
    hop = n // 4
    x = pcm16.astype(np.float64)
    starts = np.arange(0, len(x) - n + 1, hop)
    energy = [float(np.mean(x[i:i + n] ** 2)) for i in starts]
    i = int(starts[int(np.argmin(energy))])
    return pcm16[i:i + n].copy()


_ALIGNER: Aligner | None = None


def align_audio(audio: np.ndarray, sample_rate: int, words: str | Sequence[str],
                word_bounds: Sequence[tuple[float, float]] | None = None) -> list[Segment]:
    """Force-align a transcript to audio and return the phone segments.

    A shortcut for :meth:`Aligner.align` with a process-wide default aligner; see there
    for the parameters. Returns the ``phones`` tier: ``[(phone, start_s, end_s), ...]``
    covering the whole audio, ``sil`` at the edges and ``sp`` at pauses.
    """
    global _ALIGNER
    if _ALIGNER is None:
        _ALIGNER = Aligner()
    return _ALIGNER.align(audio, sample_rate, words, word_bounds).phones
