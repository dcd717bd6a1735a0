"""Where ``say``'s timing comes from: a voice, a recording, a phones file, or durations."""

from __future__ import annotations

import pytest

from vsynth.errors import UsageError
from vsynth.pipelines.say import EDGE_SILENCE, Utterance, timed_phones_for
from vsynth.speech import text_to_phones, write_textgrid


def test_the_voice_times_the_phones_and_brings_the_audio():
    for voice, name in [(None, "piper:en_US-joe-medium"), ("espeak-ng", "espeak-ng:en-us")]:
        t = timed_phones_for(Utterance("bin blue at f two now", voice=voice))
        assert t.phones[0][0] == "sil" and t.phones[0][2] >= EDGE_SILENCE - 0.05
        assert t.audio is not None and abs(len(t.audio) / t.sample_rate - t.phones[-1][2]) < 0.1
        assert t.provenance() == {"voice": name, "timing_source": "voice"}


def test_durations_phones_file_and_no_audio(tmp_path):
    phones, audio, _, voice, source = timed_phones_for(Utterance("bin blue at f two now",
                                                                 no_audio=True))
    assert audio is None and phones == [tuple(p) for p in text_to_phones("bin blue at f two now")]
    assert (voice, source) == (None, "durations")
    write_textgrid(tmp_path / "p.TextGrid", [("bin blue", 0.0, phones[-1][2])], phones)
    again = timed_phones_for(Utterance(phones=tmp_path / "p.TextGrid"))
    assert again.audio is None and [p for p, _, _ in again.phones] == [p for p, _, _ in phones]
    assert again.provenance() == {"voice": None, "timing_source": "phones"}
    # the duration model reads the text as the voices do
    doctor = timed_phones_for(Utterance("Dr. Lee", no_audio=True)).phones
    assert [p for p, _, _ in doctor][1:5] == ["D", "AA", "K", "T"]


@pytest.mark.parametrize("u, why", [
    (Utterance("  "), "nothing to say"),
    (Utterance(), "nothing to say"),
    (Utterance("hello", audio="x.wav", voice="espeak-ng:en-us"), "bring their own timing"),
    (Utterance(phones="x.TextGrid", no_audio=True), "bring their own timing"),
])
def test_what_cannot_be_said_is_a_usage_error(u, why):
    with pytest.raises(UsageError, match=why):
        timed_phones_for(u)


def test_the_voice_can_speak_in_the_background_and_its_errors_come_back(tmp_path):
    from vsynth.pipelines.speech import speak_in_background

    speaking = speak_in_background("espeak-ng", "bin blue at f two now")
    missing = speak_in_background(tmp_path / "none.onnx", "hello")
    t = timed_phones_for(Utterance("bin blue at f two now"), speaking.result())
    assert t.voice == "espeak-ng:en-us" and t.phones[0][0] == "sil"
    with pytest.raises(FileNotFoundError):
        missing.result()
