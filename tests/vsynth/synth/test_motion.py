"""Non-speech motion from the bundled speaker's takes: head pose and blinks in corpus range."""

import warnings

import numpy as np
import pytest

from vsynth.codebook import load_codebook
from vsynth.geometry.transform import compose_similarity, invert_similarity
from vsynth.model import load_model
from vsynth.paths import default_codebook_path, default_model_path
from vsynth.speech import text_to_phones
from vsynth.synth import Synthesiser
from vsynth.synth.motion import (
    NonSpeechMotion,
    detect_blinks,
    detect_blinks_in_takes,
    eye_opening,
    find_dips,
    head_position,
)

TEXT = ("When the sunlight strikes raindrops in the air, they act as a prism and form a "
        "rainbow. The rainbow is a division of white light into many beautiful colours. These "
        "take the shape of a long round arch, with its path high above.")


@pytest.fixture(scope="module")
def speaker():
    model = load_model(default_model_path())
    cb = load_codebook(default_codebook_path(), model.model_id)
    return model, cb, NonSpeechMotion(model, cb)


@pytest.fixture(scope="module")
def ten_seconds(speaker):
    model, cb, motion = speaker
    traj = Synthesiser(model, cb).trajectory(text_to_phones(TEXT), rest=cb.background_params)
    assert len(traj) >= 10 * cb.fps
    traj = traj[:int(10 * cb.fps)]
    return traj, motion.apply(traj, cb.background_params[:4], seed=0)


def _spread(xy):
    return float(np.sqrt(((xy - xy.mean(0)) ** 2).sum(1).mean()))


def test_blink_detector_finds_dips_of_the_eye_opening():
    t = np.arange(75)
    opening = 0.3 + 0.003 * np.sin(t / 5)
    opening[20:26] -= [0.05, 0.12, 0.16, 0.12, 0.06, 0.02]  # a blink
    opening[50:53] -= [0.01, 0.02, 0.01]  # a flicker, not a blink
    b = detect_blinks(opening, 25.0)
    assert len(b) == 1 and b[0, 0] <= 20 and b[0, 1] == 22 and b[0, 2] >= 25


def test_the_dip_finder_is_scipys_find_peaks(speaker):
    """find_dips (numpy: ``vsynth say`` does not import scipy.signal) finds the peaks and
    bases scipy.signal.find_peaks finds with the same arguments: on random walks, on
    signals with flat tops and ties, and on every take of the bundled speaker's eyes."""
    from scipy.signal import find_peaks

    rng = np.random.default_rng(0)
    signals = []
    for i in range(600):
        n = int(rng.integers(0, 200))
        signals.append([rng.normal(size=n).cumsum(), rng.integers(0, 4, n).astype(float),
                        np.round(rng.normal(size=n), 1)][i % 3])
    model, cb, _ = speaker
    P = np.asarray(cb.params, np.float64)
    opening = eye_opening(model.shape.instance(P[:, model.layout["shape"]]))
    takes = [opening[cb.offsets[s]:cb.offsets[s + 1]] for s in range(cb.n_sentences)]
    signals += [-o / np.percentile(o, 75) for o in takes]
    found = 0
    for k, x in enumerate(signals):
        prominence, wlen, width = [(0.0, 3, 100.0), (0.5, 7, 2.0), (1.0, 40, 5.0),
                                   (0.25, 25, 12.5)][k % 4 if k < 600 else 3]
        with warnings.catch_warnings():  # scipy warns of peaks of zero prominence or width
            warnings.simplefilter("ignore")
            want, prop = find_peaks(x, prominence=prominence, wlen=wlen, width=(None, width))
        got = find_dips(x, prominence, wlen, width)
        for a, b in zip(got, (want, prop["left_bases"], prop["right_bases"]), strict=True):
            np.testing.assert_array_equal(a, b)
        found += len(want)
    assert found > 1000


