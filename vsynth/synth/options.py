"""The synthesis constants (:class:`SynthesisOptions`), importable without numpy or scipy
so that ``vsynth say --help`` can show the defaults instantly."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

__all__ = ["SynthesisOptions", "SYNTH_MODES", "LEARNED_MODES", "FALLBACK_MODE"]

#: Every ``--mode``: ``auto``, the paper's three driving modes, the learned model, and the
#: blend of unit selection and the learned model.
SYNTH_MODES = ("auto", "shape", "separate", "combined", "learned", "blend")
#: The modes that need the codebook's learned model.
LEARNED_MODES = ("learned", "blend")
#: What ``auto`` means for a codebook that records no choice.
FALLBACK_MODE = "separate"


@dataclass(frozen=True)
class SynthesisOptions:
    """Every synthesis constant, with its default.

    Attributes
    ----------
    mode : str
        One of :data:`SYNTH_MODES`; ``auto`` (the default) is the codebook's recorded
        choice (:meth:`vsynth.synth.Synthesiser.default_mode`).
    n_best : int
        Units blended per target phone (the paper's n).
    context : int
        Context width C (1: triphones, the paper's setting).
    decay : float
        Weight of the i-th context phone is ``decay**(i-1)`` (1: all equal, the paper).
    smoothing : float
        Smoothing-spline roughness penalty, time in frames (0: off); unit selection only
        (the learned model's output windows smooth it).
    centre : bool
        Read every unit relative to its source sentence's mean and add the codebook's
        pooled mean (False: the paper's raw cut-and-join); see
        :func:`vsynth.synth.concatenate.concatenate_units`.
    overlap : float
        Cross-fade half-width at each phone boundary, as a fraction of the shorter
        neighbouring phone (0: hard joins, the paper).
    pose_offset : bool
        With ``centre`` and a ``rest`` frame: place the speech parameters at the mean a
        take with ``rest``'s head pose has in the codebook
        (:func:`vsynth.synth.concatenate.pose_mean`) rather than at the pooled mean, so
        the face's non-speech offsets (head turn, jaw outline) agree with the head it is
        drawn on. Without ``rest`` the pooled mean is used.
    fast_motion : bool
        Add a learned model's fast motion, what its regression averages away
        (:mod:`vsynth.synth.fast_motion`; False: the smooth predicted mean).
    """

    MODES: ClassVar[tuple[str, ...]] = SYNTH_MODES

    mode: str = "auto"
    n_best: int = 10
    context: int = 1
    decay: float = 1.0
    smoothing: float = 0.5
    centre: bool = True
    overlap: float = 0.5
    pose_offset: bool = True
    fast_motion: bool = True

    @classmethod
    def from_record(cls, d: dict) -> SynthesisOptions:
        """Options back from a recorded setting (a codebook's validation choice, with the
        keys of :meth:`vsynth.evaluate.protocol.Setting.describe`: ``n`` is ``n_best``)."""
        return cls(mode=d["mode"], n_best=int(d["n"]), context=int(d["context"]),
                   decay=float(d["decay"]), smoothing=float(d["smoothing"]),
                   centre=bool(d["centre"]), overlap=float(d["overlap"]),
                   pose_offset=bool(d["pose_offset"]))
