"""Timed segments ``(label, start_s, end_s)`` and small helpers on lists of them."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import NamedTuple

__all__ = ["Segment", "check_segments", "words_from_phones"]


class Segment(NamedTuple):
    """One labelled interval; a tuple ``(label, start, end)`` with times in seconds."""

    label: str
    start: float
    end: float

    @property
    def duration(self) -> float:
        """``end - start`` in seconds."""
        return self.end - self.start


def check_segments(segments: Iterable[Sequence], where: str = "segments",
                   contiguous: bool = False, tol: float = 1e-6) -> list[Segment]:
    """Return ``segments`` as :class:`Segment` values after checking their order.

    Parameters
    ----------
    segments : iterable of (label, start, end)
    where : str
        Named in the error message.
    contiguous : bool
        Also require each segment to start where the previous one ended.
    tol : float
        Tolerance in seconds for overlaps and gaps.

    Raises
    ------
    ValueError
        If a segment ends before it starts, overlaps the previous one, or (with
        ``contiguous``) leaves a gap.
    """
    out: list[Segment] = []
    for i, seg in enumerate(segments):
        label, start, end = seg
        s = Segment(str(label), float(start), float(end))
        if not s.end >= s.start - tol:
            raise ValueError(f"{where}: segment {i} {s.label!r} ends ({s.end}) before it "
                             f"starts ({s.start})")
        if out:
            prev = out[-1]
            if s.start < prev.end - tol:
                raise ValueError(f"{where}: segment {i} {s.label!r} starts at {s.start} "
                                 f"before the previous one ends ({prev.end})")
            if contiguous and s.start > prev.end + tol:
                raise ValueError(f"{where}: gap between segment {i - 1} and {i} "
                                 f"({prev.end} .. {s.start})")
        out.append(s)
    return out


def words_from_phones(phones: Sequence[Segment], pronunciations: Sequence[Sequence[str]],
                      words: Sequence[str]) -> list[Segment]:
    """Group a phone segmentation back into words.

    Parameters
    ----------
    phones : list of Segment
        Phone segments, silences (``sil``/``sp``) anywhere between words.
    pronunciations : list of list of str
        The phones of each word in order.
    words : list of str
        The word labels.

    Returns
    -------
    list of Segment
        One segment per word, plus ``sil``/``sp`` segments for the silences.
    """
    out: list[Segment] = []
    i = 0
    for w, pron in zip(words, pronunciations, strict=True):
        while i < len(phones) and phones[i].label in ("sil", "sp"):
            out.append(phones[i])
            i += 1
        n = len(pron)
        if i + n > len(phones):
            raise ValueError(f"phones run out while grouping word {w!r}")
        got = [p.label for p in phones[i:i + n]]
        if got != list(pron):
            raise ValueError(f"word {w!r}: expected phones {list(pron)}, found {got}")
        out.append(Segment(w, phones[i].start, phones[i + n - 1].end))
        i += n
    out.extend(phones[i:])
    return out
