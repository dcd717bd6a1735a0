"""Text (or a recording) to timed phones: the start of synthesis.

:func:`text_to_phones` converts a text stream to phones and durations with the lexicon
and the duration model. :func:`timed_phones` accepts timed phones from the user instead:
a TextGrid with a phone tier, or audio plus transcript aligned on the fly, so that a face
can be synthesised for a given recording.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

from vsynth.errors import SpeechError
from vsynth.speech.align import align_audio
from vsynth.speech.alignfiles import phones_from_textgrid, read_align, read_lab
from vsynth.speech.audio import load_audio
from vsynth.speech.duration import DurationModel, contexts_for_words, default_durations
from vsynth.speech.lexicon import Lexicon, default_lexicon
from vsynth.speech.phones import normalise_phone
from vsynth.speech.segments import Segment
from vsynth.speech.text import normalise_text

__all__ = ["text_to_phones", "timed_phones"]

_PHRASE = re.compile(r"[,;:.!?()\u2014\u2013]+|\s[-]\s")


def text_to_phones(text: str, rate: float = 1.0, durations: DurationModel | None = None,
                   lexicon: Lexicon | None = None, silence: float = 0.3,
                   pause: float | None = None) -> list[Segment]:
    """Convert text to timed phones.

    Parameters
    ----------
    text : str
        Free text; punctuation (``, ; : . ! ?``) marks phrase breaks, which become short
        pauses ``sp``.
    rate : float
        Speaking rate: 2.0 is twice as fast (every duration divided by ``rate``).
    durations : DurationModel, optional
        By default the built-in model learned from GRID speaker s1.
    lexicon : Lexicon, optional
        By default CMUdict with letter-to-sound for unknown words.
    silence : float
        Duration (s) of the leading and trailing ``sil`` (not scaled by ``rate``).
    pause : float, optional
        Duration (s) of a phrase-break ``sp`` before rate scaling; the model's by default.

    Returns
    -------
    list of Segment
        ``[("sil", 0, silence), (phone, start_s, end_s), ..., ("sil", t, t + silence)]``.

    Raises
    ------
    SpeechError
        If the text has no words, or a word cannot be pronounced.
    """
    model = durations or default_durations()
    lex = lexicon or default_lexicon()
    phrases = [p for p in _PHRASE.split(text) if p.strip()]
    words: list[str] = []
    pauses_after: list[bool] = []
    for ph in phrases:
        toks = normalise_text(ph)
        if toks:
            words += toks
            pauses_after += [False] * (len(toks) - 1) + [True]
    if not words:
        raise SpeechError(f"no words to say in {text!r}")
    pauses_after[-1] = False
    prons = lex.transcribe(words)
    stressed = [lex.pronounce(w, stress=True) for w in words]
    stressed = [s if [c.rstrip("012") for c in s] == p else None
                for s, p in zip(stressed, prons, strict=True)]
    ctx = contexts_for_words(prons, stressed, pauses_after)
    dur = model.predict(ctx, rate=rate)
    sp = (model.pause if pause is None else float(pause)) / rate
    out = [Segment("sil", 0.0, float(silence))]
    t = float(silence)
    k = 0
    for w, pr in enumerate(prons):
        for p in pr:
            out.append(Segment(p, t, t + float(dur[k])))
            t += float(dur[k])
            k += 1
        if pauses_after[w]:
            out.append(Segment("sp", t, t + sp))
            t += sp
    out.append(Segment("sil", t, t + float(silence)))
    return out


def timed_phones(source: str | os.PathLike, transcript: str | None = None,
                 tier: str | None = None) -> list[Segment]:
    """Timed phones given by the user: a TextGrid, or a recording aligned on the fly.

    Parameters
    ----------
    source : path-like
        A ``.TextGrid`` (its phone tier is read), an HTK ``.lab`` of phones, or any audio
        or video file (aligned to ``transcript``).
    transcript : str, optional
        Needed for audio; if omitted a ``.txt`` beside the audio, or a GRID ``.align``
        beside it (or in ``../align/``), supplies the words.
    tier : str, optional
        The TextGrid tier to read.

    Raises
    ------
    SpeechError
        If no transcript can be found for audio, or the file cannot be used.
    """
    path = Path(source)
    suffix = path.suffix.lower()
    if suffix == ".textgrid":
        return phones_from_textgrid(path, tier)
    if suffix == ".lab":
        try:
            return [Segment(normalise_phone(s.label), s.start, s.end) for s in read_lab(path)]
        except ValueError as e:
            raise SpeechError(f"{path}: {e}") from None
    if transcript is None:
        for cand in (path.with_suffix(".txt"),):
            if cand.is_file():
                transcript = cand.read_text()
        for cand in (path.with_suffix(".align"),
                     path.parent.parent / "align" / f"{path.stem}.align"):
            if transcript is None and cand.is_file():
                transcript = " ".join(s.label for s in read_align(cand))
    if transcript is None:
        raise SpeechError(f"{path}: give a transcript to align this recording to")
    return align_audio(load_audio(path), 16000, transcript)
