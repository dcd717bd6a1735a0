"""The synthesis codebook: Hermite trajectories, phone units, phoneme similarity (eqs. 2-3)."""

from vsynth.codebook.build import Sentence, add_sentences, build_codebook
from vsynth.codebook.similarity import phone_matrices, similarity_matrix, stand_ins
from vsynth.codebook.store import MODES, SILENCE, Codebook, load_codebook
from vsynth.codebook.trajectory import Trajectory, frame_times

__all__ = ["Sentence", "add_sentences", "build_codebook", "phone_matrices",
           "similarity_matrix", "stand_ins", "MODES", "SILENCE", "Codebook", "load_codebook",
           "Trajectory", "frame_times"]
