"""The synthesiser: phones and durations -> a face-parameter trajectory, in three modes.

- ``shape``: shape parameters are synthesised; appearance follows from eq. 4, ``ba = A bs``.
- ``separate``: shape and appearance are synthesised together (2N-row phone matrices).
- ``combined``: the combined parameters ``c`` are synthesised (eq. 1 gives ``bs``, ``ba``).
- ``learned``: not unit selection: the codebook's learned model predicts ``bs`` and ``ba``
  from a window of phone features (:mod:`vsynth.synth.learned`).
- ``blend``: the weighted mean of unit selection and the learned model (two predictors
  whose errors differ; :meth:`Synthesiser.blend_setting` gives the weight and the
  unit-selection setting the codebook's validation chose).
- audio-driven (:meth:`Synthesiser.audio_trajectory`): the codebook's audio model
  predicts them from the recording's acoustic features, with its phones when it has them.
- ``auto``: the mode the codebook records as best on validation sentences (written with
  its learned model by ``vsynth codebook learn``), with the unit-selection setting (n, C,
  smoothing) validation chose for it; else ``separate``.

Only the face's non-rigid parameters are synthesised; the head pose and photometric values
come from ``rest`` (by default the codebook's background frame), so the head keeps still,
as in the paper's head-mounted recordings, while the face speaks.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from vsynth.codebook import MODES, Codebook
from vsynth.errors import VsynthError
from vsynth.model import FaceModel
from vsynth.synth.concatenate import (
    concatenate_units,
    n_frames_for,
    pooled_mean,
    pose_mean,
    smooth,
)
from vsynth.synth.fast_motion import motion_seed
from vsynth.synth.features import speech_frames
from vsynth.synth.learned import LearnedModel
from vsynth.synth.lips import close_lips, lip_gap
from vsynth.synth.options import FALLBACK_MODE, SYNTH_MODES, SynthesisOptions
from vsynth.synth.select import Selection, select_units

__all__ = ["Synthesiser", "SynthesisOptions", "SYNTH_MODES", "FALLBACK_MODE", "BLEND_WEIGHT"]

#: The learned model's share in ``blend`` for a codebook whose validation chose none.
BLEND_WEIGHT = 0.5


class Synthesiser:
    """Synthesise face trajectories from timed phones with a model and its codebook."""

    def __init__(self, model: FaceModel, codebook: Codebook,
                 learned: LearnedModel | None = None):
        self.model = model
        self.codebook = codebook.bind(model)
        self._learned = learned
        self._audio: dict[str, LearnedModel] = {}

    def audio_model(self, with_phones: bool = False) -> LearnedModel:
        """The codebook's audio-driven model: the one that also reads phones when
        ``with_phones`` and the codebook has it, else the audio-only one.

        Raises
        ------
        VsynthError
            For a codebook without an audio model.
        """
        recs = self.codebook.audio
        name = "audio_phones" if with_phones and "audio_phones" in recs else "audio"
        if name not in recs:
            raise VsynthError("this codebook has no audio-driven model: train one with "
                              "'vsynth codebook learn --audio-dir DIR' (the corpus's videos)")
        if name not in self._audio:
            rec = recs[name]
            self._audio[name] = LearnedModel.from_record(
                rec["header"], rec["arrays"], f"{rec.get('source', 'codebook')} ({name})")
        return self._audio[name]

    def audio_trajectory(self, acoustic: np.ndarray, n_frames: int, phones=None,
                         rest: np.ndarray | None = None, model: LearnedModel | None = None,
                         options: SynthesisOptions = SynthesisOptions()) -> np.ndarray:
        """Parameters (n_frames, n_params) of a recording, audio-driven.

        Parameters
        ----------
        acoustic : ndarray, shape (n_acoustic, n_mels + 3)
            :func:`vsynth.speech.acoustic.acoustic_frames` of the recording.
        n_frames : int
            Video frames to cover.
        phones : sequence of (label, start_s, end_s), optional
            The recording's timed phones (a model that reads them needs them; with them
            the lips close at /p b m/ as the model's validation-chosen closure says).
        rest : ndarray, shape (n_params,), optional
            Pose and photometric values (default: the model's mean face).
        model : LearnedModel, optional
            Default: :meth:`audio_model` (with phones when ``phones`` are given).
        options : SynthesisOptions
            ``centre`` and ``pose_offset`` place the deviations, as for ``learned``.
        """
        lm = model if model is not None else self.audio_model(phones is not None)
        if not lm.hears:
            raise VsynthError("this learned model does not read audio")
        if lm.config.phones and not phones:
            raise VsynthError("this audio model also needs the recording's phones")
        dev = lm.predict(phones if lm.config.phones else None, n_frames, acoustic)
        return self._place(lm, dev, phones, n_frames, options, rest)

    def _place(self, lm: LearnedModel, deviation: np.ndarray, phones, n: int,
               options: SynthesisOptions, rest) -> np.ndarray:
        """Full parameters (n, n_params): a learned model's deviations (n, D) placed at
        the take mean its offset model expects (when it has one and there are phones),
        or the codebook's pose-conditioned mean; lips closed at /p b m/ when the phones
        place them; the model's fast motion added (``options.fast_motion``), following the
        phones' speech and pauses when there are phones; pose and
        photometric values from ``rest``."""
        cb, m = self.codebook, self.model
        L = m.layout
        if lm.n_speech != L["appearance"].stop - L["shape"].start:
            raise VsynthError(f"the learned model predicts {lm.n_speech} speech parameters, "
                              f"the face model has {L['appearance'].stop - 6}")
        if options.centre and options.pose_offset and rest is not None:
            pose = np.asarray(rest, np.float64)[L["pose"]]
            offset = (lm.offset(phones, n, cb.fps, pose) if lm.offset is not None and phones
                      else pose_mean(cb, "separate", pose))
        else:
            offset = pooled_mean(cb, "separate")
        speech = offset + deviation
        if lm.closure["strength"] > 0 and m.shape.n_points == 68 and phones:
            ns = m.n_shape
            gap = lip_gap(m.shape.instance(speech[:, :ns]))
            speech = close_lips(speech, gap, phones, cb.fps, lm.closure_direction,
                                lm.closure["target"], lm.closure["strength"])
        if lm.fast_motion is not None and options.fast_motion:
            active = speech_frames(phones, n, cb.fps) if phones else None
            speech = speech + lm.fast_motion.sample(n, motion_seed(phones, n), active)
        out = np.repeat((m.mean_params() if rest is None else rest)[None].astype(np.float32),
                        n, 0)
        out[:, L["shape"].start:L["appearance"].stop] = speech
        return out

    @property
    def learned(self) -> LearnedModel | None:
        """The learned model (given, or the codebook's), or None."""
        if self._learned is None and self.codebook.learned is not None:
            rec = self.codebook.learned
            self._learned = LearnedModel.from_record(rec["header"], rec["arrays"],
                                                     rec.get("source", "codebook"))
        return self._learned

    def default_mode(self) -> str:
        """What ``auto`` resolves to: the learned model's recorded validation choice, or
        :data:`FALLBACK_MODE`."""
        lm = self.learned
        mode = lm.info.get("default_mode") if lm is not None else None
        return mode if mode in SYNTH_MODES and mode != "auto" else FALLBACK_MODE

    def _recorded(self, key: str) -> dict | None:
        """Part ``key`` of the validation choice the learned model records, or None."""
        lm = self.learned
        return (lm.info.get("choice") or {}).get(key) if lm is not None else None

    def _recorded_units(self) -> SynthesisOptions | None:
        """The unit-selection setting the codebook's validation chose, or None."""
        d = self._recorded("unit_selection")
        return SynthesisOptions.from_record(d) if d and d.get("mode") in MODES else None

    def resolve(self, options: SynthesisOptions) -> SynthesisOptions:
        """``auto`` made concrete: the recorded default mode, and for a unit-selection
        default the recorded setting itself (what validation scored). Other modes are
        returned as they are."""
        if options.mode != "auto":
            return options
        mode, units = self.default_mode(), self._recorded_units()
        if units is not None and units.mode == mode:
            return units
        return replace(options, mode=mode)

    def blend_setting(self, options: SynthesisOptions = SynthesisOptions()
                      ) -> tuple[SynthesisOptions, float]:
        """The unit-selection setting and the learned model's weight of ``blend``: the
        codebook's validation choice, else ``options`` in :data:`FALLBACK_MODE` and
        :data:`BLEND_WEIGHT`."""
        units = self._recorded_units() or replace(options, mode=FALLBACK_MODE)
        blend = self._recorded("blend")
        return units, float(blend["weight"]) if blend else BLEND_WEIGHT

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
        if options.mode not in SYNTH_MODES:
            raise VsynthError(f"unknown mode {options.mode!r} (use one of {SYNTH_MODES})")
        if not phones:
            raise VsynthError("nothing to synthesise: no phones")
        options = self.resolve(options)
        if options.mode == "learned":
            return self._learned_trajectory(phones, options, rest, exclude)
        if options.mode == "blend":
            units, w = self.blend_setting(options)
            out = self._learned_trajectory(phones, units, rest, exclude)
            out[:, 6:] *= w
            out[:, 6:] += (1 - w) * self.trajectory(phones, units, rest, exclude)[:, 6:]
            return out
        if options.n_best < 1 or options.context < 0:
            raise VsynthError("n_best must be >= 1 and context >= 0")
        cb, m = self.codebook, self.model
        sel = selections if selections is not None else select_units(
            cb, options.mode, phones, options.n_best, options.context, options.decay, exclude)
        offset = None
        if options.centre and options.pose_offset and rest is not None:
            offset = pose_mean(cb, options.mode, np.asarray(rest)[m.layout["pose"]], exclude)
        raw = smooth(concatenate_units(cb, phones, sel, cb.fps, options, exclude, offset),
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

    def _learned_trajectory(self, phones, options: SynthesisOptions, rest, exclude
                            ) -> np.ndarray:
        """The learned mode: predicted deviations placed at the take mean the model's offset
        model expects for ``rest``'s head pose and these phones (or the codebook's
        pose-conditioned mean), lips closed at /p b m/ as the model's validation-chosen
        closure says."""
        lm = self.learned
        if lm is None:
            raise VsynthError("this codebook has no learned model: train one with 'vsynth "
                              "codebook learn', or choose another --mode")
        if exclude:
            raise VsynthError("the learned model was trained on every codebook sentence; "
                              "it cannot leave sentences out (evaluate it held-out)")
        n = n_frames_for(phones, self.codebook.fps)
        return self._place(lm, lm.predict(phones, n), phones, n, options, rest)

    def selections(self, phones, options: SynthesisOptions = SynthesisOptions(),
                   exclude=frozenset()):
        """The units chosen for each phone (for inspection and tests)."""
        return select_units(self.codebook, options.mode, phones, options.n_best,
                            options.context, options.decay, exclude)
