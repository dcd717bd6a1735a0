"""`vsynth say` on the bundled default speaker: the README's first command."""

import json
import os
import subprocess
import sys
from pathlib import Path

import av
import numpy as np
import pytest

from vsynth.cli import EXIT_DATA, EXIT_USAGE, main
from vsynth.codebook import load_codebook
from vsynth.model import load_model
from vsynth.npzfile import load_npz
from vsynth.paths import default_codebook_path, default_model_path
from vsynth.video import read_frames

REPO = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="module")
def speaker():
    model = load_model(default_model_path())
    return model, load_codebook(default_codebook_path(), model.model_id)


def test_say_renders_a_moving_mouth(tmp_path, speaker):
    model, cb = speaker
    out = tmp_path / "out.mp4"
    # "shoe" and "joy" hold SH, UW, JH, OY: phones GRID s1 never says.
    assert main(["say", "A quick shoe of joy, number 42!", "-o", str(out),
                 "--params", str(tmp_path / "t.npz")]) == 0
    with av.open(str(out)) as c:
        s = c.streams.video[0]
        assert s.codec_context.name == "h264" and s.average_rate == 25
    frames = read_frames(out)
    assert len(frames) > 40 and frames.shape[1:] == (288, 360, 3)
    with np.load(tmp_path / "t.npz", allow_pickle=False) as z:
        traj = z["params"]
    assert traj.shape == (len(frames), model.n_params)
    # The lips move: the mouth-opening distance (inner lips 62-66) varies over the sentence.
    gap = np.array([np.ptp(model.landmarks(p)[[62, 66], 1]) for p in traj])
    assert gap.max() - gap.min() > 2.0
    # and the mouth region of the video changes from frame to frame
    lm = model.landmarks(traj[0])[48:68]
    x0, y0 = lm.min(0).astype(int) - 3
    x1, y1 = lm.max(0).astype(int) + 3
    motion = np.abs(np.diff(frames[:, y0:y1, x0:x1].astype(float), axis=0)).mean()
    assert motion > 1.0


def test_say_modes_and_phones_file(tmp_path):
    from vsynth.speech import text_to_phones, write_textgrid

    phones = text_to_phones("bin blue at f two now")
    words = [("bin blue at f two now", phones[0][1], phones[-1][2])]
    write_textgrid(tmp_path / "p.TextGrid", words, phones)
    for mode in ("shape", "combined"):
        assert main(["say", "--phones", str(tmp_path / "p.TextGrid"), "--mode", mode,
                     "--params", str(tmp_path / f"{mode}.npz")]) == 0


def test_say_bad_input(tmp_path, speaker):
    assert main(["say", "   ", "-o", str(tmp_path / "x.mp4")]) == EXIT_USAGE
    assert main(["say", "hello"]) == EXIT_USAGE  # no output asked for
    assert not (tmp_path / "x.mp4").exists()
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"PK\x03\x04 not really")
    assert main(["say", "hello", "--codebook", str(bad), "-o", str(tmp_path / "y.mp4")]) \
        == EXIT_DATA
    assert main(["say", "hello", "--mode", "nope"]) == EXIT_USAGE


def test_say_lip_syncs_to_a_recording(tmp_path, grid_dir):
    clip = grid_dir / "video" / "sgac2p.mpg"
    if not clip.exists():
        clip = sorted((grid_dir / "video").glob("*.mpg"))[5]
    out = tmp_path / "sync.mp4"
    from vsynth.speech.batch import grid_transcript

    assert main(["say", "--audio", str(clip), "--text", " ".join(grid_transcript(clip.stem)),
                 "-o", str(out)]) == 0
    with av.open(str(out)) as c:
        kinds = sorted(s.type for s in c.streams)
        duration = float(c.duration) / 1e6
    assert kinds == ["audio", "video"]
    assert abs(duration - 3.0) < 0.3  # the whole recording is covered


def test_the_bundled_speaker_hears_a_recording_without_its_transcript(tmp_path, grid_dir,
                                                                      speaker, caplog):
    # the README's "the mouth follows the sound itself": the bundled codebook's audio model
    _, cb = speaker
    assert sorted(cb.audio) == ["audio", "audio_phones"]
    clip = sorted((grid_dir / "video").glob("*.mpg"))[5]
    params = tmp_path / "a.npz"
    with caplog.at_level("INFO", "vsynth.pipelines.say"):
        assert main(["say", "--audio", str(clip), "-o", str(tmp_path / "a.mp4"),
                     "--params", str(params)]) == 0
    assert "timing from sound" in caplog.text
    assert len(load_npz(params, "vsynth.trajectory", (1,))[1]["params"]) == 75


def _decode(path):
    """Video frames, mono audio and its sample rate, decoded from an MP4."""
    with av.open(str(path)) as c:
        a = c.streams.audio[0]
        audio = np.concatenate([f.to_ndarray().mean(0) for f in c.decode(a)])
        rate = a.rate
    frames = read_frames(path)
    return frames, audio, rate


