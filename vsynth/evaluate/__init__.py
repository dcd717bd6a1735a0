"""Objective evaluation of synthesis: trajectory correlation, landmark and pixel RMS errors,
leave-one-out and held-out protocols, baselines, plots and reports (the paper's Figs. 3-4)."""

from vsynth.evaluate.metrics import MOUTH, MouthBasis, correlation, mean_ci, rms_pixels, \
    rms_points

__all__ = ["MOUTH", "MouthBasis", "correlation", "mean_ci", "rms_pixels", "rms_points"]
