"""How well a listener understands a voice, with pocketsphinx standing in for the listener.

:func:`recognise` runs pocketsphinx's general US English model (the acoustic model, the
language model and the dictionary its package ships) on audio, free recognition with no
knowledge of the text; :func:`word_accuracy` scores recognised words against the text's,
as HTK does: ``(hits - insertions) / reference words`` over a Levenshtein alignment,
pooled over sentences.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
from pocketsphinx import Decoder
from scipy.signal import resample_poly

from vsynth.speech import normalise_text

__all__ = ["recognise", "word_counts", "word_accuracy", "reference_words", "HARVARD"]

#: Harvard sentences, list 1 (IEEE Recommended Practice for Speech Quality Measurements,
#: 1969): phonetically balanced everyday sentences, none in the GRID grammar.
HARVARD = [
    "The birch canoe slid on the smooth planks.",
    "Glue the sheet to the dark blue background.",
    "It's easy to tell the depth of a well.",
    "These days a chicken leg is a rare dish.",
    "Rice is often served in round bowls.",
    "The juice of lemons makes fine punch.",
    "The box was thrown beside the parked truck.",
    "The hogs were fed chopped corn and garbage.",
    "Four hours of steady work faced us.",
    "A large size in stockings is hard to sell.",
]

_decoder = None


def recognise(audio: np.ndarray, sample_rate: int) -> list[str]:
    """The words pocketsphinx hears in float mono ``audio`` (lower case, no fillers)."""
    global _decoder
    if _decoder is None:  # loading the model takes a second: once per process
        _decoder = Decoder(loglevel="FATAL")
    x = np.asarray(audio, np.float64)
    if sample_rate != 16000:
        x = resample_poly(x, 16000, sample_rate)
    pcm = (np.clip(x, -1, 1) * 32767).astype(np.int16).tobytes()
    _decoder.start_utt()
    _decoder.process_raw(pcm, full_utt=True)
    _decoder.end_utt()
    hyp = _decoder.hyp()
    words = [] if hyp is None else hyp.hypstr.lower().split()
    return [w.split("(")[0] for w in words if not w.startswith(("<", "[", "++"))]


def reference_words(text: str) -> list[str]:
    """The words of ``text`` as the recogniser's dictionary spells them."""
    return [w.rstrip(".") for w in normalise_text(text)]


def word_counts(ref: Sequence[str], hyp: Sequence[str]) -> tuple[int, int, int]:
    """``(hits, insertions, reference words)`` of the minimum-edit alignment of ``hyp``
    to ``ref`` (substitutions, deletions and insertions cost 1 each)."""
    n, m = len(ref), len(hyp)
    d = np.zeros((n + 1, m + 1), int)
    d[:, 0], d[0, :] = np.arange(n + 1), np.arange(m + 1)
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            d[i, j] = min(d[i - 1, j] + 1, d[i, j - 1] + 1,
                          d[i - 1, j - 1] + (ref[i - 1] != hyp[j - 1]))
    i, j, hits, ins = n, m, 0, 0
    while i > 0 or j > 0:
        if i > 0 and j > 0 and d[i, j] == d[i - 1, j - 1] + (ref[i - 1] != hyp[j - 1]):
            hits += ref[i - 1] == hyp[j - 1]
            i, j = i - 1, j - 1
        elif j > 0 and d[i, j] == d[i, j - 1] + 1:
            ins, j = ins + 1, j - 1
        else:
            i -= 1
    return hits, ins, n


def word_accuracy(pairs: Iterable[tuple[Sequence[str], Sequence[str]]]) -> float:
    """Pooled ``(hits - insertions) / reference words`` of ``(ref, hyp)`` pairs."""
    hits = ins = n = 0
    for ref, hyp in pairs:
        h, i, k = word_counts(ref, hyp)
        hits, ins, n = hits + h, ins + i, n + k
    return (hits - ins) / max(n, 1)
