"""Alignment files: GRID ``.align``, Praat TextGrid and HTK ``.lab``.

Every reader returns :class:`~vsynth.speech.segments.Segment` lists with times in seconds
and raises :class:`~vsynth.errors.SpeechError` naming the file and line of anything
malformed. Every writer is atomic.

- GRID ``.align``: ``start end token`` per line, integer units of 1/25000 s.
- HTK ``.lab``: ``start end label [score [aux...]]`` per line, integer units of 100 ns.
- Praat TextGrid: the long ("ooTextFile") and short text formats are read; the long format
  is written, with interval tiers ``words`` and ``phones``.
"""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from pathlib import Path

from vsynth.errors import SpeechError, missing_file
from vsynth.npzfile import atomic_write_bytes
from vsynth.speech.phones import normalise_phone
from vsynth.speech.segments import Segment, check_segments

__all__ = [
    "GRID_UNITS_PER_S",
    "HTK_UNITS_PER_S",
    "read_align",
    "write_align",
    "read_lab",
    "write_lab",
    "read_textgrid",
    "write_textgrid",
    "phones_from_textgrid",
]

GRID_UNITS_PER_S = 25000
HTK_UNITS_PER_S = 10_000_000


def _read_text(path: Path) -> str:
    if not path.is_file():
        raise missing_file(path, SpeechError)
    raw = path.read_bytes()
    for enc in ("utf-8-sig", "utf-16"):
        try:
            text = raw.decode(enc)
        except UnicodeDecodeError:
            continue
        if enc == "utf-16" and not raw.startswith((b"\xff\xfe", b"\xfe\xff")):
            break
        return text
    raise SpeechError(f"{path}: not a UTF-8 or UTF-16 text file")


def _read_timed(path: str | os.PathLike, units: int, kind: str,
                allow_extra: bool) -> list[Segment]:
    path = Path(path)
    text = _read_text(path)
    out: list[Segment] = []
    for lineno, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if not s:
            continue
        if kind == "HTK label" and s == "///":
            break  # alternative transcriptions follow; the first one is used
        parts = s.split()
        if len(parts) < 3 or (len(parts) > 3 and not allow_extra):
            raise SpeechError(f"{path}:{lineno}: expected 'start end label', got {line!r}")
        try:
            start, end = int(parts[0]), int(parts[1])
        except ValueError:
            raise SpeechError(f"{path}:{lineno}: start and end must be integers in {kind} "
                              f"units, got {parts[0]!r} {parts[1]!r}") from None
        if start < 0 or end < start:
            raise SpeechError(f"{path}:{lineno}: bad interval {start} .. {end}")
        seg = Segment(parts[2], start / units, end / units)
        if out and seg.start < out[-1].end - 1e-9:
            raise SpeechError(f"{path}:{lineno}: segment starts at {start}, before the "
                              f"previous one ends")
        out.append(seg)
    if not out:
        raise SpeechError(f"{path}: no segments")
    return out


def _write_timed(path: str | os.PathLike, segments: Sequence, units: int) -> None:
    try:
        segs = check_segments(segments, where=str(path))
    except ValueError as e:
        raise SpeechError(str(e)) from None
    lines = []
    for s in segs:
        if not s.label or any(c.isspace() for c in s.label):
            raise SpeechError(f"{path}: label {s.label!r} is empty or contains whitespace")
        lines.append(f"{round(s.start * units)} {round(s.end * units)} {s.label}\n")
    atomic_write_bytes(path, "".join(lines).encode())


def read_align(path: str | os.PathLike) -> list[Segment]:
    """Read a GRID ``.align`` file.

    Returns
    -------
    list of Segment
        Words, ``sil`` and ``sp`` with times in seconds (1000 units = one 40 ms frame).
    """
    return _read_timed(path, GRID_UNITS_PER_S, "GRID", allow_extra=False)


def write_align(path: str | os.PathLike, segments: Sequence) -> None:
    """Write segments ``(label, start_s, end_s)`` as a GRID ``.align`` file."""
    _write_timed(path, segments, GRID_UNITS_PER_S)


def read_lab(path: str | os.PathLike) -> list[Segment]:
    """Read an HTK label file (times in 100 ns units; extra score fields are ignored)."""
    return _read_timed(path, HTK_UNITS_PER_S, "HTK label", allow_extra=True)


