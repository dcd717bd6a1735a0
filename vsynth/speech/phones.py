"""The phone set: ARPAbet without stress (39 phones) plus silence and short pause.

Viseme classes and broad phonetic classes are data, used for fallbacks (a phone with no
examples borrows from its viseme class), for context features of the duration model and
for reports.
"""

from __future__ import annotations

import re

__all__ = [
    "PHONES",
    "ARPABET",
    "SILENCES",
    "VOWELS",
    "CONSONANTS",
    "VISEMES",
    "VISEME_CLASSES",
    "MANNER",
    "normalise_phone",
    "is_silence",
]

#: The 39 ARPAbet phones of the CMU Pronouncing Dictionary, stress removed.
ARPABET: list[str] = [
    "AA", "AE", "AH", "AO", "AW", "AY", "B", "CH", "D", "DH", "EH", "ER", "EY", "F", "G",
    "HH", "IH", "IY", "JH", "K", "L", "M", "N", "NG", "OW", "OY", "P", "R", "S", "SH",
    "T", "TH", "UH", "UW", "V", "W", "Y", "Z", "ZH",
]

#: Silence (utterance edges, long pauses) and short pause (between words).
SILENCES: list[str] = ["sil", "sp"]

#: Every phone label vsynth uses: 39 ARPAbet phones then ``"sil"`` and ``"sp"``.
PHONES: list[str] = ARPABET + SILENCES

VOWELS: frozenset[str] = frozenset(
    ["AA", "AE", "AH", "AO", "AW", "AY", "EH", "ER", "EY", "IH", "IY", "OW", "OY", "UH", "UW"])
CONSONANTS: frozenset[str] = frozenset(ARPABET) - VOWELS

#: Broad manner classes (used as phone context by the duration model).
MANNER: dict[str, str] = {
    **{p: "vowel" for p in VOWELS},
    **{p: "stop" for p in ["B", "D", "G", "K", "P", "T"]},
    **{p: "affricate" for p in ["CH", "JH"]},
    **{p: "fricative" for p in ["DH", "F", "HH", "S", "SH", "TH", "V", "Z", "ZH"]},
    **{p: "nasal" for p in ["M", "N", "NG"]},
    **{p: "liquid" for p in ["L", "R"]},
    **{p: "glide" for p in ["W", "Y"]},
    "sil": "sil",
    "sp": "sil",
}

#: Viseme classes: phones that look alike on the lips, after the usual consonant groupings
#: (bilabial, labiodental, dental, alveolar, sibilant, post-alveolar, velar/glottal) and
#: vowels grouped by lip opening and rounding.
VISEME_CLASSES: dict[str, list[str]] = {
    "bilabial": ["P", "B", "M"],
    "labiodental": ["F", "V"],
    "dental": ["TH", "DH"],
    "alveolar": ["T", "D", "N", "L"],
    "sibilant": ["S", "Z"],
    "postalveolar": ["SH", "ZH", "CH", "JH"],
    "velar": ["K", "G", "NG", "HH"],
    "rhotic": ["R", "ER"],
    "rounded": ["W", "UW", "UH", "OW", "OY"],
    "open": ["AA", "AO", "AW", "AH", "AY"],
    "spread": ["AE", "EH", "EY", "IH", "IY", "Y"],
    "silence": ["sil", "sp"],
}

#: Phone -> viseme class name, for every phone of :data:`PHONES`.
VISEMES: dict[str, str] = {p: cls for cls, ps in VISEME_CLASSES.items() for p in ps}

_STRESS = re.compile(r"[012]$")
_ALIASES = {"SIL": "sil", "SP": "sp", "": "sil", "<SIL>": "sil", "PAU": "sp", "SIL0": "sil",
            "H#": "sil", "PAUSE": "sp", "#": "sil"}


def normalise_phone(label: str) -> str:
    """Map a phone label from a lexicon, an aligner or a file to one of :data:`PHONES`.

    Stress digits are removed and case is normalised; silences (``SIL``, ``<sil>``, empty
    labels, ``pau``) become ``"sil"`` or ``"sp"``.

    Raises
    ------
    ValueError
        If the label is not a known phone.
    """
    lab = label.strip()
    up = lab.upper()
    if up in _ALIASES:
        return _ALIASES[up]
    if lab in ("sil", "sp"):
        return lab
    up = _STRESS.sub("", up)
    if up in VISEMES:
        return up
    raise ValueError(f"unknown phone label {label!r}")


def is_silence(phone: str) -> bool:
    """True for ``"sil"`` and ``"sp"``."""
    return phone in ("sil", "sp")
