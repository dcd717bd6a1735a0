"""AAM search: synthetic ground truth, real frames from the detector, failure detection."""

from __future__ import annotations

import numpy as np
import pytest

from vsynth.fit import (
    FITTERS,
    FaceDetector,
    blank_face,
    calibrate_fitter,
    learn_init_map,
    make_fitter,
)
from vsynth.geometry import inter_ocular
from vsynth.model import Components, build_face_model

ALGORITHMS = sorted(FITTERS)


def _err(a, b, corners=(36, 45)):
    return float(np.linalg.norm(a - b, axis=1).mean() / inter_ocular(b, corners))


def _perturb(shape, f, rng):
    c = shape.mean(0)
    s = 1 + rng.uniform(-f, f)
    th = np.deg2rad(rng.uniform(-100 * f, 100 * f))
    t = rng.uniform(-f, f, 2) * np.mean(shape.max(0) - shape.min(0))
    R = s * np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    return (shape - c) @ R.T + c + t


def _synthetic(model, fitter, rng, background):
    """A face rendered by the model with random shape (in the fitter's components) and
    appearance, and its parameters."""
    p = model.mean_params()
    L = model.layout
    sd = np.sqrt(model.shape.pca.variances)
    bs = np.zeros(model.n_shape)
    bs[: fitter.n_shape] = rng.uniform(-1, 1, fitter.n_shape) * sd[: fitter.n_shape]
    p[L["shape"]] = bs
    ba = np.zeros(model.n_appearance)
    k = fitter.n_appearance
    ba[:k] = rng.uniform(-1, 1, k) * np.sqrt(model.appearance.pca.variances[:k])
    p[L["appearance"]] = ba
    return model.render(p, out=background.copy()), p


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_recovers_known_parameters_on_rendered_faces(fit_data, algorithm):
    model = fit_data.model
    fitter = make_fitter(model, algorithm)
    rng = np.random.default_rng(1)
    bg = fit_data.train_images[0].copy()
    bg[:] = np.median(bg.reshape(-1, 3), 0).astype(np.uint8)  # plain, like GRID's
    L = model.layout
    sd = np.sqrt(model.shape.pca.variances[:3])
    errs, d_pose, d_bs, d_ba = [], [], [], []
    for _ in range(5):
        image, truth = _synthetic(model, fitter, rng, bg)
        true_pts = model.landmarks(truth)
        for f in (0.05, 0.10):
            r = fitter.fit(image, _perturb(true_pts, f, rng))
            assert r.converged, (f, r.residual)
            errs.append(_err(r.landmarks, true_pts))
            d_pose.append(np.r_[np.abs(r.params[:2] - truth[:2]) / np.abs(truth[0]),
                                np.abs(r.params[2:4] - truth[2:4])])
            d_bs.append(np.abs(r.params[L["shape"]][:3] - truth[L["shape"]][:3]) / sd)
            d_ba.append(np.corrcoef(r.params[L["appearance"]], truth[L["appearance"]])[0, 1])
    errs, d_pose, d_bs = np.array(errs), np.array(d_pose), np.array(d_bs)
    assert np.median(errs) < 0.01 and errs.max() < 0.03, errs
    # The known parameters come back: pose (scale/rotation to 1%, translation to a pixel),
    # the main shape modes (to a fraction of their sd), the appearance (correlated).
    assert np.median(d_pose[:, :2]) < 0.01 and np.median(d_pose[:, 2:]) < 1.0, d_pose
    assert np.median(d_bs) < 0.25, d_bs
    assert np.median(d_ba) > 0.8, d_ba


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_real_frames_converge_from_the_detector(fit_data, algorithm):
    fitter = make_fitter(fit_data.model, algorithm)
    det = FaceDetector()
    errs = []
    for im, truth in zip(fit_data.test_images, fit_data.test_shapes, strict=True):
        pose = det(im, fit_data.model)
        assert pose is not None
        r = fitter.fit(im, pose)
        assert r.converged, r.residual
        errs.append(_err(r.landmarks, truth))
    # Against dlib (an independent reference) on clips the model never saw.
    assert np.median(errs) < 0.035, errs
    assert max(errs) < 0.06, errs


