"""What every voice shares: :class:`Speech`, the :class:`Voice` interface, its errors, and
the text a voice is given.

A :class:`Voice` turns text into a :class:`Speech`: float32 mono samples, their sample
rate and timed ARPAbet phones that are contiguous and cover the audio, so a face can be
lip-synced to the voice's timing; ``timing`` says where that came from (``"voice"``: the
voice's own phoneme timing; ``"alignment"``: a forced alignment of its audio).
:func:`prepare_text` is what each voice does to the text first: numbers, abbreviations
and symbols written as they are said in English (:func:`vsynth.speech.spoken.spoken_text`,
for English voices) and the words of other scripts left out (named in a warning).
"""

from __future__ import annotations

import logging
import re
import unicodedata
from abc import ABC, abstractmethod
from dataclasses import dataclass, replace

import numpy as np

from vsynth.errors import SpeechError
from vsynth.speech.segments import Segment
from vsynth.speech.spoken import spoken_text

__all__ = ["Speech", "Voice", "VoiceError", "NoVoiceError", "TIMINGS", "sayable_words",
           "prepare_text", "merge_pauses", "close_edges"]

log = logging.getLogger(__name__)

#: Where a :class:`Speech`'s phone timing comes from.
TIMINGS = ("voice", "alignment")


class VoiceError(SpeechError):
    """A voice cannot be used: a voice file that cannot be read, an unknown language."""


class NoVoiceError(VoiceError):
    """No text-to-speech engine is installed or it does not start (bad configuration)."""

    exit_code = 78


@dataclass(frozen=True)
class Speech:
    """Synthesised speech.

    Attributes
    ----------
    audio : ndarray, shape (n_samples,), float32 in [-1, 1]
    sample_rate : int
    phones : list of Segment
        ARPAbet phones and ``sil`` / ``sp``, contiguous from 0 to ``duration``.
    dropped : tuple of str
        Words of the text the voice could not say (left out).
    voice : str
        The voice's name (``piper:en_US-joe-medium``, ``espeak-ng:en-us``, ...).
    timing : str
        ``"voice"`` if the phones are the voice's own timing, ``"alignment"`` if they come
        from force-aligning its audio (see :data:`TIMINGS`).
    """

    audio: np.ndarray
    sample_rate: int
    phones: list[Segment]
    dropped: tuple[str, ...] = ()
    voice: str = "voice"
    timing: str = "voice"

    @property
    def duration(self) -> float:
        """Length of the audio in seconds."""
        return len(self.audio) / self.sample_rate

    def padded(self, lead: float, tail: float) -> Speech:
        """The speech with at least ``lead`` / ``tail`` seconds of silence at each end.

        Silence the voice already put there counts; the edge ``sil`` phones grow to match.
        """
        ph = self.phones
        have_lead = ph[0].end if ph[0].label == "sil" else 0.0
        have_tail = ph[-1].duration if ph[-1].label == "sil" else 0.0
        n0 = int(round(max(0.0, lead - have_lead) * self.sample_rate))
        n1 = int(round(max(0.0, tail - have_tail) * self.sample_rate))
        d0 = n0 / self.sample_rate
        audio = np.concatenate([np.zeros(n0, np.float32), self.audio,
                                np.zeros(n1, np.float32)])
        out = [Segment(p.label, p.start + d0, p.end + d0) for p in ph]
        out = merge_pauses([Segment("sil", 0.0, d0)] + out
                           + [Segment("sil", out[-1].end, len(audio) / self.sample_rate)])
        return replace(self, audio=audio, phones=out)


class Voice(ABC):
    """A text-to-speech voice. Subclasses implement :meth:`synthesise`."""

    name = "voice"

    @abstractmethod
    def synthesise(self, text: str, rate: float = 1.0) -> Speech:
        """Speak ``text`` at ``rate`` (1.0 normal, 2.0 twice as fast).

        Raises
        ------
        SpeechError
            If nothing in the text can be said.
        """


# ---- text the voices can say ------------------------------------------------------------
_WORD = re.compile(r"\S+")


def _latin(ch: str) -> bool:
    """True for characters an English voice can read: Latin letters (accents allowed),
    digits, punctuation and symbols; False for letters of other scripts and emoji."""
    if ch.isascii():
        return True
    base = unicodedata.normalize("NFKD", ch)[0]
    if base.isascii():
        return True
    cat = unicodedata.category(base)
    if cat.startswith("L"):
        return unicodedata.name(base, "").startswith("LATIN")
    return cat[0] in "PZN" or cat in ("Sc", "Sm")  # punctuation, spaces, numbers, $ + ...


def sayable_words(text: str) -> tuple[str, list[str]]:
    """Split ``text`` into what an English voice can say and the words it cannot.

    Returns
    -------
    sayable : str
        ``text`` with the unsayable words removed (punctuation and spacing otherwise kept).
    dropped : list of str
        The removed words (any with a letter of a non-Latin script, or an emoji).
    """
    dropped: list[str] = []

    def keep(m: re.Match) -> str:
        w = m.group(0)
        core = w.strip(".,;:!?\"'()[]")
        if core and not all(_latin(c) for c in core):
            dropped.append(core)
            return w.replace(core, "")
        return w

    return _WORD.sub(keep, text), dropped



def merge_pauses(segments: list[Segment]) -> list[Segment]:
    """Drop empty segments and join neighbouring pauses (``sil`` wins over ``sp``)."""
    out: list[Segment] = []
    for s in segments:
        if s.end - s.start <= 1e-9:
            continue
        if out and s.label in ("sil", "sp") and out[-1].label in ("sil", "sp"):
            lab = "sil" if "sil" in (s.label, out[-1].label) else "sp"
            out[-1] = Segment(lab, out[-1].start, s.end)
        else:
            out.append(s)
    return out




def close_edges(segments: list[Segment]) -> list[Segment]:
    """Pauses merged, and a pause at either end labelled ``sil`` (the utterance's edge)."""
    segs = merge_pauses(segments)
    if segs and segs[0].label == "sp":
        segs[0] = Segment("sil", *segs[0][1:])
    if segs and segs[-1].label == "sp":
        segs[-1] = Segment("sil", *segs[-1][1:])
    return segs


def prepare_text(text: str, rate: float, english: bool = True) -> tuple[str, list[str]]:
    """What a voice says of ``text`` and the words it leaves out, after checking ``rate``.

    For an ``english`` voice the text is written as it is said
    (:func:`~vsynth.speech.spoken.spoken_text`); a voice of another language reads its
    numbers and abbreviations itself.

    Raises
    ------
    SpeechError
        For a rate that is not positive, or nothing sayable in the text.
    """
    if not rate > 0:
        raise SpeechError(f"speaking rate must be positive, not {rate}")
    sayable, dropped = sayable_words(text)
    if english:
        sayable = spoken_text(sayable)
    if dropped:
        log.warning("the voice cannot say %d word(s), left out: %s", len(dropped),
                    " ".join(dropped))
    if not re.search(r"\w", sayable):
        raise SpeechError(f"nothing the voice can say in {text!r}"
                          + (f" (dropped: {' '.join(dropped)})" if dropped else ""))
    return sayable, dropped


