"""Sharper rendering: bicubic warps, the refined appearance model, the exemplar detail bank,
and format-1 model files that still load and draw as before."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from vsynth.errors import ModelError
from vsynth.geometry import ReferenceFrame
from vsynth.model import load_model, refine_model
from vsynth.model.face import _KIND
from vsynth.npzfile import load_npz, save_npz

MOUTH = slice(48, 68)


def _mouth_scores(img, src, pts):
    """(PSNR-Y, Laplacian-variance ratio) of ``img`` against ``src`` in the mouth box."""
    x0, y0 = np.floor(pts[MOUTH].min(0)).astype(int) - 4
    x1, y1 = np.ceil(pts[MOUTH].max(0)).astype(int) + 5
    a = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)[y0:y1, x0:x1].astype(np.float64)
    b = cv2.cvtColor(src, cv2.COLOR_BGR2GRAY)[y0:y1, x0:x1].astype(np.float64)
    mse = ((a - b) ** 2).mean()

    def lap(x):
        return cv2.Laplacian(x.astype(np.float32), cv2.CV_32F).var()

    return 10 * np.log10(255 ** 2 / mse), lap(a) / lap(b)


def _draw(model, img, pts, linear=False, detail=True):
    p = model.project(img, pts)
    frame = model.frame
    if linear:
        frame = ReferenceFrame(frame.shape, frame.triangles, frame.size, cv2.INTER_LINEAR)
    return frame.render(model.texture(p, detail), model.landmarks(p), img.copy())


@pytest.fixture(scope="module")
def refined(grid_calibration, grid_model):
    _, names, images, shapes, _ = grid_calibration
    groups = [n.rsplit("_f", 1)[0] for n in names]
    # 20 components of 88 frames leave each frame detail the PCA misses (with all 84 it
    # would reconstruct its own training frames almost exactly).
    model, report = refine_model(grid_model, images, shapes, groups, n_appearance=20)
    return model, report, names, images, shapes


def test_bicubic_warps_draw_a_training_frame_closer_and_sharper(grid_calibration, grid_model):
    _, _, images, shapes, _ = grid_calibration
    assert grid_model.interpolation == "cubic"
    gain_db, gain_sharp = [], []
    for img, pts in list(zip(images, shapes, strict=True))[::10]:
        new = _mouth_scores(_draw(grid_model, img, pts, detail=False), img, pts)
        old = _mouth_scores(_draw(grid_model, img, pts, linear=True, detail=False), img, pts)
        gain_db.append(new[0] - old[0])
        gain_sharp.append(new[1] - old[1])
    assert np.mean(gain_db) > 0.2 and np.mean(gain_sharp) > 0.05, (gain_db, gain_sharp)


def test_detail_bank_brings_back_a_training_frames_own_detail(refined):
    model, report, names, images, shapes = refined
    d = model.appearance.detail
    assert d is not None and 1 <= d.k <= 5 and report["frames"] + report[
        "validation_frames"] == len(images)
    held = set(report["validation_clip_names"])
    train = [i for i, n in enumerate(names) if n.rsplit("_f", 1)[0] not in held]
    assert set(report["clip_names"]).isdisjoint(held)
    gain_db, sharp_with, sharp_without = [], [], []
    for i in train[::8]:
        img, pts = images[i], shapes[i]
        with_d = _mouth_scores(_draw(model, img, pts), img, pts)
        without = _mouth_scores(_draw(model, img, pts, detail=False), img, pts)
        gain_db.append(with_d[0] - without[0])
        sharp_with.append(with_d[1])
        sharp_without.append(without[1])
    assert min(gain_db) > 0, gain_db                                 # closer, every frame
    assert np.median(sharp_with) > np.median(sharp_without) + 0.05    # and sharper


def test_refined_model_round_trips_and_refuses_a_broken_detail_bank(refined, tmp_path):
    model = refined[0]
    model.save(tmp_path / "r.npz", float16=True)
    back = load_model(tmp_path / "r.npz")
    assert back.model_id == model.model_id and back.appearance.detail.k == model.appearance.detail.k
    p = back.mean_params()
    np.testing.assert_allclose(back.texture(p), model.texture(p), atol=1.0)
    header, arrays = load_npz(tmp_path / "r.npz", _KIND, (2,), ModelError)
    arrays["detail_region"] = arrays["detail_region"] + 10 ** 6      # off the frame
    save_npz(tmp_path / "bad.npz", header, arrays)
    with pytest.raises(ModelError, match="detail"):
        load_model(tmp_path / "bad.npz")


def test_format_1_model_still_loads_and_draws_bilinear(grid_model, grid_calibration, tmp_path):
    """A model file of format 1 (before the interpolation was recorded) keeps its id and is
    drawn with bilinear warps, as it was."""
    _, _, images, shapes, _ = grid_calibration
    grid_model.save(tmp_path / "m.npz")
    header, arrays = load_npz(tmp_path / "m.npz", _KIND, (2,), ModelError)
    header.pop("interpolation")
    header.pop("detail")
    header["format_version"] = 1
    old = ReferenceFrame(grid_model.frame.shape, grid_model.frame.triangles,
                         grid_model.frame.size, cv2.INTER_LINEAR)
    import hashlib

    h = hashlib.sha256()                  # format 1's id: the arrays alone
    for k in sorted(k for k in arrays if not k.startswith("x_")):
        h.update(np.ascontiguousarray(arrays[k]).tobytes())
    header["model_id"] = h.hexdigest()[:16]
    save_npz(tmp_path / "v1.npz", header, arrays)
    v1 = load_model(tmp_path / "v1.npz")
    assert v1.interpolation == "linear" and v1.model_id == header["model_id"]
    p = v1.project(images[0], shapes[0])
    want = old.render(v1.texture(p), v1.landmarks(p), images[0].copy())
    np.testing.assert_array_equal(v1.render(p, out=images[0].copy()), want)
