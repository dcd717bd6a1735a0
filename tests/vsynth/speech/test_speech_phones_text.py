"""Phone set, viseme classes and text normalisation."""

from __future__ import annotations

import pytest

from vsynth.speech import (
    ARPABET,
    PHONES,
    VISEME_CLASSES,
    VISEMES,
    is_grid_sentence,
    normalise_phone,
    normalise_text,
    number_to_words,
)


def test_phone_set():
    assert len(ARPABET) == 39 and len(set(ARPABET)) == 39
    assert PHONES == ARPABET + ["sil", "sp"]
    assert set(VISEMES) == set(PHONES)
    members = [p for ps in VISEME_CLASSES.values() for p in ps]
    assert len(members) == len(set(members)) == len(PHONES)


@pytest.mark.parametrize("label,expect", [("AH0", "AH"), ("ey1", "EY"), ("SIL", "sil"),
                                          ("", "sil"), ("sp", "sp"), ("<sil>", "sil"),
                                          ("zh", "ZH")])
def test_normalise_phone(label, expect):
    assert normalise_phone(label) == expect


def test_normalise_phone_rejects_unknown():
    with pytest.raises(ValueError, match="XX"):
        normalise_phone("XX")


@pytest.mark.parametrize("n,words", [
    (0, "zero"), (7, "seven"), (13, "thirteen"), (40, "forty"), (42, "forty two"),
    (100, "one hundred"), (105, "one hundred and five"), (2026, "two thousand and twenty six"),
    (1_000_001, "one million and one"), (3_400_000, "three million four hundred thousand"),
])
def test_number_to_words(n, words):
    assert " ".join(number_to_words(n)) == words


def test_ordinals():
    assert number_to_words(1, ordinal=True) == ["first"]
    assert number_to_words(22, ordinal=True) == ["twenty", "second"]
    assert number_to_words(30, ordinal=True) == ["thirtieth"]
    assert number_to_words(12, ordinal=True) == ["twelfth"]


def test_grid_sentences():
    assert normalise_text("bin blue at f two now") == ["bin", "blue", "at", "f.", "two", "now"]
    # the letter "a" of a GRID sentence is a letter name, not the article
    assert normalise_text("place red at a 7 soon")[3] == "a."
    assert normalise_text("Bin blue at F2 now!") == ["bin", "blue", "at", "f.", "two", "now"]
    assert is_grid_sentence(["set", "white", "with", "z", "nine", "please"])
    assert not is_grid_sentence(["set", "white", "with", "w", "nine", "please"])


def test_free_text():
    assert normalise_text("I saw a cat.") == ["i", "saw", "a", "cat"]
    assert normalise_text("It's 3.5% of $20, isn't it?") == [
        "it's", "three", "point", "five", "percent", "of", "twenty", "dollars", "isn't", "it"]
    assert normalise_text("the 2nd of May") == ["the", "second", "of", "may"]
    assert normalise_text("vitamin B") == ["vitamin", "b."]
    assert normalise_text("1,200") == ["one", "thousand", "two", "hundred"]
    assert normalise_text("...!") == []


def test_years_and_ampersand():
    assert normalise_text("in 1984") == ["in", "nineteen", "eighty", "four"]
    assert normalise_text("1905 & 2021") == ["nineteen", "oh", "five", "and", "twenty",
                                             "twenty", "one"]
    assert normalise_text("1900") == ["nineteen", "hundred"]
    assert normalise_text("2005") == ["two", "thousand", "and", "five"]
    assert normalise_text("$1984") == ["one", "thousand", "nine", "hundred", "and",
                                       "eighty", "four", "dollars"]


def test_accents_fold_and_unpronounceable_words_are_listed(caplog):
    from vsynth.speech.text import fold_to_ascii

    assert fold_to_ascii("Dvořák’s ﬁancée, straße, Æsop") == "Dvorak's fiancee, strasse, AEsop"
    caplog.set_level("WARNING")
    assert normalise_text("héllo wörld") == ["hello", "world"]     # one word each, not "h llo"
    assert caplog.records == []
    assert normalise_text("Hello 世界, 🙂 again!") == ["hello", "again"]
    assert [r.getMessage() for r in caplog.records] == [
        "dropped 2 words that have no English letters or numbers: 世界 🙂"]
    caplog.clear()
    assert normalise_text("3½ C++") == ["three", "and", "a", "half", "c.", "plus", "plus"]
    assert normalise_text("“quoted” — and… ‘so’ on") == ["quoted", "and", "so", "on"]
    assert caplog.records == []


def test_accented_word_uses_the_dictionary():
    from vsynth.speech import Lexicon

    lex = Lexicon(g2p=False)     # so an unknown (split or mangled) word would raise
    assert lex.transcribe(normalise_text("café naïve")) == [["K", "AH", "F", "EY"],
                                                            ["N", "AY", "IY", "V"]]
