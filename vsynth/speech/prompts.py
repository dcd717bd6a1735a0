"""The sentences a new wearer reads at enrolment, and their phone coverage.

The shipped list (``vsynth/data/prompts.txt``, made by ``tools/make_prompts.py``) is drawn
from a GRID-like grammar of six-word sentences (``command colour object preposition digit
adverb``) whose vocabulary reaches every ARPAbet phone, GRID's own included, and chosen
greedily, in order, for the phones and phone pairs (diphones, the sentence edges as
silence) it still lacks: any first ``N`` of the list is as well covered as ``N`` sentences
of that grammar can be. One line a prompt: ``NAME<TAB>words``; ``#`` starts a comment.
"""

from __future__ import annotations

import os
from collections import Counter
from collections.abc import Sequence
from importlib import resources
from pathlib import Path

from vsynth.errors import SpeechError
from vsynth.speech.lexicon import pronounce
from vsynth.speech.phones import PHONES, SILENCES

__all__ = ["load_prompts", "default_prompts_path", "sentence_phones", "coverage"]


def default_prompts_path() -> Path:
    """The shipped prompt list."""
    return Path(str(resources.files("vsynth") / "data" / "prompts.txt"))


def load_prompts(path: str | os.PathLike | None = None) -> list[tuple[str, str]]:
    """``(name, words)`` of every prompt of a list (default the shipped one), in order.

    Raises
    ------
    SpeechError
        For a line without a name and words, a repeated name, or a word the lexicon cannot
        pronounce (the aligner would fail on it), naming the file and line.
    """
    path = Path(path) if path else default_prompts_path()
    out, seen = [], set()
    for i, line in enumerate(path.read_text().splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        name, _, words = line.partition("\t")
        if not words.strip() or not name.strip() or "/" in name:
            raise SpeechError(f"{path}:{i}: expected NAME<TAB>words, got {line!r}")
        if name in seen:
            raise SpeechError(f"{path}:{i}: prompt name {name!r} repeated")
        try:
            sentence_phones(words)
        except SpeechError as e:
            raise SpeechError(f"{path}:{i}: {e}") from None
        seen.add(name)
        out.append((name.strip(), " ".join(words.split())))
    if not out:
        raise SpeechError(f"{path}: no prompts")
    return out


def sentence_phones(words: str) -> list[str]:
    """The sentence's phones (ARPAbet, no stress), between silences: ``["sil", ...,
    "sil"]``."""
    phones = ["sil"]
    for w in words.lower().split():
        phones += pronounce(w.strip(".,;:!?"))
    return phones + ["sil"]


def coverage(sentences: Sequence[str]) -> dict:
    """How well ``sentences`` cover the phone set.

    Returns
    -------
    dict
        ``phones`` (phone -> occurrences), ``missing`` (phones never said), ``diphones``
        (distinct phone pairs, silence included), ``contexts`` (phone -> distinct
        left-right neighbour pairs) and ``min_contexts`` over the phones said.
    """
    counts: Counter = Counter()
    pairs, contexts = set(), {}
    for s in sentences:
        ph = sentence_phones(s)
        counts.update(p for p in ph if p not in SILENCES)
        pairs.update(zip(ph, ph[1:], strict=False))
        for a, p, b in zip(ph, ph[1:], ph[2:], strict=False):
            contexts.setdefault(p, set()).add((a, b))
    speech = [p for p in PHONES if p not in SILENCES]
    said = {p: len(contexts.get(p, ())) for p in speech if counts[p]}
    return {"phones": dict(counts), "missing": [p for p in speech if not counts[p]],
            "diphones": len(pairs),
            "contexts": said, "min_contexts": min(said.values()) if said else 0}
