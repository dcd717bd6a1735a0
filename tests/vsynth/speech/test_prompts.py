"""The shipped enrolment prompts: readable, pronounceable, covering every phone early."""

from __future__ import annotations

import pytest

from vsynth.errors import SpeechError
from vsynth.speech.phones import PHONES, SILENCES
from vsynth.speech.prompts import coverage, load_prompts, sentence_phones


def test_shipped_prompts_cover_every_phone_in_several_contexts():
    prompts = load_prompts()
    assert len(prompts) == 320 and len({n for n, _ in prompts}) == 320
    words = [w for _, w in prompts]
    full, first50 = coverage(words), coverage(words[:50])
    speech = {p for p in PHONES if p not in SILENCES}
    assert full["missing"] == [] and set(full["contexts"]) == speech
    assert full["min_contexts"] >= 2 and min(full["phones"].values()) >= 40
    # chosen greedily: 50 sentences already say every phone, each 10 times or more
    assert first50["missing"] == [] and min(first50["phones"].values()) >= 10
    assert first50["diphones"] > 0.6 * full["diphones"]


def test_sentence_phones_are_between_silences():
    assert sentence_phones("push ring") == ["sil", "P", "UH", "SH", "R", "IH", "NG", "sil"]


@pytest.mark.parametrize("text, why", [("e001 no tab here", "NAME<TAB>words"),
                                       ("a\tbin blue\na\tlay red", "repeated"),
                                       ("a\tbin %%%", "%%%"), ("# only\n", "no prompts")])
def test_bad_prompt_lists_are_refused_with_their_line(tmp_path, text, why):
    p = tmp_path / "prompts.txt"
    p.write_text(text)
    with pytest.raises(SpeechError, match=why):
        load_prompts(p)
