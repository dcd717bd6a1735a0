"""Fixtures for the fitting tests: a small model built from dlib-labelled GRID frames.

Frames of a few GRID s1 clips are labelled with dlib's 68-point predictor (the landmarks
are then "truth" for the model), a small model is built on them and its fitter calibrated
(Haar box-to-shape map, failure threshold). Other clips are held out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from vsynth.corpus import list_clips
from vsynth.video import read_frames


@dataclass
class Data:
    model: object
    model_path: object
    train_images: list
    train_shapes: np.ndarray
    test_images: list
    test_shapes: np.ndarray
    clips: list
    train_clips: list
    held_out_clips: list


@pytest.fixture(scope="session")
def fit_data(grid_dir, tmp_path_factory) -> Data:
    pytest.importorskip("dlib", reason="labelling test frames needs dlib (vsynth[test])")
    from vsynth.calibrate import DlibLabeller
    from vsynth.fit import calibrate_fitter, make_fitter
    from vsynth.model import Components, build_face_model

    clips = list_clips(grid_dir)
    train_clips = clips[::64][:5]
    held = [c for c in clips if c not in train_clips]
    test_clips = held[7::97][:3]
    lab = DlibLabeller()

    def label(clip_list, step):
        ims, shapes = [], []
        for c in clip_list:
            for f in read_frames(c.video)[::step]:
                s = lab(f)
                if s is not None:
                    ims.append(f)
                    shapes.append(s)
        return ims, np.stack(shapes)

    tr_ims, tr_shapes = label(train_clips, 6)
    te_ims, te_shapes = label(test_clips, 15)
    model = build_face_model(tr_ims, tr_shapes, Components(n_shape=12, n_appearance=30))
    fitter = make_fitter(model)
    calibrate_fitter(fitter, tr_ims, tr_shapes)
    path = tmp_path_factory.mktemp("fitmodel") / "model.npz"
    model.save(path)
    return Data(model, path, tr_ims, tr_shapes, te_ims, te_shapes, clips, train_clips, held)