def test_blinks_of_all_takes_at_once_are_each_takes_own(speaker):
    """detect_blinks_in_takes finds in each take the blinks detect_blinks finds in it
    alone: the bundled corpus's takes, and random takes of other lengths (some empty)."""
    model, cb, motion = speaker
    P = np.asarray(cb.params, np.float64)
    opening = eye_opening(model.shape.instance(P[:, model.layout["shape"]]))
    cases = [(opening, cb.offsets)]
    rng = np.random.default_rng(1)
    for _ in range(40):
        lengths = rng.integers(0, 120, int(rng.integers(1, 8)))
        offsets = np.r_[0, np.cumsum(lengths)] + 3
        signal = 0.3 + 0.1 * np.round(rng.normal(size=offsets[-1]), 1)
        cases.append((signal, offsets))
    for signal, offsets in cases:
        got = detect_blinks_in_takes(signal, offsets, cb.fps)
        assert len(got) == len(offsets) - 1
        for s, blinks in enumerate(got):
            take = signal[offsets[s]:offsets[s + 1]]
            want = detect_blinks(take, cb.fps) if len(take) else np.zeros((0, 3))
            np.testing.assert_array_equal(blinks, want)
    # and the motion library's (from the eye points alone) are the same
    for mine, theirs in zip(motion.blinks, detect_blinks_in_takes(opening, cb.offsets, cb.fps),
                            strict=True):
        np.testing.assert_array_equal(mine, theirs)
    assert sum(map(len, motion.blinks)) > 300


def test_the_corpus_blinks_and_moves(speaker):
    model, cb, motion = speaker
    assert 5 < motion.blinks_per_min < 80  # GRID s1 blinks often
    assert 0.2 < motion.head_motion_px < 5


def test_head_pose_varies_over_10s_within_the_corpus_range(speaker, ten_seconds):
    model, cb, motion = speaker
    still, moving = ten_seconds
    assert np.allclose(still[:, :4], still[0, :4])  # the synthesiser's head is still
    spread = _spread(head_position(model, moving))
    assert 0.5 * motion.head_motion_px < spread < 1.5 * motion.head_motion_px
    # Every frame's pose relative to the rest pose lies inside the range of the real takes'
    # poses relative to their mean.
    rest_inv = invert_similarity(cb.background_params[:4].astype(np.float64))
    rel = np.stack([compose_similarity(rest_inv, p) for p in moving[:, :4].astype(np.float64)])
    real = np.concatenate([t[0] for t in motion.takes])
    lo, hi = real.min(0), real.max(0)
    assert np.all(rel >= lo - 1e-6) and np.all(rel <= hi + 1e-6)
    # and it moves smoothly: no jump between frames larger than the takes' own
    step = np.abs(np.diff(rel, axis=0)).max(0)
    real_step = np.percentile(np.abs(np.diff(real, axis=0)), 99.9, axis=0)
    assert np.all(step <= real_step)


def test_blinks_at_the_corpus_rate_and_the_mouth_untouched(speaker, ten_seconds):
    model, cb, motion = speaker
    still, moving = ten_seconds
    shape = model.layout["shape"]
    pts0 = model.shape.instance(still[:, shape].astype(np.float64))
    pts1 = model.shape.instance(moving[:, shape].astype(np.float64))
    rate = 60 * len(detect_blinks(eye_opening(pts1), cb.fps)) / (len(moving) / cb.fps)
    assert 0.5 * motion.blinks_per_min <= rate <= 1.5 * motion.blinks_per_min
    assert eye_opening(pts1).min() < 0.75 * np.median(eye_opening(pts1))  # lids close
    # The eye/brow transfer leaves the lips (model frame, so pose aside) nearly as they were.
    lips = np.abs(pts1[:, 48:68] - pts0[:, 48:68]).mean()
    assert lips < 0.25


def test_motion_is_deterministic_per_seed(speaker, ten_seconds):
    model, cb, motion = speaker
    still, moving = ten_seconds
    assert np.array_equal(motion.apply(still, cb.background_params[:4], seed=0), moving)
    assert not np.array_equal(motion.apply(still, cb.background_params[:4], seed=1), moving)
    track = motion.track(400, seed=3)
    assert track.pose.shape == (400, 4) and len(track.takes) >= 2