def write_lab(path: str | os.PathLike, segments: Sequence) -> None:
    """Write segments ``(label, start_s, end_s)`` as an HTK label file."""
    _write_timed(path, segments, HTK_UNITS_PER_S)


# --- TextGrid ---------------------------------------------------------------------------

_TOKEN = re.compile(r'"((?:[^"]|"")*)"|(<[A-Za-z]+>)|([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)'
                    r'|(\[[^\]\n]*\])|(!.*)|([^\s"<]+)')


def _tokens(text: str, path: Path):
    """Yield ``(kind, value, line)`` for the strings, flags and numbers of a TextGrid."""
    line = 1
    pos = 0
    for m in _TOKEN.finditer(text):
        line += text.count("\n", pos, m.start())
        pos = m.start()
        if m.group(1) is not None:
            yield "str", m.group(1).replace('""', '"'), line
        elif m.group(2) is not None:
            yield "flag", m.group(2), line
        elif m.group(3) is not None:
            yield "num", float(m.group(3)), line
        # group 4: "[1]" indices, group 5: "!" comments, group 6: keys like "xmin", "=",
        # "intervals:", which the short format omits; all skipped.


class _Reader:
    def __init__(self, text: str, path: Path):
        self.toks = list(_tokens(text, path))
        self.i = 0
        self.path = path

    def _line(self) -> int:
        if self.i < len(self.toks):
            return self.toks[self.i][2]
        return self.toks[-1][2] if self.toks else 1

    def next(self, kind: str, what: str):
        if self.i >= len(self.toks):
            raise SpeechError(f"{self.path}:{self._line()}: file ends where {what} was "
                              "expected")
        k, v, line = self.toks[self.i]
        if k != kind:
            raise SpeechError(f"{self.path}:{line}: expected {what}, found {v!r}")
        self.i += 1
        return v

    def peek(self):
        return self.toks[self.i] if self.i < len(self.toks) else (None, None, self._line())


def read_textgrid(path: str | os.PathLike) -> dict[str, list[Segment]]:
    """Read a Praat TextGrid (long or short text format).

    Returns
    -------
    dict of str to list of Segment
        Interval tiers by name, in file order. Empty intervals keep the label ``""``.
        Point tiers (TextTier) are returned as zero-length segments.

    Raises
    ------
    SpeechError
        Naming the file and line if the file is not a TextGrid or is malformed.
    """
    path = Path(path)
    r = _Reader(_read_text(path), path)
    if r.next("str", '"ooTextFile"') != "ooTextFile":
        raise SpeechError(f"{path}:1: not a Praat text file (no 'ooTextFile' header)")
    if r.next("str", '"TextGrid"') != "TextGrid":
        raise SpeechError(f"{path}:2: object class is not TextGrid")
    r.next("num", "xmin")
    r.next("num", "xmax")
    k, v, line = r.peek()
    if k == "flag":
        r.i += 1
        if v != "<exists>":
            return {}
    n_tiers = r.next("num", "the number of tiers")
    if n_tiers != int(n_tiers) or n_tiers < 0:
        raise SpeechError(f"{path}:{line}: bad tier count {n_tiers}")
    tiers: dict[str, list[Segment]] = {}
    for _ in range(int(n_tiers)):
        _, _, tier_line = r.peek()
        cls = r.next("str", "a tier class")
        name = r.next("str", "a tier name")
        r.next("num", "tier xmin")
        r.next("num", "tier xmax")
        _, _, nline = r.peek()
        n = r.next("num", "the number of intervals")
        if n != int(n) or n < 0:
            raise SpeechError(f"{path}:{nline}: bad interval count {n}")
        segs: list[Segment] = []
        for _ in range(int(n)):
            _, _, sline = r.peek()
            if cls == "IntervalTier":
                a = r.next("num", "interval xmin")
                b = r.next("num", "interval xmax")
                t = r.next("str", "interval text")
                if b < a - 1e-9:
                    raise SpeechError(f"{path}:{sline}: interval ends ({b}) before it "
                                      f"starts ({a})")
                if segs and a < segs[-1].end - 1e-6:
                    raise SpeechError(f"{path}:{sline}: interval starts at {a}, before the "
                                      f"previous one ends ({segs[-1].end})")
                segs.append(Segment(t, a, b))
            elif cls == "TextTier":
                a = r.next("num", "point time")
                t = r.next("str", "point mark")
                segs.append(Segment(t, a, a))
            else:
                raise SpeechError(f"{path}:{tier_line}: unknown tier class {cls!r}")
        if name in tiers:
            raise SpeechError(f"{path}:{tier_line}: duplicate tier name {name!r}")
        tiers[name] = segs
    return tiers


