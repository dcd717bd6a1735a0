"""A neural voice's phoneme durations -> contiguous ARPAbet phones."""

import pytest

from vsynth.speech import PHONES
from vsynth.speech.ipa import IPA_ARPABET, IPA_PAIRS, id_durations, phones_from_durations

SR = 1000  # one sample a millisecond: the boundaries below are in samples


def test_every_mapping_is_a_phone():
    assert set(IPA_ARPABET.values()) | set(IPA_PAIRS.values()) <= set(PHONES)


def test_ids_pair_with_samples_and_a_mismatch_is_no_timing():
    id_map = {"_": [0], "^": [1], "$": [2], "h": [20], "i": [21]}
    ids = [1, 0, 20, 0, 21, 0, 2]
    samples = [5, 1, 10, 2, 30, 3, 7]
    assert id_durations(["h", "i"], ids, samples, id_map) == [
        ("^", 5, 1), ("h", 10, 2), ("i", 30, 3), ("$", 7, 0)]
    assert id_durations(["h", "i", "i"], ids, samples, id_map) is None  # one id short
    assert id_durations(["i", "h"], ids, samples, id_map) is None
    assert id_durations(["h", "i"], ids, samples[:-1], id_map) is None
    # a symbol the voice has no id for is left out by the voice, and here
    assert id_durations(["h", "¤", "i"], ids, samples, id_map) is not None


def _labels(phones):
    return [(p.label, round(p.start * SR), round(p.end * SR)) for p in phones]


def test_padding_starts_the_next_phone_and_pairs_join():
    # ^ (10 + pad 4) t (20 + 6) ʃ (30 + 2) ˈ (8 + 2) a (40 + 4) ɪ (30 + 6) $ (10)
    tokens = [("^", 10, 4), ("t", 20, 6), ("ʃ", 30, 2), ("ˈ", 8, 2), ("a", 40, 4),
              ("ɪ", 30, 6), ("$", 10, 0)]
    ph = phones_from_durations(tokens, SR)
    # t from ^'s padding (10) to its own end (34), ʃ from there with t's padding (to 70):
    # CH; AY from the stress mark (70) to the end of ɪ (156); $ from ɪ's padding on.
    assert _labels(ph) == [("sil", 0, 10), ("CH", 10, 70), ("AY", 70, 156),
                           ("sil", 156, 172)]
    assert ph[-1].end == pytest.approx(sum(a + b for _, a, b in tokens) / SR)
    shifted = phones_from_durations(tokens, SR, t0=1.0)
    assert [p.start - 1.0 for p in shifted] == pytest.approx([p.start for p in ph])


def test_spaces_are_shared_and_pauses_take_their_spaces():
    tokens = [("^", 10, 0), ("n", 20, 0), ("o", 30, 0), ("ʊ", 10, 0), ("ː", 10, 0),
              (" ", 20, 0), ("m", 20, 0), ("i", 20, 0), (",", 10, 0), (" ", 60, 0),
              ("ð", 20, 0), ("ə", 20, 0), ("n", 20, 0), ("̩", 10, 0), ("$", 10, 0)]
    ph = phones_from_durations(tokens, SR)
    assert _labels(ph) == [
        ("sil", 0, 10), ("N", 10, 30), ("OW", 30, 90),  # o ʊ ː, and half the space
        ("M", 90, 120), ("IY", 120, 140),  # the space between words (80-100): half each
        ("sp", 140, 150), ("sp", 150, 210),  # the comma and the space after it
        ("DH", 210, 230), ("AH", 230, 250), ("N", 250, 280), ("sil", 280, 290)]
    assert all(a.end == b.start for a, b in zip(ph, ph[1:], strict=False))


def test_an_unknown_letter_is_read_as_a_vowel(caplog):
    ph = phones_from_durations([("^", 5, 0), ("ʘ", 10, 0), ("$", 5, 0)], SR)
    assert [p.label for p in ph] == ["sil", "AH", "sil"] and "ʘ" in caplog.text