def test_say_speaks_the_text_in_sync_with_its_phones(tmp_path, speaker):
    model, cb = speaker
    out, params = tmp_path / "v.mp4", tmp_path / "v.npz"
    assert main(["say", "Good morning. Lovely weather today!", "-o", str(out),
                 "--params", str(params)]) == 0
    frames, audio, rate = _decode(out)
    video_s, audio_s = len(frames) / cb.fps, len(audio) / rate
    assert abs(audio_s - video_s) <= 0.1
    phones = load_npz(params, "vsynth.trajectory", (1,))[0]["phones"]
    assert phones[-1][2] == pytest.approx(audio_s, abs=0.1)

    def rms(a, b):
        x = audio[int(a * rate):int(b * rate)]
        return float(np.sqrt(np.mean(x.astype(np.float64) ** 2)))

    vowels = [rms(s, e) for p, s, e in phones if p in ("AO", "AH", "EH", "EY", "UH", "AY")]
    pauses = [rms(s + 0.03, e - 0.03) for p, s, e in phones if p in ("sil", "sp")
              and e - s > 0.1]
    assert len(vowels) >= 4 and len(pauses) >= 3  # lead, full stop, tail
    assert min(vowels) > 10 * max(pauses)


def test_say_still_is_the_old_still_head(tmp_path, speaker):
    from vsynth.speech import text_to_phones
    from vsynth.synth import Synthesiser

    model, cb = speaker
    text = "bin blue at f two now"
    assert main(["say", text, "--still", "--no-audio", "-o", str(tmp_path / "s.mp4"),
                 "--params", str(tmp_path / "s.npz")]) == 0
    _, arrays = load_npz(tmp_path / "s.npz", "vsynth.trajectory", (1,))
    old = Synthesiser(model, cb).trajectory([tuple(p) for p in text_to_phones(text)],
                                            rest=cb.background_params)
    assert np.array_equal(arrays["params"], old.astype(np.float32))
    with av.open(str(tmp_path / "s.mp4")) as c:
        assert [s.type for s in c.streams] == ["video"]
    still = read_frames(tmp_path / "s.mp4").astype(float)
    # Hair above the face: the same in every frame of the still head, moving in the living one.
    pts = model.landmarks(cb.background_params)
    hair = np.s_[:, int(pts[19, 1]) - 45:int(pts[19, 1]) - 15, int(pts[17, 0]):int(pts[26, 0])]
    still_change = np.abs(np.diff(still[hair], axis=0)).mean()
    assert still_change < 0.3
    assert main(["say", text, "--no-audio", "-o", str(tmp_path / "m.mp4")]) == 0
    moving = read_frames(tmp_path / "m.mp4").astype(float)
    assert np.abs(np.diff(moving[hair], axis=0)).mean() > max(0.5, 3 * still_change)


def test_say_voice_errors(tmp_path, monkeypatch, caplog):
    from vsynth.cli import EXIT_NOINPUT
    from vsynth.speech.espeak import _ESpeakLibrary

    out = str(tmp_path / "x.mp4")
    assert main(["say", "hello", "--voice", str(tmp_path / "none.onnx"), "-o", out]) \
        == EXIT_NOINPUT
    (tmp_path / "junk.voice").write_bytes(b"junk")
    assert main(["say", "hello", "--voice", str(tmp_path / "junk.voice"), "-o", out]) != 0
    assert "supported" in caplog.text
    assert main(["say", "你好", "-o", out]) != 0 and "你好" in caplog.text
    assert not (tmp_path / "x.mp4").exists()
    assert main(["say", "hello 世界", "-o", out]) == 0  # said, the dropped word named
    assert "世界" in caplog.text
    monkeypatch.setattr(_ESpeakLibrary, "_instance", None)
    monkeypatch.setitem(__import__("sys").modules, "espeakng_loader", None)
    caplog.clear()
    assert main(["say", "hello", "--voice", "espeak-ng", "-o", str(tmp_path / "y.mp4")]) != 0
    assert "--no-audio" in caplog.text
    assert main(["say", "hello", "--no-audio", "-o", str(tmp_path / "y.mp4")]) == 0


def _comment(path) -> str:
    with av.open(str(path)) as c:
        return c.metadata.get("comment", "")


def test_say_speaks_with_the_neural_voice_by_default_and_says_so(tmp_path, speaker):
    model, cb = speaker
    out, params = tmp_path / "d.mp4", tmp_path / "d.npz"
    assert main(["say", "Lovely weather today.", "-o", str(out), "--params", str(params)]) == 0
    header = load_npz(params, "vsynth.trajectory", (1,))[0]
    assert header["voice"] == "piper:en_US-joe-medium" and header["timing_source"] == "voice"
    assert "voice=piper:en_US-joe-medium; timing_source=voice" in _comment(out)
    frames, audio, rate = _decode(out)
    assert rate == 22050 and abs(len(audio) / rate - len(frames) / cb.fps) <= 0.1
    assert np.sqrt(np.mean(audio.astype(np.float64) ** 2)) > 0.01