def test_detector_map_beats_the_raw_box(fit_data):
    model = fit_data.model
    det = FaceDetector()
    fitter = make_fitter(model)
    learned, raw = [], []
    raw_model = type(model)(model.shape, model.appearance, model.combined, model.settings, {})
    for im, truth in zip(fit_data.test_images, fit_data.test_shapes, strict=True):
        box = det.detect(im)
        for m, out in ((model, learned), (raw_model, raw)):
            L = fitter.landmarks_of(det.initial_pose(box, m), np.zeros(fitter.n_shape))
            out.append(_err(L, truth))
    assert np.median(learned) < 0.08
    assert np.median(learned) < np.median(raw)


class _CountingDetector(FaceDetector):
    def __init__(self):
        super().__init__()
        self.calls = 0

    def detect(self, image):
        self.calls += 1
        return super().detect(image)


def test_calibration_detects_each_image_once(fit_data):
    """Detection is most of a calibration's cost: each labelled image is detected once,
    and the map is the one learned from detecting them afresh."""
    ims, shapes = fit_data.train_images[:8], fit_data.train_shapes[:8]
    model = type(fit_data.model)(fit_data.model.shape, fit_data.model.appearance,
                                 fit_data.model.combined, fit_data.model.settings, {})
    det = _CountingDetector()
    summary = calibrate_fitter(make_fitter(model), ims, shapes, det)
    assert det.calls == len(ims)
    again, n = learn_init_map(FaceDetector(), ims, shapes, model)
    np.testing.assert_array_equal(summary["init_map"], again)
    assert summary["n_detected"] == n


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_failure_detector_flags_blanked_faces(fit_data, algorithm):
    fitter = make_fitter(fit_data.model, algorithm)
    good, bad = [], []
    for im, truth in zip(fit_data.test_images, fit_data.test_shapes, strict=True):
        good.append(fitter.fit(im, truth))
        bad.append(fitter.fit(blank_face(im, truth), truth))
    assert all(r.converged for r in good), [r.residual for r in good]
    assert not any(r.converged for r in bad), [r.residual for r in bad]
    assert max(r.residual for r in good) < min(r.residual for r in bad)


def test_works_for_any_landmark_count(fit_data):
    """A 40-point markup (a subset of the 68), eye corners at other indices."""
    keep = np.r_[0:17:2, 17:27:2, 27:36:2, 36:48, 48:60:2, 60:68:3][:40]
    shapes = fit_data.train_shapes[:, keep]
    model = build_face_model(fit_data.train_images, shapes,
                             Components(n_shape=8, n_appearance=15))
    i, j = int(np.flatnonzero(keep == 36)[0]), int(np.flatnonzero(keep == 45)[0])
    fitter = make_fitter(model)
    rng = np.random.default_rng(3)
    for im, truth in zip(fit_data.test_images[:4], fit_data.test_shapes[:4, keep], strict=True):
        r = fitter.fit(im, _perturb(truth, 0.05, rng))
        assert r.landmarks.shape == (40, 2)
        assert r.params.shape == (model.n_params,)
        assert _err(r.landmarks, truth, (i, j)) < 0.05


def test_fewer_components_than_the_model_and_full_layout(fit_data):
    model = fit_data.model
    fitter = make_fitter(model, n_shape=5, n_appearance=8)
    im, truth = fit_data.test_images[0], fit_data.test_shapes[0]
    r = fitter.fit(im, truth)
    assert r.params.shape == (model.n_params,)
    # The appearance and photometric parameters are those of the model's own projection.
    ref = model.project(im, r.landmarks)
    np.testing.assert_allclose(r.params, ref, rtol=1e-3, atol=2e-3)


def test_bad_initial_shape_is_refused(fit_data):
    fitter = make_fitter(fit_data.model)
    with pytest.raises(ValueError, match="initial"):
        fitter.fit(fit_data.test_images[0], np.zeros((5, 2)))
    with pytest.raises(ValueError, match="unknown fitting algorithm"):
        make_fitter(fit_data.model, "nope")
