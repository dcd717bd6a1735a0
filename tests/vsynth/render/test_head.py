"""A moving head on the bundled speaker: the hair and outline move, the shoulders stay."""

import numpy as np
import pytest

from vsynth.codebook import load_codebook
from vsynth.geometry.transform import compose_similarity
from vsynth.model import load_model
from vsynth.paths import default_codebook_path, default_model_path
from vsynth.render import Renderer
from vsynth.render.head import MovingHead, head_region


@pytest.fixture(scope="module")
def head():
    model = load_model(default_model_path())
    cb = load_codebook(default_codebook_path(), model.model_id)
    return model, cb, MovingHead(Renderer(model, background=cb.background),
                                 cb.background_params)


def test_still_pose_gives_the_background_itself(head):
    model, cb, mh = head
    assert mh.background(cb.background_params[:4]) is cb.background


def test_the_head_region_moves_rigidly_and_the_shoulders_stay(head):
    model, cb, mh = head
    rest = cb.background_params[:4].astype(np.float64)
    moved = mh.background(compose_similarity(np.array([1, 0, 3.0, -2.0]), rest))
    pts = model.landmarks(cb.background_params)
    # Hair above the brows: the moved frame is the still one shifted by (3, -2) px.
    y0, x0 = int(pts[19, 1] - 40), int(pts[19, 0])
    patch = moved[y0:y0 + 20, x0:x0 + 40].astype(float)
    src = cb.background[y0 + 2:y0 + 22, x0 - 3:x0 + 37].astype(float)
    assert np.abs(patch - src).mean() < 1.5
    assert np.abs(patch - cb.background[y0:y0 + 20, x0:x0 + 40]).mean() > 5  # it did move
    # The shoulders (bottom corners) and the far background are untouched.
    h, w = cb.background.shape[:2]
    for sl in (np.s_[h - 20:, :40], np.s_[h - 20:, -40:], np.s_[:30, :30]):
        assert np.abs(moved[sl].astype(int) - cb.background[sl]).max() <= 1
    # No seam: the blend changes smoothly (the soft mask has no step).
    m = head_region(pts, cb.background.shape[:2])
    assert m.max() > 0.99 and m.min() < 0.01
    assert max(np.abs(np.diff(m, axis=0)).max(), np.abs(np.diff(m, axis=1)).max()) < 0.1


def test_frames_draw_the_face_on_the_moved_head(head):
    model, cb, mh = head
    traj = np.repeat(cb.background_params[None], 2, 0)
    traj[1, 2] += 4.0
    f0, f1 = mh.frames(traj)
    pts = model.landmarks(cb.background_params)
    x, y = int(pts[30, 0]), int(pts[30, 1])  # nose tip
    assert np.abs(f1[y - 10:y + 10, x - 6:x + 14].astype(float)
                  - f0[y - 10:y + 10, x - 10:x + 10]).mean() < 3


def _trajectory(cb, n=60):
    """The codebook's first frames (a real take: the mouth, eyes and head move)."""
    return np.asarray(cb.params[:n], np.float32)


def test_textures_of_many_frames_at_once_are_each_frames_own(head):
    """FaceModel.textures (one matrix product for a batch of frames) gives each frame's
    texture but for float rounding, and its detail bank's detail exactly."""
    model, cb, mh = head
    traj = _trajectory(cb)
    many = model.textures(traj)
    one = np.stack([model.texture(p) for p in traj])
    assert many.shape == one.shape and many.dtype == np.float32
    assert np.abs(many - one).max() < 1e-3  # grey levels (0-255)
    d, ba = model.appearance.detail, traj[:, model.layout["appearance"]]
    np.testing.assert_array_equal(d.details(ba), np.stack([d.detail(b) for b in ba]))


def test_frames_of_a_trajectory_are_its_frames_one_by_one(head):
    """Renderer.frames and MovingHead.frames (textures made a batch at a time) draw what
    frame() draws one at a time, to a grey level at a few pixels in a million."""
    model, cb, mh = head
    traj = _trajectory(cb)
    r = mh.renderer
    for batch, single in ((np.stack(list(r.frames(traj))), np.stack([r.frame(p) for p in traj])),
                          (np.stack(list(mh.frames(traj))),
                           np.stack([mh.frame(p) for p in traj]))):
        d = np.abs(batch.astype(int) - single)
        assert d.max() <= 1 and (d > 0).mean() < 1e-5
