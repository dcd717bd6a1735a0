"""Calibrating a speaker: choose frames, propose landmarks, write them for review.

The paper hand-labels 100 frames; here dlib's 68-point predictor proposes the labels, written
as ``.pts`` beside each frame's PNG so a person can correct any of them before the model is
built from the folder.
"""

from vsynth.calibrate.corpus import label_videos
from vsynth.calibrate.label import DlibLabeller
from vsynth.calibrate.select import select_frames
from vsynth.calibrate.store import draw_landmarks, montage, read_labelled, write_labelled

__all__ = ["label_videos", "DlibLabeller", "select_frames", "draw_landmarks", "montage",
           "read_labelled", "write_labelled"]
