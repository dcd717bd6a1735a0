"""GRID .align, HTK .lab and Praat TextGrid: round trips and malformed input."""

from __future__ import annotations

from itertools import pairwise

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vsynth.errors import SpeechError
from vsynth.speech import (
    Segment,
    phones_from_textgrid,
    read_align,
    read_lab,
    read_textgrid,
    write_align,
    write_lab,
    write_textgrid,
)

labels = st.text(alphabet=st.characters(whitelist_categories=("Ll", "Lu", "Nd"),
                                        max_codepoint=0x24F), min_size=1, max_size=8)


@st.composite
def segments(draw, unit: float, min_size: int = 1):
    n = draw(st.integers(min_size, 12))
    t = draw(st.integers(0, 1000))
    out = []
    for _ in range(n):
        t0 = t + draw(st.integers(0, 3))  # gaps allowed
        t = t0 + draw(st.integers(0, 500))
        out.append(Segment(draw(labels), t0 * unit, t * unit))
    return out


@settings(max_examples=40, deadline=None)
@given(segs=segments(1 / 25000))
def test_align_round_trip(tmp_path_factory, segs):
    p = tmp_path_factory.mktemp("a") / "x.align"
    write_align(p, segs)
    back = read_align(p)
    assert [s.label for s in back] == [s.label for s in segs]
    assert all(abs(a.start - b.start) < 1e-9 and abs(a.end - b.end) < 1e-9
               for a, b in zip(back, segs, strict=True))


@settings(max_examples=40, deadline=None)
@given(segs=segments(1e-7))
def test_lab_round_trip(tmp_path_factory, segs):
    p = tmp_path_factory.mktemp("l") / "x.lab"
    write_lab(p, segs)
    back = read_lab(p)
    assert [(s.label, round(s.start * 1e7), round(s.end * 1e7)) for s in back] == \
        [(s.label, round(s.start * 1e7), round(s.end * 1e7)) for s in segs]


tg_labels = st.text(alphabet=st.characters(blacklist_categories=("Cs", "Cc")), max_size=10)


@settings(max_examples=40, deadline=None)
@given(words=segments(0.01), phones=segments(0.001), extra=tg_labels)
def test_textgrid_round_trip(tmp_path_factory, words, phones, extra):
    words = [w._replace(label=w.label + extra) for w in words]  # quotes, spaces, unicode
    p = tmp_path_factory.mktemp("t") / "x.TextGrid"
    lo = min(words[0].start, phones[0].start)
    hi = max(words[-1].end, phones[-1].end) + 0.5
    write_textgrid(p, words, phones, xmin=lo, xmax=hi)
    tiers = read_textgrid(p)
    assert list(tiers) == ["words", "phones"]
    for name, segs in (("words", words), ("phones", phones)):
        want = [s for s in segs if s.label]
        nonempty = [s for s in tiers[name] if s.label]
        assert [s.label for s in nonempty] == [s.label for s in want]
        for a, b in zip(nonempty, want, strict=True):
            assert a.start == pytest.approx(b.start, abs=1e-12)
            assert a.end == pytest.approx(b.end, abs=1e-12)
        # the tier covers xmin..xmax without gaps
        assert tiers[name][0].start == pytest.approx(lo)
        assert tiers[name][-1].end == pytest.approx(hi)
        assert all(x.end == pytest.approx(y.start)
                   for x, y in pairwise(tiers[name]))


SHORT = '''File type = "ooTextFile"
Object class = "TextGrid"

0
2.5
<exists>
2
"IntervalTier"
"phones"
0
2.5
3
0
0.5
""
0.5
1.25
"AH1"
1.25
2.5
"sil"
"TextTier"
"events"
0
2.5
1
1.0
"click ""x"""
'''


def test_textgrid_short_format(tmp_path):
    p = tmp_path / "s.TextGrid"
    p.write_text(SHORT)
    t = read_textgrid(p)
    assert t["phones"] == [Segment("", 0, 0.5), Segment("AH1", 0.5, 1.25),
                           Segment("sil", 1.25, 2.5)]
    assert t["events"] == [Segment('click "x"', 1.0, 1.0)]
    assert phones_from_textgrid(p) == [Segment("sil", 0, 0.5), Segment("AH", 0.5, 1.25),
                                       Segment("sil", 1.25, 2.5)]