def _fill(segs: list[Segment], xmin: float, xmax: float) -> list[Segment]:
    out: list[Segment] = []
    t = xmin
    for s in segs:
        if s.start > t + 1e-9:
            out.append(Segment("", t, s.start))
        out.append(Segment(s.label, max(s.start, t), s.end))
        t = s.end
    if xmax > t + 1e-9:
        out.append(Segment("", t, xmax))
    return out


def _q(s: str) -> str:
    return '"' + s.replace('"', '""') + '"'


def write_textgrid(path: str | os.PathLike, words: Sequence, phones: Sequence,
                   xmin: float | None = None, xmax: float | None = None,
                   tiers: dict[str, Sequence] | None = None) -> None:
    """Write a Praat TextGrid (long text format) with interval tiers ``words``, ``phones``.

    Parameters
    ----------
    path : path-like
    words, phones : list of (label, start_s, end_s)
        Sorted, non-overlapping; gaps become empty intervals.
    xmin, xmax : float, optional
        The time domain; by default the span of the segments.
    tiers : dict, optional
        Further interval tiers, by name, written after the two.

    Raises
    ------
    SpeechError
        If segments are out of order or overlap.
    """
    all_tiers = {"words": words, "phones": phones, **(tiers or {})}
    try:
        checked = {n: check_segments(s, where=f"{path}: tier {n!r}") for n, s in
                   all_tiers.items()}
    except ValueError as e:
        raise SpeechError(str(e)) from None
    starts = [s[0].start for s in checked.values() if s]
    ends = [s[-1].end for s in checked.values() if s]
    lo = min(starts, default=0.0) if xmin is None else float(xmin)
    hi = max(ends, default=0.0) if xmax is None else float(xmax)
    if starts and min(starts) < lo - 1e-9 or ends and max(ends) > hi + 1e-9:
        raise SpeechError(f"{path}: segments fall outside xmin..xmax ({lo} .. {hi})")
    lines = ['File type = "ooTextFile"', 'Object class = "TextGrid"', "",
             f"xmin = {lo!r}", f"xmax = {hi!r}", "tiers? <exists>",
             f"size = {len(checked)}", "item []:"]
    for i, (name, segs) in enumerate(checked.items(), 1):
        filled = _fill(segs, lo, hi)
        lines += [f"    item [{i}]:", '        class = "IntervalTier"',
                  f"        name = {_q(name)}", f"        xmin = {lo!r}",
                  f"        xmax = {hi!r}", f"        intervals: size = {len(filled)}"]
        for j, s in enumerate(filled, 1):
            lines += [f"        intervals [{j}]:", f"            xmin = {s.start!r}",
                      f"            xmax = {s.end!r}", f"            text = {_q(s.label)}"]
    atomic_write_bytes(path, ("\n".join(lines) + "\n").encode())


def phones_from_textgrid(path: str | os.PathLike, tier: str | None = None) -> list[Segment]:
    """Read the phone tier of a TextGrid as timed phones of :data:`~vsynth.speech.PHONES`.

    The tier is ``tier`` if given, else the first named ``phones``, ``phone``, ``phoneme``
    or ``phonemes`` (any case). Empty intervals become ``"sil"``, stress is removed.

    Raises
    ------
    SpeechError
        If there is no such tier or a label is not a phone.
    """
    tiers = read_textgrid(path)
    if tier is None:
        names = {n.lower(): n for n in tiers}
        for cand in ("phones", "phone", "phonemes", "phoneme"):
            if cand in names:
                tier = names[cand]
                break
        else:
            raise SpeechError(f"{path}: no phone tier (tiers: {list(tiers)})")
    if tier not in tiers:
        raise SpeechError(f"{path}: no tier named {tier!r} (tiers: {list(tiers)})")
    out = []
    for s in tiers[tier]:
        try:
            out.append(Segment(normalise_phone(s.label), s.start, s.end))
        except ValueError:
            raise SpeechError(f"{path}: tier {tier!r}: {s.label!r} at {s.start:.3f} s is "
                              "not a phone") from None
    return out
