"""AAM search (fitting), face detection for initialisation, and video tracking.

- :class:`CootesGradientDescent` — the paper's search (Cootes, Edwards & Taylor);
- :class:`ProjectOutInverseCompositional` — Matthews & Baker's project-out IC search;
- :class:`FaceDetector` — YuNet or Haar, with a learned box-to-shape map;
- :class:`Tracker` — warm starts, failure detection, re-detection;
- :func:`save_track` / :func:`load_track` — per-clip track files.

Typical use::

    model = load_model("model.npz")           # with calibrated extras (vsynth track --calibrate)
    fitter = make_fitter(model)               # "cootes-gd" (the paper's) or "project-out-ic"
    detector = FaceDetector("yunet.onnx")     # or FaceDetector() for OpenCV's Haar cascade
    result = fitter.fit(image, detector(image, model))   # FitResult
    steps = Tracker(fitter, detector).track(frames)      # one TrackStep per frame

The model's ``extras`` carry what the fitter learned on the training images:
``fit_init_map_<kind>`` (box -> mean-shape pose, per detector kind) and
``fit_failure_threshold`` (see :func:`calibrate_fitter`). Without them defaults are used.
"""

from vsynth.fit.calibration import FAILURE_KEY, blank_face, calibrate_fitter
from vsynth.fit.detect import FaceDetector, haar_cascade_path, init_map_key, learn_init_map
from vsynth.fit.fitters import (
    DEFAULT_THRESHOLD,
    FITTERS,
    AAMFitter,
    CootesGradientDescent,
    FitResult,
    ProjectOutInverseCompositional,
)
from vsynth.fit.tracker import Tracker, TrackStep
from vsynth.fit.trackfile import Track, TrackError, load_track, save_track

__all__ = ["DEFAULT_THRESHOLD", "FITTERS", "AAMFitter", "CootesGradientDescent", "FitResult",
           "ProjectOutInverseCompositional", "FaceDetector", "haar_cascade_path",
           "init_map_key", "learn_init_map", "FAILURE_KEY", "blank_face", "calibrate_fitter",
           "Track", "TrackError", "load_track", "save_track", "Tracker", "TrackStep",
           "DEFAULT_ALGORITHM", "make_fitter"]

#: The algorithm ``vsynth track`` uses unless told otherwise.
DEFAULT_ALGORITHM = "cootes-gd"


def make_fitter(model, algorithm: str = DEFAULT_ALGORITHM, **kw) -> AAMFitter:
    """A fitter by name (see :data:`FITTERS`)."""
    try:
        cls = FITTERS[algorithm]
    except KeyError:
        raise ValueError(f"unknown fitting algorithm {algorithm!r} "
                         f"(choose from {', '.join(FITTERS)})") from None
    return cls(model, **kw)
