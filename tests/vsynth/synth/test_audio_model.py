"""The audio-driven mode: acoustic features, the audio window, a model that hears,
deterministic training, its file (round trip and corruption)."""

import numpy as np
import pytest

from tests.vsynth.synth_fixtures import PHONE_SEQS, sentence, sentence_audio
from vsynth.codebook import build_codebook, load_codebook
from vsynth.errors import CodebookError, SpeechError, VsynthError
from vsynth.npzfile import load_npz, save_npz
from vsynth.speech.acoustic import HOP_S, AcousticSpec, acoustic_frames, acoustic_times
from vsynth.synth import Synthesiser
from vsynth.synth.audio_features import AudioSpec, audio_features, n_audio_features
from vsynth.synth.learned import LearnedConfig, train_learned

SPEC = AudioSpec(window_ms=100, step_ms=20, n_mels=20)
AUDIO_RIDGE = LearnedConfig(kind="ridge", ridge=1e-3, phones=False, audio=SPEC)
AUDIO_MLP = LearnedConfig(kind="mlp", hidden=(16,), epochs=3, dropout=0.1, phones=False,
                          audio=SPEC)
BOTH = LearnedConfig(kind="ridge", ridge=1e-3, audio=SPEC)


@pytest.fixture(scope="module")
def heard(model):
    """(speech, phones, acoustic) of the fixture sentences, three takes of each."""
    out = []
    for i, labels in enumerate(PHONE_SEQS * 3):
        params, phones = sentence(model, labels, seed=i)
        A = acoustic_frames(sentence_audio(phones, seed=i), spec=SPEC.acoustic)
        out.append((params, phones, A))
    return out


def _train(model, heard, cfg, which=slice(None)):
    return train_learned([(p[:, 6:], ph, A) for p, ph, A in heard[which]], cfg, 25.0,
                         model.n_shape)


def test_acoustic_frames_rate_level_voicing_and_pitch():
    rate = 16000
    t = np.arange(rate) / rate
    tone = sum(np.sin(2 * np.pi * 150 * k * t) / k for k in range(1, 8)).astype(np.float32)
    noise = np.random.default_rng(0).standard_normal(rate).astype(np.float32) * 0.1
    A = acoustic_frames(0.3 * tone)
    assert A.shape == (100, AcousticSpec().n_columns) and A.dtype == np.float32
    np.testing.assert_allclose(acoustic_times(3), [0.0125, 0.0225, 0.0325])
    mid = slice(10, 90)
    assert np.median(A[mid, -2]) > 0.8  # voiced
    assert np.median(A[mid, -1] / A[mid, -2]) == pytest.approx(np.log(150 / 120), abs=0.05)
    assert np.median(acoustic_frames(noise)[mid, -2]) < 0.5  # unvoiced
    # level does not count: a quieter recording of the same sound, the same features
    hiss = tone + 0.05 * noise  # every band has some energy, far above the log floor
    np.testing.assert_allclose(acoustic_frames(0.03 * hiss)[mid], acoustic_frames(0.3 * hiss)[mid],
                               atol=1e-3)
    with pytest.raises(SpeechError):
        acoustic_frames(tone, 8000)
    with pytest.raises(SpeechError):
        acoustic_frames(np.zeros((0,), np.float32))


def test_the_hann_window_is_scipys():
    """The features' window is computed in numpy (``vsynth say`` imports this module and
    not scipy.signal) and is bit for bit the one scipy gives."""
    from scipy.signal import get_window

    from vsynth.speech.acoustic import _hann

    for n in (*range(1, 70), 400, 512, 640, 1001):
        assert np.array_equal(_hann(n), get_window("hann", n, fftbins=True)), n