def test_textgrid_utf16(tmp_path):
    p = tmp_path / "u.TextGrid"
    p.write_bytes(SHORT.encode("utf-16"))
    assert len(read_textgrid(p)["phones"]) == 3


@pytest.mark.parametrize("text,line,what", [
    ("0 100 sil\n100 abc bin\n", 2, "integers"),
    ("0 100 sil\n100 200\n", 2, "expected"),
    ("0 100 sil\n50 200 bin\n", 2, "before the previous"),
    ("0 100 sil\n300 200 bin\n", 2, "bad interval"),
    ("0 100 sil extra\n", 1, "expected"),
])
def test_align_malformed(tmp_path, text, line, what):
    p = tmp_path / "bad.align"
    p.write_text(text)
    with pytest.raises(SpeechError, match=rf"bad\.align:{line}: .*{what}"):
        read_align(p)


def test_align_empty_and_missing(tmp_path):
    p = tmp_path / "e.align"
    p.write_text("\n\n")
    with pytest.raises(SpeechError, match="no segments"):
        read_align(p)
    with pytest.raises(SpeechError, match="no such file"):
        read_align(tmp_path / "none.align")
    p.write_bytes(b"\xff\xfe\xfa\x00\xd8")
    with pytest.raises(SpeechError):
        read_align(p)


def test_lab_scores_and_alternatives(tmp_path):
    p = tmp_path / "x.lab"
    p.write_text("0 2000000 sil -12.5\n2000000 3500000 b -3.0 bin\n///\n0 1 zz\n")
    assert read_lab(p) == [Segment("sil", 0.0, 0.2), Segment("b", 0.2, 0.35)]
    p.write_text("0 2000000 sil\n2000000 1.5e6 b\n")
    with pytest.raises(SpeechError, match=r"x\.lab:2:"):
        read_lab(p)


@pytest.mark.parametrize("mutate,line", [
    (lambda s: s.replace('"ooTextFile"', '"ooBinaryFile"'), 1),
    (lambda s: s.replace("xmin = 0.5\n            xmax = 1.25", "xmin = 0.5\n            "
                         "xmax = 0.25"), None),
    (lambda s: s.replace('text = "AH"', "text = AH"), None),
    (lambda s: s[: s.index("intervals [3]")], None),
    (lambda s: s.replace('class = "IntervalTier"', 'class = "WeirdTier"', 1), None),
])
def test_textgrid_malformed(tmp_path, mutate, line):
    good = tmp_path / "good.TextGrid"
    write_textgrid(good, [("bin", 0.5, 1.25)], [("sil", 0, 0.5), ("AH", 0.5, 1.25)],
                   xmin=0, xmax=2)
    text = good.read_text()
    assert read_textgrid(good)["phones"][1] == Segment("AH", 0.5, 1.25)
    bad = tmp_path / "bad.TextGrid"
    bad.write_text(mutate(text))
    with pytest.raises(SpeechError, match=r"bad\.TextGrid:\d+"):
        read_textgrid(bad)


def test_writers_refuse_bad_segments(tmp_path):
    with pytest.raises(SpeechError, match="before the previous"):
        write_textgrid(tmp_path / "x.TextGrid", [("a", 0, 1), ("b", 0.5, 2)], [])
    with pytest.raises(SpeechError, match="whitespace"):
        write_align(tmp_path / "x.align", [("two words", 0, 1)])
    with pytest.raises(SpeechError, match="ends"):
        write_lab(tmp_path / "x.lab", [("a", 1, 0.5)])
    assert not (tmp_path / "x.lab").exists()


def test_phones_from_textgrid_errors(tmp_path):
    p = tmp_path / "w.TextGrid"
    write_textgrid(p, [("bin", 0, 1)], [("QQ", 0, 1)])
    with pytest.raises(SpeechError, match="'QQ'.*not a phone"):
        phones_from_textgrid(p)
    with pytest.raises(SpeechError, match="no tier named"):
        phones_from_textgrid(p, tier="nope")
