"""The session's still: AV1 steps, coarse then sharp, a new still when the scene around the
head changes, the next frames when a chosen one does not decode."""

import cv2
import numpy as np
import pytest

from firmware_host.camera.base import Frame
from firmware_host.capture.still import SessionStill
from vsynth.codec import unpack_blob
from vsynth.model import load_model
from vsynth.model.still import decode_still_image, still_of
from vsynth.paths import default_model_path


@pytest.fixture(scope="module")
def scene():
    """The bundled speaker's still as a 720x576 camera frame, its parameters and its
    landmarks in the frame's pixels."""
    model = load_model(default_model_path())
    still = still_of(model)
    h = still.image.shape[0]
    frame = cv2.resize(still.image, (720, 576), interpolation=cv2.INTER_CUBIC)
    return model, frame, still.params, model.landmarks(still.params) * (576 / h)


def _stills(model, blobs):
    return [decode_still_image(b.image, fmt=b.fmt)
            for b in (unpack_blob(x, model.n_params) for x in blobs)]


def _offer(ss, image, params, landmarks, seq=0):
    return ss.add(Frame(np.ascontiguousarray(image), seq, 0.0), params, landmarks)


def psnr_y(a, b):
    ya, yb = (cv2.cvtColor(x, cv2.COLOR_BGR2YUV)[..., 0].astype(float) for x in (a, b))
    return 10 * np.log10(255 ** 2 / np.mean((ya - yb) ** 2))


def test_the_coarse_step_goes_first_then_the_sharp_one(scene):
    model, frame, params, lm = scene
    blobs = _offer(SessionStill(candidates=1), frame, params, lm)
    assert [unpack_blob(b, model.n_params).fmt for b in blobs] == ["av1", "av1"]
    coarse, sharp = _stills(model, blobs)
    assert coarse.shape == (144, 180, 3) and sharp.shape == (288, 360, 3)
    assert len(blobs[0]) < len(blobs[1]) < 3000
    # the hair, ears and backdrop (the face is blurred flat: the receiver draws it)
    half = cv2.resize(frame, (360, 288), interpolation=cv2.INTER_AREA)
    top = slice(0, 60)
    assert psnr_y(sharp[top], half[top]) > 35.0


def test_a_changed_scene_takes_a_new_still(scene):
    model, frame, params, lm = scene
    ss = SessionStill(candidates=1, check_every=1, stale_checks=1, recut_candidates=1)
    assert len(_offer(ss, frame, params, lm)) == 2
    assert _offer(ss, frame, params, lm, 1) is None         # the same scene: fresh
    lighter = cv2.add(frame, np.full_like(frame, 5))        # 5 grey around the head
    assert _offer(ss, lighter, params, lm, 2) is None       # found stale
    assert len(_offer(ss, lighter, params, lm, 3)) == 2     # coarse, then sharp
    assert _offer(ss, lighter, params, lm, 4) is None and ss.stills == 2


def test_a_still_that_does_not_decode_is_taken_from_the_next_frames(scene):
    _, frame, params, lm = scene
    ss = SessionStill(candidates=1, recut_candidates=1)
    broken = Frame(b"not a jpeg", 0, 0.0, format="MJPG", width=720, height=576)
    assert ss.add(broken, params, lm) is None and ss.stills == 0
    assert len(_offer(ss, frame, params, lm, 1)) == 2 and ss.stills == 1
