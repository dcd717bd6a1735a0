"""Piper neural voices (VITS exported to ONNX, run by onnxruntime), timed by themselves.

:class:`PiperVoiceFile` speaks with a ``.onnx`` voice and its ``.onnx.json``. The model is
loaded with its duration tensor exposed as an extra output (:mod:`vsynth.speech.onnxgraph`,
in memory), so each sentence comes with the samples of every phoneme id it spoke, and the
phones are read from those (:mod:`vsynth.speech.ipa`): the lips follow the voice's own
timing. A voice whose graph has no such tensor is timed by force-aligning its audio with
pocketsphinx instead (``Speech.timing == "alignment"``).

onnxruntime runs with one thread and without graph optimisation: on en_US-joe-medium the
optimisations cost 0.4 s of CPU per load and did not speed up synthesis (measured).
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path

import numpy as np

from vsynth.errors import SpeechError
from vsynth.speech.align import SAMPLE_RATE, align_audio
from vsynth.speech.ipa import id_durations, phones_from_durations
from vsynth.speech.onnxgraph import outputs_of, with_output
from vsynth.speech.segments import Segment
from vsynth.speech.voicebase import (
    NoVoiceError,
    Speech,
    Voice,
    VoiceError,
    close_edges,
    prepare_text,
)

__all__ = ["PiperVoiceFile", "piper_config_path"]

log = logging.getLogger(__name__)

#: The graph operation whose output is each phoneme id's duration in frames (Piper's
#: exports: ``w_ceil = ceil(exp(logw) * length_scale)``).
DURATION_OP = "Ceil"


def piper_config_path(path: Path) -> Path | None:
    """A voice's configuration: ``VOICE.onnx.json`` (Piper's naming) or ``VOICE.json``."""
    return next((c for c in (Path(f"{path}.json"), path.with_suffix(".json"))
                 if c.is_file()), None)


def _session(model: bytes | str, threads: int = 1):
    """An onnxruntime session on the CPU with ``threads`` threads, quiet, unoptimised."""
    import onnxruntime as ort  # here: only a Piper voice needs it

    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_DISABLE_ALL
    so.log_severity_level = 3  # errors only: no warnings about unused initialisers
    return ort.InferenceSession(model, sess_options=so, providers=["CPUExecutionProvider"])


def _with_durations(path: Path) -> tuple[bytes | str, bool]:
    """The model with its duration output exposed, or its path if it has none to expose."""
    data = path.read_bytes()
    try:
        names = outputs_of(data, DURATION_OP)
    except ValueError as e:
        raise VoiceError(f"{path}: cannot load the Piper voice: not an ONNX model ({e})"
                         ) from None
    if len(names) != 1:
        log.info("%s: no single %s tensor to time the phones by (%d); its audio will be "
                 "aligned instead", path, DURATION_OP, len(names))
        return str(path), False
    try:
        return with_output(data, names[0]), True
    except ValueError:  # already an output: a voice patched on disk
        return str(path), True


class PiperVoiceFile(Voice):
    """A Piper neural voice, timed by its own phoneme durations.

    Parameters
    ----------
    path : path-like
        The ``.onnx`` voice; its configuration ``PATH.json`` (Piper's naming) or, failing
        that, the ``.json`` beside it.
    sentence_pause : float
        Silence (s) between sentences (Piper speaks each sentence on its own).
    threads : int
        onnxruntime threads (default 1: one sentence is short, and the CLI's other work
        and other processes want the cores).

    Raises
    ------
    NoVoiceError
        If the ``piper-tts`` package is not installed.
    VoiceError
        If the file or its configuration cannot be loaded.
    """

    def __init__(self, path: str | os.PathLike, sentence_pause: float = 0.25,
                 threads: int = 1):
        try:
            import piper  # here: eSpeak NG alone needs neither piper nor onnxruntime
        except ImportError:
            raise NoVoiceError(f"{path}: Piper voices need the piper-tts package (pip install "
                               "piper-tts); without it use --voice espeak-ng or "
                               "--no-audio") from None
        path = Path(path)
        config = piper_config_path(path)
        if config is None:
            raise VoiceError(f"{path}: a Piper voice needs its configuration {path}.json")
        try:
            cfg = piper.PiperConfig.from_dict(json.loads(config.read_text(encoding="utf-8")))
            model, self.has_durations = _with_durations(path)
            self._voice = piper.PiperVoice(session=_session(model, threads), config=cfg)
        except VoiceError:
            raise
        except Exception as e:  # onnxruntime's errors derive from Exception only
            raise VoiceError(f"{path}: cannot load the Piper voice ({e})") from None
        self._synthesis_config = piper.SynthesisConfig
        self.name = f"piper:{path.name.removesuffix('.onnx')}"
        self.sample_rate = int(cfg.sample_rate)
        self.english = str(cfg.espeak_voice).startswith("en")
        self.sentence_pause = sentence_pause

    def synthesise(self, text: str, rate: float = 1.0) -> Speech:
        sayable, dropped = prepare_text(text, rate, self.english)
        sr = self.sample_rate
        gap = np.zeros(int(self.sentence_pause * sr), np.float32)
        parts: list[np.ndarray] = []
        phones: list[Segment] | None = []
        chunks = self._voice.synthesize(sayable, self._synthesis_config(length_scale=1 / rate),
                                        include_alignments=self.has_durations)
        for chunk in chunks:
            t0 = sum(map(len, parts)) / sr
            if parts:
                parts.append(gap)
                if phones is not None:
                    phones.append(Segment("sp", t0, t0 + len(gap) / sr))
                t0 += len(gap) / sr
            audio = chunk.audio_float_array.astype(np.float32)
            parts.append(audio)
            phones = self._chunk_phones(chunk, len(audio), t0, phones)
        if not parts:
            raise SpeechError(f"the Piper voice produced no audio for {text!r}")
        audio = np.concatenate(parts)
        if phones is not None:
            # sentence edges inside the text are pauses; close_edges makes the ends sil
            segs = close_edges([Segment("sp" if p.label == "sil" else p.label, p.start, p.end)
                                for p in phones])
            return Speech(audio, sr, segs, tuple(dropped), self.name, "voice")
        return Speech(audio, sr, self._aligned(audio, sayable), tuple(dropped), self.name,
                      "alignment")

    def _chunk_phones(self, chunk, n_samples: int, t0: float,
                      phones: list[Segment] | None) -> list[Segment] | None:
        """``phones`` with the sentence's own, or None once a sentence has no timing."""
        if phones is None or chunk.phoneme_id_samples is None:
            return None
        tokens = id_durations(chunk.phonemes, chunk.phoneme_ids, chunk.phoneme_id_samples,
                              self._voice.config.phoneme_id_map)
        if tokens is None or sum(own + pad for _, own, pad in tokens) != n_samples:
            log.warning("%s: the phoneme durations do not match the audio; aligning it "
                        "instead", self.name)
            return None
        return phones + phones_from_durations(tokens, self.sample_rate, t0)

    def _aligned(self, audio: np.ndarray, words: str) -> list[Segment]:
        """Phones from force-aligning the voice's audio (the fallback timing)."""
        from scipy.signal import resample_poly  # here: only the fallback resamples

        sr = self.sample_rate
        phones = align_audio(resample_poly(audio, SAMPLE_RATE, sr).astype(np.float32),
                             SAMPLE_RATE, words)
        end = len(audio) / sr  # the aligner's 10 ms frames may stop short of the last sample
        phones[-1] = Segment(phones[-1].label, phones[-1].start, end)
        return phones