def test_say_with_espeak_ng_still_works(tmp_path, speaker):
    model, cb = speaker
    for k, voice in enumerate(["espeak-ng", "espeak-ng:en"]):
        out, params = tmp_path / f"e{k}.mp4", tmp_path / f"e{k}.npz"
        assert main(["say", "Lovely weather today.", "--voice", voice, "-o", str(out),
                     "--params", str(params)]) == 0
        header = load_npz(params, "vsynth.trajectory", (1,))[0]
        assert header["voice"] == ("espeak-ng:en-us", "espeak-ng:en")[k]
        assert header["timing_source"] == "voice"
        frames, audio, rate = _decode(out)
        assert rate == 22050 and abs(len(audio) / rate - len(frames) / cb.fps) <= 0.1
        assert np.sqrt(np.mean(audio.astype(np.float64) ** 2)) > 0.01


def test_the_lips_follow_the_voice_within_one_frame(tmp_path, speaker):
    """Each lip closure the voice times (/p b m/ between two vowels) is where the output's
    mouth is most closed between the middles of those vowels, within one frame (40 ms) of
    the voice's phone; with the phones taken three frames late, three in four are not (so
    the check can tell). The Piper voice draws its timing afresh at every run, and the
    fast motion rides on it, so this is a rate: measured, 1 of 156 closures missed over 12
    runs of the three texts (the fast motion that follows speech, 6 Hz x 0.5); 12 or 13
    of 13 a run with the phones late. Two runs here: at most 2 of 26 may miss."""
    from vsynth.speech import VOWELS

    model, cb = speaker
    frame = 1 / cb.fps
    texts = ["Bob may buy a big map, maybe.", "A puppy above the happy hippo.",
             "My mother bought a bigger map of the old city."]
    n = missed = missed_late = 0
    for k, text in enumerate(texts * 2):
        params = tmp_path / f"l{k}.npz"
        assert main(["say", text, "--params", str(params)]) == 0
        header, arrays = load_npz(params, "vsynth.trajectory", (1,))
        assert header["timing_source"] == "voice"
        phones, traj = header["phones"], arrays["params"]
        pts = model.shape.instance(traj.astype(np.float64)[:, model.layout["shape"]])
        opening = np.linalg.norm(pts[:, [61, 62, 63]] - pts[:, [67, 66, 65]], axis=-1).mean(1)
        for (before, b0, b1), (p, s, e), (after, a0, a1) in zip(phones, phones[1:],
                                                               phones[2:], strict=False):
            if p not in ("P", "B", "M") or before not in VOWELS or after not in VOWELS:
                continue
            lo, hi = int(np.ceil((b0 + b1) / 2 * cb.fps)), int((a0 + a1) / 2 * cb.fps)
            t = (lo + int(np.argmin(opening[lo:hi + 1]))) * frame
            n += 1
            missed += not s - frame <= t <= e + frame
            missed_late += not s + 2 * frame <= t <= e + 4 * frame
    assert n >= 20
    assert missed <= 2
    assert missed_late >= 0.75 * n


#: What `vsynth say TEXT -o OUT.mp4` has no use for, and each costs its start-up time
#: (scipy alone cost over a second of CPU: scipy.signal, scipy.interpolate, scipy.sparse).
SAY_NEEDS_NOT = ("scipy", "matplotlib", "dask", "distributed", "pocketsphinx",
                 "threadpoolctl", "vsynth.codec", "vsynth.evaluate", "vsynth.fit",
                 "vsynth.calibrate", "vsynth.speaker")

_SAY_PROBE = """
import json, os, sys
from vsynth.cli import main
code = main(["say", "Lovely weather today.", "-o", sys.argv[1]])
print(json.dumps({"code": code, "loaded": sorted(m for m in sys.modules
                  if m.split(".")[0] in sys.argv[2:] or ".".join(m.split(".")[:2]) in sys.argv[2:]),
                  "blas": os.environ.get("OPENBLAS_NUM_THREADS")}))
"""


def test_say_loads_only_what_it_uses(tmp_path):
    """The whole `vsynth say` run (voice, speaker, synthesis, motion, rendering, encoding)
    in a fresh interpreter imports none of :data:`SAY_NEEDS_NOT`, and runs BLAS on one
    thread unless the environment says otherwise."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    r = subprocess.run([sys.executable, "-c", _SAY_PROBE, str(tmp_path / "a.mp4"),
                        *SAY_NEEDS_NOT], cwd=REPO, env=env, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    report = json.loads(r.stdout.strip().splitlines()[-1])
    assert report["code"] == 0 and (tmp_path / "a.mp4").stat().st_size > 0
    assert report["loaded"] == []
    assert report["blas"] == "1"
