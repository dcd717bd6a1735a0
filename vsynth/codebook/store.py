"""The synthesis codebook: sentence trajectories, their phone segmentation, similarity.

Everything is plain arrays. Frames of all sentences are stacked in ``params`` (separate
layout of the face model) and ``combined`` (the combined layout's ``c``, derived from
``params`` by the model: not stored, made when first read after :meth:`Codebook.bind`),
sentence ``i`` owning rows ``offsets[i]:offsets[i+1]``. Phone occurrences ("units") are
listed in sentence order with their sentence, phone id and start / end time (s).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from vsynth.codebook.trajectory import Trajectory
from vsynth.errors import CodebookError
from vsynth.npzfile import load_npz, save_npz

__all__ = ["Codebook", "MODES", "load_codebook", "SILENCE", "AUDIO_MODELS"]

MODES = ("shape", "separate", "combined")
SILENCE = "sil"
FORMAT_VERSION = 1
_KIND = "vsynth.codebook"


@dataclass
class Codebook:
    """Attributes are documented in the module docstring; ``similarity[mode]`` is the phone
    similarity matrix (n_phones, n_phones) of a driving mode, ``phone_map`` maps each phone
    id to the id whose units stand in for it (itself when it occurs in the corpus),
    ``shape_to_appearance`` is eq. 4's ``A`` (n_appearance, n_shape + 1, last column the
    offset), ``sim_info`` records the weights and ν behind each similarity matrix, and
    ``background`` (H, W, 3) uint8 with ``background_params`` (n_params,) is a frame of the
    speaker at rest and its track, into which synthesised faces are composited.
    ``learned`` is the learned synthesis model trained on these sentences, stored as a
    record ``{"header": dict, "arrays": {name: ndarray}}`` (see
    :mod:`vsynth.synth.learned`), or None. ``audio`` holds the audio-driven models the same
    way, by name: ``"audio"`` (hears the recording, needs no transcript) and
    ``"audio_phones"`` (the recording and its aligned phones)."""

    model_id: str
    fps: float
    phone_set: list[str]
    names: list[str]
    offsets: np.ndarray
    params: np.ndarray
    combined: np.ndarray | None
    n_shape: int
    n_appearance: int
    unit_sentence: np.ndarray
    unit_phone: np.ndarray
    unit_start: np.ndarray
    unit_end: np.ndarray
    shape_to_appearance: np.ndarray = None
    similarity: dict = field(default_factory=dict)
    sim_info: dict = field(default_factory=dict)
    phone_map: np.ndarray = None
    settings: dict = field(default_factory=dict)
    background: np.ndarray | None = None
    background_params: np.ndarray | None = None
    learned: dict | None = None
    audio: dict = field(default_factory=dict)
    _traj: dict = field(default_factory=dict, repr=False)
    _model: object = field(default=None, repr=False, compare=False)

    @property
    def n_sentences(self) -> int:
        return len(self.names)

    @property
    def n_units(self) -> int:
        return len(self.unit_phone)

    def phone_id(self, label: str) -> int:
        try:
            return self.phone_set.index(label)
        except ValueError:
            raise CodebookError(f"phone {label!r} is not in the codebook's phone set") from None

    def columns(self, mode: str) -> slice | None:
        """Columns of ``params`` a mode synthesises (None for combined: see ``combined``)."""
        s = 6  # pose (4) + photometric (2), as in vsynth.model.FaceModel
        if mode == "shape":
            return slice(s, s + self.n_shape)
        if mode == "separate":
            return slice(s, s + self.n_shape + self.n_appearance)
        if mode == "combined":
            return None
        raise CodebookError(f"unknown mode {mode!r} (use one of {MODES})")

    def frames(self, mode: str, sentence: int) -> np.ndarray:
        """The per-frame parameters (n_frames, D) of one sentence in one mode."""
        rows = slice(self.offsets[sentence], self.offsets[sentence + 1])
        cols = self.columns(mode)
        if cols is None and self.combined is None:
            if self._model is None:
                raise CodebookError("combined parameters need the model: call "
                                    "codebook.bind(model)")
            self.combined = self._model.to_combined(self.params)[:, 6:].astype(np.float32)
        return self.combined[rows] if cols is None else self.params[rows, cols]

    def bind(self, model) -> Codebook:
        """Check the codebook belongs to ``model``, whose combined parameters the codebook
        then derives when a combined-mode read first needs them (``vsynth say`` in the
        default mode never does: 60 ms of CPU saved at each start)."""
        if model.model_id != self.model_id:
            raise CodebookError(f"codebook belongs to model {self.model_id}, not to "
                                f"{model.model_id}")
        self._model = model
        return self

    def trajectory(self, mode: str, sentence: int) -> Trajectory:
        """The continuous (Hermite) trajectory of one sentence in one mode (cached)."""
        key = (mode, sentence)
        if key not in self._traj:
            self._traj[key] = Trajectory(self.frames(mode, sentence), self.fps)
        return self._traj[key]

    def contexts(self, width: int) -> tuple[np.ndarray, np.ndarray]:
        """Left and right phone contexts of every unit, nearest first.

        Returns
        -------
        left, right : ndarray, shape (n_units, width), int
            Sentence edges and short pauses count as silence.
        """
        sil = self.phone_id(SILENCE)
        ph = self.unit_phone.copy()
        if "sp" in self.phone_set:
            ph[ph == self.phone_id("sp")] = sil
        n = self.n_units
        left = np.full((n, width), sil, np.int64)
        right = np.full((n, width), sil, np.int64)
        idx = np.arange(n)
        for i in range(1, width + 1):
            lj, rj = idx - i, idx + i
            ok_l = (lj >= 0) & (self.unit_sentence[np.clip(lj, 0, n - 1)] == self.unit_sentence)
            ok_r = (rj < n) & (self.unit_sentence[np.clip(rj, 0, n - 1)] == self.unit_sentence)
            left[ok_l, i - 1] = ph[lj[ok_l]]
            right[ok_r, i - 1] = ph[rj[ok_r]]
        return left, right

    def sentence_phones(self, sentence: int) -> list[tuple[str, float, float]]:
        """The phone segmentation ``[(label, start_s, end_s), ...]`` of one sentence."""
        sel = np.nonzero(self.unit_sentence == sentence)[0]
        return [(self.phone_set[self.unit_phone[u]], float(self.unit_start[u]),
                 float(self.unit_end[u])) for u in sel]

    # ---- persistence ----------------------------------------------------------------
    def save(self, path: str | os.PathLike, float16: bool = False) -> None:
        """Write atomically; ``float16`` halves the stored trajectories."""
        dt = np.float16 if float16 else np.float32
        arrays = {"offsets": self.offsets, "params": self.params.astype(dt),
                  "unit_sentence": self.unit_sentence,
                  "unit_phone": self.unit_phone, "unit_start": self.unit_start,
                  "unit_end": self.unit_end, "shape_to_appearance": self.shape_to_appearance,
                  "phone_map": self.phone_map}
        arrays.update({f"similarity_{m}": s for m, s in self.similarity.items()})
        if self.background is not None:
            arrays["background"] = self.background.astype(np.uint8)
            arrays["background_params"] = self.background_params.astype(np.float32)
        header = {"kind": _KIND, "format_version": FORMAT_VERSION, "model_id": self.model_id,
                  "fps": self.fps, "phone_set": self.phone_set, "names": self.names,
                  "n_shape": self.n_shape, "n_appearance": self.n_appearance,
                  "sim_info": self.sim_info, "settings": self.settings}
        if self.learned is not None:
            header["learned"] = dict(self.learned["header"],
                                     arrays=sorted(self.learned["arrays"]))
            arrays.update({_LEARNED + k: v for k, v in self.learned["arrays"].items()})
        if self.audio:
            header["audio_models"] = {}
            for name, rec in sorted(self.audio.items()):
                if name not in AUDIO_MODELS:
                    raise CodebookError(f"unknown audio model {name!r} (use {AUDIO_MODELS})")
                header["audio_models"][name] = dict(rec["header"], arrays=sorted(rec["arrays"]))
                arrays.update({f"{name}__{k}": v for k, v in rec["arrays"].items()})
        save_npz(path, header, arrays)

    def info(self) -> dict:
        present = sorted({self.phone_set[p] for p in self.unit_phone})
        absent = [p for p in self.phone_set if p not in present]
        return {"model_id": self.model_id, "fps": self.fps, "sentences": self.n_sentences,
                "frames": int(self.offsets[-1]), "units": self.n_units,
                "phones_present": len(present), "phones_absent": absent,
                "stand_ins": {self.phone_set[i]: self.phone_set[j]
                              for i, j in enumerate(self.phone_map) if i != j},
                "modes": sorted(self.similarity), "settings": self.settings,
                "learned": None if self.learned is None else _learned_info(self.learned),
                "audio_models": {k: _learned_info(v) for k, v in sorted(self.audio.items())}}


#: Prefix of the learned model's arrays in the file.
_LEARNED = "learned__"
#: The audio-driven models a codebook may hold (their arrays are prefixed ``NAME__``).
AUDIO_MODELS = ("audio", "audio_phones")

_REQUIRED = ("offsets", "params", "unit_sentence", "unit_phone", "unit_start",
             "unit_end", "shape_to_appearance", "phone_map")


def load_codebook(path: str | os.PathLike, model_id: str | None = None) -> Codebook:
    """Load a codebook, optionally checking it belongs to the model ``model_id``.

    Raises
    ------
    CodebookError
        For a missing, corrupt, inconsistent or wrong-version file, or another model's.
    """
    header, a = load_npz(path, _KIND, (FORMAT_VERSION,), CodebookError, _REQUIRED)
    try:
        cb = Codebook(
            model_id=str(header["model_id"]), fps=float(header["fps"]),
            phone_set=list(header["phone_set"]), names=list(header["names"]),
            offsets=a["offsets"].astype(np.int64), params=a["params"].astype(np.float32),
            combined=None, n_shape=int(header["n_shape"]),
            n_appearance=int(header["n_appearance"]),
            unit_sentence=a["unit_sentence"].astype(np.int64),
            unit_phone=a["unit_phone"].astype(np.int64),
            unit_start=a["unit_start"].astype(np.float64),
            unit_end=a["unit_end"].astype(np.float64),
            shape_to_appearance=a["shape_to_appearance"].astype(np.float64),
            similarity={m: a[f"similarity_{m}"].astype(np.float64) for m in MODES
                        if f"similarity_{m}" in a},
            sim_info=dict(header.get("sim_info", {})), phone_map=a["phone_map"].astype(np.int64),
            settings=dict(header.get("settings", {})),
            background=a.get("background"), background_params=a.get("background_params"),
            learned=_learned_record(header.get("learned"), a, path),
            audio=_audio_records(header, a, path))
    except (KeyError, TypeError, ValueError) as e:
        raise CodebookError(f"{path}: inconsistent codebook ({type(e).__name__}: {e})") from e
    n_ph, n_s = len(cb.phone_set), len(cb.names)
    checks = [
        (cb.offsets.shape == (n_s + 1,) and cb.offsets[0] == 0
         and np.all(np.diff(cb.offsets) >= 2), "offsets"),
        (len(cb.params) == cb.offsets[-1], "frame count"),
        (cb.params.shape[1] >= 6 + cb.n_shape + cb.n_appearance, "params width"),
        (len({len(cb.unit_sentence), len(cb.unit_phone), len(cb.unit_start),
              len(cb.unit_end)}) == 1, "unit arrays"),
        (cb.n_units == 0 or (cb.unit_phone.min() >= 0 and cb.unit_phone.max() < n_ph
                             and cb.unit_sentence.min() >= 0
                             and cb.unit_sentence.max() < n_s), "unit indices"),
        (np.all(cb.unit_end >= cb.unit_start), "unit times"),
        (cb.phone_map.shape == (n_ph,) and cb.phone_map.min() >= 0
         and cb.phone_map.max() < n_ph, "phone_map"),
        (all(s.shape == (n_ph, n_ph) for s in cb.similarity.values()), "similarity shape"),
        (np.all(np.isfinite(cb.params)), "finite frames"),
        (cb.background is None or (cb.background.ndim == 3 and cb.background.shape[2] == 3
                                   and cb.background_params is not None
                                   and cb.background_params.shape == cb.params.shape[1:]),
         "background"),
    ]
    bad = [what for ok, what in checks if not ok]
    if bad:
        raise CodebookError(f"{path}: inconsistent codebook: {', '.join(bad)}")
    if model_id is not None and cb.model_id != model_id:
        raise CodebookError(f"{path}: built for model {cb.model_id}, not for model {model_id}; "
                            "rebuild the codebook from tracks made with this model")
    return cb


def _learned_info(rec: dict) -> dict:
    """A short description of a learned-model record (for ``vsynth codebook info``)."""
    h = rec["header"]
    info = h.get("info", {}) if isinstance(h.get("info"), dict) else {}
    choice = info.get("choice", {}) if isinstance(info.get("choice"), dict) else {}
    return {"version": h.get("version"), "config": h.get("config"), "gain": h.get("gain"),
            "closure": h.get("closure"), "default_mode": info.get("default_mode"),
            "trained_on_sentences": len(info.get("trained_on", [])),
            "validation": {"criterion": choice.get("criterion"),
                           "learned": (choice.get("learned") or {}).get("score"),
                           "unit_selection": {k: (choice.get("unit_selection") or {}).get(k)
                                              for k in ("label", "score")},
                           "blend": choice.get("blend")}}


def _audio_records(header: dict, arrays: dict, path) -> dict:
    """The audio-driven models' records by name (empty for a file without any)."""
    h = header.get("audio_models", {})
    if not isinstance(h, dict) or any(k not in AUDIO_MODELS for k in h):
        raise CodebookError(f"{path}: the audio models' header is malformed (names must be "
                            f"among {AUDIO_MODELS})")
    return {k: _learned_record(v, arrays, path, f"{k}__", f"audio model {k!r}")
            for k, v in h.items()}


def _learned_record(h: dict | None, arrays: dict, path, prefix: str = _LEARNED,
                    what: str = "learned model") -> dict | None:
    """A learned model's record from its header ``h`` (None: the file has none) and the
    arrays named ``prefix + name``, checked for presence and finiteness here (the
    synthesis layer checks their shapes)."""
    if h is None:
        return None
    if not isinstance(h, dict) or not isinstance(h.get("arrays"), list):
        raise CodebookError(f"{path}: the {what}'s header is malformed")
    names = [str(n) for n in h["arrays"]]
    missing = [n for n in names if prefix + n not in arrays]
    if missing:
        raise CodebookError(f"{path}: the {what} lacks arrays {missing[:5]}")
    rec = {n: arrays[prefix + n] for n in names}
    bad = [n for n, v in rec.items() if v.dtype.kind not in "iuf" or not np.all(np.isfinite(v))]
    if bad:
        raise CodebookError(f"{path}: the {what} has non-numeric or non-finite "
                            f"arrays {bad[:5]}")
    return {"header": {k: v for k, v in h.items() if k != "arrays"}, "arrays": rec,
            "source": str(path)}
