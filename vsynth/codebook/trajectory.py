"""Continuous parameter trajectories: cubic Hermite interpolation of per-frame samples."""

from __future__ import annotations

import numpy as np

__all__ = ["Trajectory", "frame_times"]


def frame_times(n_frames: int, fps: float) -> np.ndarray:
    """Sample time (s) of each frame: the middle of its display interval, ``(f + ½) / fps``."""
    return (np.arange(n_frames) + 0.5) / fps


class Trajectory:
    """A sentence's path through face space, continuous in time.

    A cubic Hermite spline through the frame samples with Catmull-Rom tangents (central
    differences; one-sided at the ends): it passes through every sample, is C¹, and does
    not ring the way a global interpolating spline can. Outside the sampled span it holds
    the end values.

    Parameters
    ----------
    samples : ndarray, shape (n_frames, n_params)
    fps : float
    """

    def __init__(self, samples: np.ndarray, fps: float):
        self.samples = np.asarray(samples, np.float64)
        self.fps = float(fps)
        t = frame_times(len(self.samples), fps)
        if len(t) < 2:
            raise ValueError("a trajectory needs at least 2 frames")
        slopes = np.gradient(self.samples, t, axis=0)
        # here: scipy.interpolate costs ~0.8 s to import, and `vsynth say` (the learned
        # model) never reads a unit's trajectory
        from scipy.interpolate import CubicHermiteSpline

        self._spline = CubicHermiteSpline(t, self.samples, slopes, axis=0, extrapolate=False)
        self.start, self.end = t[0], t[-1]

    @property
    def duration(self) -> float:
        return len(self.samples) / self.fps

    def __call__(self, times: np.ndarray) -> np.ndarray:
        """Values (len(times), n_params) at ``times`` (s)."""
        return self._spline(np.clip(np.asarray(times, np.float64), self.start, self.end))
