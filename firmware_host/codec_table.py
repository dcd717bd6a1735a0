"""Adapter: the codec table of a face model (both ends build the same one).

``vsynth.codec`` builds a :class:`~vsynth.codec.CodecTable` from parameter standard
deviations; it has no helper taking a :class:`~vsynth.model.FaceModel`, so this module
derives them from the model: the square roots of the shape and appearance PCA variances,
and fixed spreads for pose and photometric parameters (a head-mounted camera keeps the
face nearly still). The table is deterministic, so sender and receiver agree on its hash.
"""

from __future__ import annotations

import numpy as np

from vsynth.codec import CodecTable

__all__ = ["table_for_model", "POSE_STD", "PHOTO_STD"]

#: Spread of (a, b, tx, ty): scale/rotation terms and pixels at the model's image size.
POSE_STD = (0.05, 0.05, 8.0, 8.0)
#: Spread of the texture gain and offset.
PHOTO_STD = (5.0, 10.0)


def table_for_model(model, bitrate: float = 1300.0, fps: float = 25.0) -> CodecTable:
    """The codec table for ``model`` at ``bitrate`` bit/s."""
    std = np.concatenate([POSE_STD, PHOTO_STD, np.sqrt(model.shape.pca.variances),
                          np.sqrt(model.appearance.pca.variances)]).astype(np.float64)
    if std.size != model.n_params:
        raise ValueError(f"model layout has {model.n_params} parameters, std has {std.size}")
    return CodecTable.build(model.model_id, std, bitrate=bitrate, fps=fps,
                            mean=model.mean_params())
