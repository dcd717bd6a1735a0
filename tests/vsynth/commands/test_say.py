"""`vsynth say` on the bundled default speaker: the README's first command."""

import av
import numpy as np
import pytest

from vsynth.cli import EXIT_DATA, EXIT_USAGE, main
from vsynth.codebook import load_codebook
from vsynth.model import load_model
from vsynth.speaker import default_codebook_path, default_model_path
from vsynth.video import read_frames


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
    assert main(["say", "   ", "-o", str(tmp_path / "x.mp4")]) == EXIT_DATA
    assert main(["say", "hello"]) == EXIT_DATA  # no output asked for
    assert not (tmp_path / "x.mp4").exists()
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"PK\x03\x04 not really")
    assert main(["say", "hello", "--codebook", str(bad), "-o", str(tmp_path / "y.mp4")]) \
        == EXIT_DATA
    with pytest.raises(SystemExit) as e:
        main(["say", "hello", "--mode", "nope"])
    assert e.value.code == EXIT_USAGE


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
