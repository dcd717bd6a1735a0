"""Track files: per-frame model parameters of one video (``.npz``, kind ``vsynth.track``).

Arrays: ``params`` (n_frames, n_params) float32 in the model's separate layout,
``landmarks`` (n_frames, n_points, 2) float32, ``residual`` (n_frames,) float32,
``converged`` (n_frames,) bool. Header: ``fps``, ``model_id``, ``source`` (the video),
``algorithm``, ``lost`` (indices of frames not converged) and free-form ``info``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from vsynth.errors import FormatError
from vsynth.npzfile import load_npz, save_npz

__all__ = ["Track", "save_track", "load_track", "TrackError", "TRACK_KIND",
           "TRACK_FORMAT_VERSION"]

TRACK_KIND = "vsynth.track"
TRACK_FORMAT_VERSION = 1


class TrackError(FormatError):
    """A track file cannot be used."""


@dataclass
class Track:
    """The fitted parameters of every frame of one video."""

    params: np.ndarray
    landmarks: np.ndarray
    residual: np.ndarray
    converged: np.ndarray
    fps: float
    model_id: str
    source: str = ""
    algorithm: str = ""
    info: dict = field(default_factory=dict)

    def __post_init__(self):
        self.params = np.asarray(self.params, np.float32)
        self.landmarks = np.asarray(self.landmarks, np.float32)
        self.residual = np.asarray(self.residual, np.float32)
        self.converged = np.asarray(self.converged, bool)
        n = len(self.params)
        if (self.params.ndim != 2 or self.landmarks.shape[:1] != (n,)
                or self.landmarks.ndim != 3 or self.landmarks.shape[2] != 2
                or self.residual.shape != (n,) or self.converged.shape != (n,)):
            raise ValueError(f"inconsistent track arrays: params {self.params.shape}, "
                             f"landmarks {self.landmarks.shape}, residual "
                             f"{self.residual.shape}, converged {self.converged.shape}")

    @classmethod
    def from_steps(cls, steps, fps: float, model_id: str, source: str = "",
                   algorithm: str = "") -> Track:
        """The track of :meth:`vsynth.fit.Tracker.track`'s steps (one a frame); ``info``
        records where each frame's fit started (``starts``)."""
        res = [s.result for s in steps]
        return cls(params=[r.params for r in res], landmarks=[r.landmarks for r in res],
                   residual=[r.residual for r in res], converged=[r.converged for r in res],
                   fps=fps, model_id=model_id, source=source, algorithm=algorithm,
                   info={"starts": [s.start for s in steps]})

    @property
    def n_frames(self) -> int:
        return len(self.params)

    @property
    def lost(self) -> np.ndarray:
        """Indices of the frames whose fit did not converge."""
        return np.flatnonzero(~self.converged)


def save_track(path: str | os.PathLike, track: Track) -> None:
    """Write ``track`` to ``path`` atomically."""
    header = {"kind": TRACK_KIND, "format_version": TRACK_FORMAT_VERSION,
              "fps": float(track.fps), "model_id": track.model_id, "source": str(track.source),
              "algorithm": track.algorithm, "n_frames": track.n_frames,
              "lost": [int(i) for i in track.lost], "info": track.info}
    save_npz(path, header, {"params": track.params, "landmarks": track.landmarks,
                            "residual": track.residual, "converged": track.converged})


def load_track(path: str | os.PathLike, model_id: str | None = None) -> Track:
    """Read a track file; with ``model_id``, refuse one made with another model.

    Raises
    ------
    TrackError
        For a missing, corrupt, wrong-kind, wrong-version, inconsistent or other-model file.
    """
    header, a = load_npz(path, TRACK_KIND, (TRACK_FORMAT_VERSION,), TrackError,
                         ("params", "landmarks", "residual", "converged"))
    try:
        t = Track(a["params"], a["landmarks"], a["residual"], a["converged"],
                  float(header["fps"]), str(header["model_id"]), header.get("source", ""),
                  header.get("algorithm", ""), dict(header.get("info", {})))
    except (KeyError, TypeError, ValueError) as e:
        raise TrackError(f"{path}: inconsistent track ({e})") from e
    if model_id is not None and t.model_id != model_id:
        raise TrackError(f"{path}: made with model {t.model_id}, not {model_id}")
    return t
