"""A model built from 100 calibrated GRID frames reconstructs held-out frames."""

import numpy as np

from vsynth.model import image_psnr, texture_psnr


def test_model_components(grid_model):
    m = grid_model
    assert m.shape.n_points == 68
    assert 5 <= m.n_shape <= 60 and 10 <= m.n_appearance <= 99
    assert m.shape.pca.variance_retained >= 0.98
    assert m.frame.n_pixels > 5000  # the GRID face is ~100 px wide


def test_heldout_reconstruction(grid_model, grid_heldout):
    images, shapes = grid_heldout
    assert len(images) >= 40
    curve = {k: float(np.mean(texture_psnr(grid_model, images, shapes, k)))
             for k in (0, 5, 10, 30, grid_model.n_appearance)}
    print("held-out shape-free PSNR (dB) by appearance components:", curve)
    # A broken warp (misregistered textures) or PCA cannot gain 3 dB over the mean texture.
    assert curve[grid_model.n_appearance] >= curve[0] + 3.0
    assert list(curve.values()) == sorted(curve.values())
    assert curve[grid_model.n_appearance] > 34.0
    img = float(np.mean(image_psnr(grid_model, images, shapes)))
    print("held-out image PSNR (dB):", img)
    assert img > 31.0


def test_projection_round_trip(grid_model, grid_heldout):
    images, shapes = grid_heldout
    params = grid_model.project(images[0], shapes[0])
    assert params.shape == (grid_model.n_params,)
    err = np.sqrt(((grid_model.landmarks(params) - shapes[0]) ** 2).sum(1)).mean()
    assert err < 1.5  # a 98%-variance PDM reproduces a face's landmarks closely
    c = grid_model.to_combined(params)
    back = grid_model.from_combined(c)
    err_c = np.sqrt(((grid_model.landmarks(back) - shapes[0]) ** 2).sum(1)).mean()
    assert err_c < 2.5
