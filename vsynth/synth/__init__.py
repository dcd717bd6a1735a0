"""Concatenative synthesis: unit selection, time warping, blending, smoothing, driving modes."""

from vsynth.synth.concatenate import concatenate_units, n_frames_for, smooth
from vsynth.synth.select import Selection, select_units, target_contexts
from vsynth.synth.synthesiser import Synthesiser, SynthesisOptions

__all__ = ["concatenate_units", "n_frames_for", "smooth", "Selection", "select_units",
           "target_contexts", "SynthesisOptions", "Synthesiser"]
