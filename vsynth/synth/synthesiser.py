"""The synthesiser: phones and durations -> a face-parameter trajectory, in three modes.

- ``shape``: shape parameters are synthesised; appearance follows from eq. 4, ``ba = A bs``.
- ``separate``: shape and appearance are synthesised together (2N-row phone matrices).
- ``combined``: the combined parameters ``c`` are synthesised (eq. 1 gives ``bs``, ``ba``).

Only the face's non-rigid parameters are synthesised; the head pose and photometric values
come from ``rest`` (by default the codebook's background frame), so the head keeps still,
as in the paper's head-mounted recordings, while the face speaks.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from vsynth.codebook import MODES, Codebook
from vsynth.errors import VsynthError
from vsynth.model import FaceModel
from vsynth.synth.concatenate import concatenate_units, pose_mean, smooth
from vsynth.synth.select import Selection, select_units

__all__ = ["Synthesiser", "SynthesisOptions"]


@dataclass(frozen=True)
class SynthesisOptions:
    """Every synthesis constant, with its default.

    Attributes
    ----------
    mode : str
        ``shape``, ``separate`` or ``combined``.
    n_best : int
        Units blended per target phone (the paper's n).
    context : int
        Context width C (1: triphones, the paper's setting).
    decay : float
        Weight of the i-th context phone is ``decay**(i-1)`` (1: all equal, the paper).
    smoothing : float
        Smoothing-spline roughness penalty, time in frames (0: off).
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
    """

    mode: str = "separate"
    n_best: int = 10
    context: int = 1
    decay: float = 1.0
    smoothing: float = 0.5
    centre: bool = True
    overlap: float = 0.5
    pose_offset: bool = True


class Synthesiser:
    """Synthesise face trajectories from timed phones with a model and its codebook."""

    def __init__(self, model: FaceModel, codebook: Codebook):
        self.model = model
        self.codebook = codebook.bind(model)

    def trajectory(self, phones: Sequence[tuple[str, float, float]],
                   options: SynthesisOptions = SynthesisOptions(),
                   rest: np.ndarray | None = None, exclude=frozenset(),
                   selections: Sequence[Selection] | None = None) -> np.ndarray:
        """Parameters (n_frames, n_params), separate layout, at the codebook's frame rate.

        Parameters
        ----------
        phones : sequence of (label, start_s, end_s)
            Contiguous ARPAbet phones (stress-free) with ``sil`` / ``sp`` pauses.
        rest : ndarray, shape (n_params,), optional
            Supplies pose and photometric values (default: the model's mean face).
        exclude : set of int
            Codebook sentences not to use (leave-one-out).
        selections : list of Selection, optional
            One per phone, instead of :func:`select_units` (the evaluation's oracle).
        """
        if options.mode not in MODES:
            raise VsynthError(f"unknown mode {options.mode!r} (use one of {MODES})")
        if not phones:
            raise VsynthError("nothing to synthesise: no phones")
        if options.n_best < 1 or options.context < 0:
            raise VsynthError("n_best must be >= 1 and context >= 0")
        cb, m = self.codebook, self.model
        sel = selections if selections is not None else select_units(
            cb, options.mode, phones, options.n_best, options.context, options.decay, exclude)
        offset = None
        if options.centre and options.pose_offset and rest is not None:
            offset = pose_mean(cb, options.mode, np.asarray(rest)[m.layout["pose"]], exclude)
        raw = smooth(concatenate_units(cb, options.mode, phones, sel, cb.fps,
                                       options.centre, exclude, options.overlap, offset),
                     options.smoothing)
        L = m.layout
        out = np.repeat((m.mean_params() if rest is None else rest)[None].astype(np.float32),
                        len(raw), 0)
        if options.mode == "shape":
            out[:, L["shape"]] = raw
            A = cb.shape_to_appearance
            out[:, L["appearance"]] = raw @ A[:, :-1].T + A[:, -1]
        elif options.mode == "separate":
            out[:, L["shape"].start:L["appearance"].stop] = raw
        else:
            bs, ba = m.combined.to_separate(raw)
            out[:, L["shape"]], out[:, L["appearance"]] = bs, ba
        return out

    def selections(self, phones, options: SynthesisOptions = SynthesisOptions(),
                   exclude=frozenset()):
        """The units chosen for each phone (for inspection and tests)."""
        return select_units(self.codebook, options.mode, phones, options.n_best,
                            options.context, options.decay, exclude)
