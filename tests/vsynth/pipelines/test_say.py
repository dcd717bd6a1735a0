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


def _wav(path, audio, rate=16000):
    import wave

    import numpy as np
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(rate)
        w.writeframes((np.clip(audio, -1, 1) * 32767).astype("<i2").tobytes())


def test_say_audio_without_text_is_as_long_as_the_audio(tmp_path, model, codebook):
    import av
    import numpy as np

    from tests.vsynth.synth_fixtures import PHONE_SEQS, sentence, sentence_audio
    from vsynth.pipelines.say import Talker
    from vsynth.speech.acoustic import acoustic_frames
    from vsynth.synth.audio_features import AudioSpec
    from vsynth.synth.learned import LearnedConfig, train_learned
    from vsynth.video import read_frames

    cfg = LearnedConfig(kind="ridge", ridge=1e-3, phones=False,
                        audio=AudioSpec(window_ms=100, n_mels=20))
    data = []
    for i, labels in enumerate(PHONE_SEQS * 2):
        params, phones = sentence(model, labels, seed=i)
        data.append((params[:, 6:], phones,
                     acoustic_frames(sentence_audio(phones, seed=i), spec=cfg.audio.acoustic)))
    h, a = train_learned(data, cfg, 25.0, model.n_shape).to_record()
    codebook.audio = {"audio": {"header": h, "arrays": a}}
    try:
        talker = Talker(model, codebook, still=True)
        assert talker.hears
        _, phones = sentence(model, PHONE_SEQS[3], seed=99)
        audio = sentence_audio(phones, seed=99)[: int(1.37 * 16000)]  # not a whole frame
        _wav(tmp_path / "in.wav", audio)
        out = tmp_path / "out.mp4"
        traj = talker.say(Utterance(audio=tmp_path / "in.wav"), out,
                          tmp_path / "t.npz")  # no text, no transcript beside it
        n = int(np.ceil(1.37 * 25))
        assert len(traj) == n and len(read_frames(out)) == n
        with av.open(str(out)) as c:
            assert sorted(s.type for s in c.streams) == ["audio", "video"]
            assert abs(float(c.duration) / 1e6 - 1.37) < 0.1
        # the mouth follows the sound: it moves where the recording speaks
        speech = traj[:, 6:]
        assert np.ptp(speech, 0).max() > 0.1 * np.sqrt(model.shape.pca.variances).max()
    finally:
        codebook.audio = {}
