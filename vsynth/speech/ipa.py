"""A neural voice's own phone timing: its IPA phonemes and their durations -> ARPAbet.

A Piper voice speaks a sentence from a sequence of phoneme ids (eSpeak NG's IPA, one id
per code point, each followed by a padding id) and its duration predictor gives every id
a number of audio samples; the samples add up to the audio exactly. :func:`id_durations`
pairs the symbols with those samples and :func:`phones_from_durations` turns them into
contiguous ARPAbet phones:

- a symbol starts with the padding before it (the model's transition into it) and ends
  with its own samples. Against pocketsphinx's alignment of the same audio (the aligner
  that cut the codebook's units) on 13 sentences, phones started a median 6 ms later this
  way, 16 ms with the boundary mid-padding and 26 ms with the padding after the symbol
  (Piper's own grouping);
- two-symbol phones are joined (``aɪ`` AY, ``tʃ`` CH, ...); a stress mark (``ˈ``) is the
  onset of the phone after it (a median 6 ms from the aligner; 13 ms as the end of the
  phone before), a length or syllabic mark (``ː``, ``n̩``) part of the phone before;
- clause punctuation (``, . ? ! ; :``) is a pause ``sp``, with any space beside it (the
  model puts the pause after a comma on the space); any other space is shared half and
  half between the phones either side (words run on in speech);
- the start (``^``) and end (``$``) symbols are ``sil``.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence

from vsynth.speech.segments import Segment

__all__ = ["IPA_ARPABET", "IPA_PAIRS", "id_durations", "phones_from_durations"]

log = logging.getLogger(__name__)

#: One IPA symbol of eSpeak NG's English (and near neighbours) -> ARPAbet phone.
IPA_ARPABET: dict[str, str] = {
    # vowels
    "i": "IY", "ɪ": "IH", "ᵻ": "IH", "ɨ": "IH", "e": "EH", "ɛ": "EH", "æ": "AE", "a": "AE",
    "ɑ": "AA", "ɒ": "AA", "ɔ": "AO", "o": "OW", "ʊ": "UH", "u": "UW", "ʌ": "AH", "ə": "AH",
    "ɐ": "AH", "ɘ": "AH", "ɵ": "AH", "ɜ": "ER", "ɚ": "ER", "ɝ": "ER", "ɞ": "ER", "ø": "ER",
    "œ": "ER", "y": "UW", "ʏ": "UH", "ɯ": "UW", "ɤ": "AH",
    # consonants
    "p": "P", "b": "B", "t": "T", "d": "D", "k": "K", "ɡ": "G", "g": "G", "q": "K",
    "f": "F", "v": "V", "θ": "TH", "ð": "DH", "s": "S", "z": "Z", "ʃ": "SH", "ʒ": "ZH",
    "h": "HH", "ɦ": "HH", "x": "K", "χ": "K", "ç": "HH", "m": "M", "n": "N", "ŋ": "NG",
    "ɲ": "N", "l": "L", "ɫ": "L", "ɬ": "L", "ɹ": "R", "r": "R", "ɻ": "R", "ʁ": "R",
    "ɾ": "T", "ʔ": "T", "j": "Y", "w": "W", "ʍ": "W", "β": "V", "ɣ": "G",
}
#: Two IPA symbols that make one ARPAbet phone (diphthongs, affricates).
IPA_PAIRS: dict[str, str] = {
    "aɪ": "AY", "aʊ": "AW", "eɪ": "EY", "oʊ": "OW", "əʊ": "OW", "ɔɪ": "OY", "tʃ": "CH",
    "dʒ": "JH", "eə": "EH", "ɪə": "IH", "ʊə": "UH",
}
_STRESS = frozenset("ˈˌ")
#: Marks that change the symbol before them: length, syllabic, palatalised, aspirated,
#: nasal, rhotic, dental, non-syllabic, cedilla, labialised.
_MODIFIERS = frozenset("ːˑʲʰ˞ʷ\u0303\u0329\u032a\u032f\u0327")
_PAUSES = frozenset(",.;:!?")
_BOS, _EOS, _PAD = "^", "$", "_"
_JOIN = "join"  # a space (or a quote, a hyphen): shared between its neighbours


def id_durations(phonemes: Sequence[str], phoneme_ids: Sequence[int],
                 id_samples: Sequence[int], id_map: Mapping[str, Sequence[int]]
                 ) -> list[tuple[str, int, int]] | None:
    """Each symbol of a sentence with its own samples and its padding's.

    Parameters
    ----------
    phonemes : sequence of str
        The sentence's phoneme symbols (without the start and end symbols).
    phoneme_ids, id_samples : sequences of int
        The ids the voice spoke (``^ _ p1 _ p2 _ ... pN _ $``) and the samples of each.
    id_map : mapping
        The voice's symbol -> ids map.

    Returns
    -------
    list of (symbol, samples, padding_samples), or None
        From ``^`` to ``$``; None if the ids are not those of the symbols (a symbol the
        voice does not know was left out), so no timing can be read from them.
    """
    if len(phoneme_ids) != len(id_samples):
        return None
    pad = list(id_map.get(_PAD, []))
    out, k = [], 0
    for sym in [_BOS, *phonemes, _EOS]:
        ids = list(id_map.get(sym, []))
        if not ids and sym not in (_BOS, _EOS):
            continue  # the voice drops symbols it has no id for (it warns)
        want = ids + (pad if sym != _EOS else [])
        if list(phoneme_ids[k:k + len(want)]) != want:
            return None
        n_pad = len(want) - len(ids)
        own = int(sum(id_samples[k:k + len(ids)]))
        padding = int(sum(id_samples[k + len(ids):k + len(ids) + n_pad]))
        out.append((sym, own, padding))
        k += len(ids) + n_pad
    return out if k == len(phoneme_ids) else None


def _spans(tokens, sample_rate: float, t0: float) -> list[tuple[str, float, float]]:
    """Each symbol's span (s): the padding before it, then its own samples; the first
    starts at ``t0``, the last ends at the last sample."""
    out, pos, start = [], 0, t0
    total = sum(own + pad for _, own, pad in tokens)
    for i, (sym, own, pad) in enumerate(tokens):
        end = pos + own if i < len(tokens) - 1 else total  # (the padding goes to the next)
        out.append((sym, start, t0 + end / sample_rate))
        start = t0 + end / sample_rate
        pos += own + pad
    return out


def _group(spans) -> list[list]:
    """Symbols -> ``[label, start, end]`` items: ARPAbet phones, ``sil``/``sp`` and joiners."""
    items: list[list] = []
    onset = None  # a stress mark's start: the next phone begins there
    i = 0
    while i < len(spans):
        sym, s, e = spans[i]
        i += 1
        if sym in _STRESS:
            onset = s if onset is None else onset
            continue
        if sym in _MODIFIERS and items and items[-1][0] not in ("sil", "sp", _JOIN):
            items[-1][2] = e
            continue
        if sym in (_BOS, _EOS):
            items.append(["sil", s, e])
            continue
        if sym in _PAUSES:
            items.append(["sp", s, e])
            continue
        if i < len(spans) and sym + spans[i][0] in IPA_PAIRS:
            label, e = IPA_PAIRS[sym + spans[i][0]], spans[i][2]
            i += 1
        elif sym in IPA_ARPABET:
            label = IPA_ARPABET[sym]
        elif sym.isalpha():
            log.warning("voice phoneme %r has no ARPAbet mapping; read as AH", sym)
            label = "AH"
        else:  # a space, a hyphen, a quote, a stray mark
            items.append([_JOIN, s if onset is None else onset, e])
            onset = None
            continue
        items.append([label, s if onset is None else onset, e])
        onset = None
    if onset is not None:  # a stress mark with no phone after it
        items.append([_JOIN, onset, spans[-1][2]])
    return items


def _resolve_joiners(items: list[list]) -> list[Segment]:
    """A joiner next to a pause becomes pause; between two phones it is split at its
    middle."""
    out: list[Segment] = []
    for k, (label, s, e) in enumerate(items):
        if label != _JOIN:
            out.append(Segment(label, s, e))
            continue
        before = items[k - 1][0] if k else "sil"
        after = items[k + 1][0] if k + 1 < len(items) else "sil"
        if before in ("sil", "sp", _JOIN) or after in ("sil", "sp"):
            out.append(Segment("sp", s, e))
        else:
            mid = (s + e) / 2
            if out:
                out[-1] = Segment(out[-1].label, out[-1].start, mid)
            items[k + 1][1] = mid
    return out


def phones_from_durations(tokens: Sequence[tuple[str, int, int]], sample_rate: float,
                          t0: float = 0.0) -> list[Segment]:
    """Contiguous ARPAbet phones of one sentence from its symbols' samples.

    Parameters
    ----------
    tokens : sequence of (symbol, samples, padding_samples)
        As :func:`id_durations` gives them, ``^`` first and ``$`` last.
    sample_rate : float
    t0 : float
        Where the sentence starts in the audio (s).

    Returns
    -------
    list of Segment
        From ``t0`` to ``t0`` + the sentence's samples, without gaps; ``sil`` at the ends,
        ``sp`` for pauses (neighbouring pauses not yet merged).
    """
    if not tokens:
        return []
    return _resolve_joiners(_group(_spans(tokens, sample_rate, t0)))