def test_audio_window_taps_around_each_frame():
    A = np.zeros((300, SPEC.acoustic.n_columns), np.float32)
    A[:, 0] = np.arange(300)  # column 0 counts acoustic frames
    X = audio_features(A, 75, 25.0, SPEC)
    assert X.shape == (75, n_audio_features(SPEC)) == (75, SPEC.taps * 23)
    cols = SPEC.acoustic.n_columns
    centre = X[:, (SPEC.taps // 2) * cols]
    expect = np.rint(((np.arange(75) + 0.5) / 25 - acoustic_times(1)[0]) / HOP_S)
    np.testing.assert_allclose(centre, expect + 0.5, atol=0.51)  # a 20 ms tap averages two
    first, last = X[:, 0], X[:, (SPEC.taps - 1) * cols]
    np.testing.assert_allclose((last - first)[10:-10], 2 * SPEC.window_ms / 10)
    with pytest.raises(ValueError):
        AudioSpec(window_ms=100, step_ms=15)
    with pytest.raises(SpeechError):
        audio_features(A[:, :5], 75, 25.0, SPEC)


def test_audio_model_trains_deterministically(model, heard):
    for cfg in (AUDIO_RIDGE, AUDIO_MLP, BOTH):
        a, b = _train(model, heard, cfg), _train(model, heard, cfg)
        ha, aa = a.to_record()
        hb, ab = b.to_record()
        assert ha == hb and aa.keys() == ab.keys()
        for k in aa:
            np.testing.assert_array_equal(aa[k], ab[k], err_msg=k)
    with pytest.raises(ValueError):
        LearnedConfig(phones=False)  # hears nothing and reads nothing


def test_audio_alone_predicts_the_mouth_of_unseen_takes(model, heard):
    n = len(PHONE_SEQS)
    lm = _train(model, heard, AUDIO_RIDGE, slice(0, 2 * n))  # two takes of each train
    r = []
    for params, _, A in heard[2 * n:]:
        dev = lm.predict(None, len(params), A)
        real = params[:, 6:] - params[:, 6:].mean(0)
        r.append(np.corrcoef(real[:, 0], dev[:, 0])[0, 1])
    assert np.mean(r) > 0.6
    with pytest.raises(ValueError, match="acoustic"):
        lm.predict(None, 10)


def _with_audio(model, codebook, models, n=None):
    cb = build_codebook(model, [(codebook.names[s], codebook.params[
        codebook.offsets[s]:codebook.offsets[s + 1]], codebook.sentence_phones(s))
        for s in range(n or codebook.n_sentences)])
    for name, lm in models.items():
        h, a = lm.to_record()
        cb.audio[name] = {"header": h, "arrays": a}
    return cb


def test_audio_models_round_trip_the_codebook_file(model, codebook, heard, tmp_path):
    alone, both = _train(model, heard, AUDIO_RIDGE), _train(model, heard, BOTH)
    _with_audio(model, codebook, {"audio": alone, "audio_phones": both}).save(tmp_path / "c.npz")
    back = load_codebook(tmp_path / "c.npz", model.model_id)
    assert sorted(back.audio) == ["audio", "audio_phones"]
    assert back.info()["audio_models"]["audio"]["config"]["phones"] is False
    params, phones, A = heard[0]
    syn = Synthesiser(model, back)
    np.testing.assert_allclose(syn.audio_model(False).predict(None, len(params), A),
                               alone.predict(None, len(params), A), atol=1e-5)
    traj = syn.audio_trajectory(A, len(params))
    assert traj.shape == (len(params), model.n_params)
    with_phones = syn.audio_trajectory(A, len(params), phones)  # the model that reads them
    assert not np.allclose(with_phones, traj)
    with pytest.raises(VsynthError, match="phones"):
        syn.audio_trajectory(A, len(params), model=syn.audio_model(True))


def _rewrite(src, dst, change):
    header, arrays = load_npz(src, "vsynth.codebook", (1,))
    change(header, arrays)
    save_npz(dst, header, arrays)


@pytest.mark.parametrize("what", ["truncated", "nan", "missing", "shape", "version", "name"])
def test_corrupt_audio_model_is_refused(model, codebook, heard, tmp_path, what):
    good = tmp_path / "good.npz"
    _with_audio(model, codebook, {"audio": _train(model, heard, AUDIO_RIDGE)}, 3).save(good)
    bad = tmp_path / "bad.npz"
    if what == "truncated":
        bad.write_bytes(good.read_bytes()[:-300])
    elif what == "nan":
        _rewrite(good, bad, lambda h, a: a["audio__m0_W0"].__setitem__((0, 0), np.nan))
    elif what == "missing":
        _rewrite(good, bad, lambda h, a: a.pop("audio__basis"))
    elif what == "shape":
        _rewrite(good, bad, lambda h, a: a.__setitem__("audio__x_mean", a["audio__x_mean"][:5]))
    elif what == "version":
        _rewrite(good, bad, lambda h, a: h["audio_models"]["audio"].__setitem__("version", 99))
    else:
        _rewrite(good, bad, lambda h, a: h["audio_models"].__setitem__(
            "audio_fancy", h["audio_models"]["audio"]))
    params, _, A = heard[0]
    with pytest.raises(CodebookError):
        cb = load_codebook(bad, model.model_id)
        Synthesiser(model, cb).audio_trajectory(A, len(params))
