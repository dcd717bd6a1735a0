"""``vsynth say``: text (or a recording, or timed phones) -> a talking-face video.

:func:`timed_phones_for` chooses where an :class:`Utterance`'s timing comes from: a voice
speaks the text (by default the neural Piper voice, or eSpeak NG, or another Piper voice)
and the lips follow the voice's own phone timings, a recording is force-aligned to its
transcript, timed phones are read from a file, or (``no_audio``) the duration model times
the text. With a recording and a codebook that has an audio-driven model, the mouth is
driven by the recording's own sound instead (:meth:`Talker.heard`), with its phones when a
transcript is given and no transcript needed otherwise. The :class:`Timing` says which,
and the outputs record it. :class:`Talker` holds a
speaker's model and codebook with its voice-independent machinery (synthesiser, head
motion and blinks from the speaker's own takes, renderer) and turns timed phones into a
parameter trajectory and a video.
"""

from __future__ import annotations

import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from vsynth.codebook import Codebook, load_codebook
from vsynth.errors import UsageError
from vsynth.model import FaceModel, load_model
from vsynth.npzfile import save_npz
from vsynth.paths import default_codebook_path, default_model_path
from vsynth.progress import progress
from vsynth.render import Renderer
from vsynth.render.head import MovingHead
from vsynth.speech import load_audio, text_to_phones, timed_phones
from vsynth.speech.acoustic import RATE, acoustic_frames
from vsynth.speech.spoken import spoken_text
from vsynth.speech.voice import Speech, load_voice
from vsynth.synth import Synthesiser, SynthesisOptions
from vsynth.synth.motion import NonSpeechMotion
from vsynth.video import VideoWriter

__all__ = ["EDGE_SILENCE", "Utterance", "Timing", "timed_phones_for", "heard_phones_for",
           "Talker"]

log = logging.getLogger(__name__)

#: Silence (s) the spoken video starts and ends with, so the face is at rest there.
EDGE_SILENCE = 0.3


@dataclass(frozen=True)
class Utterance:
    """What to say, and where its timing comes from (see :func:`timed_phones_for`).

    Attributes
    ----------
    text : str, optional
        What to say (English; numbers and letters are spelled out).
    transcript : str, optional
        The transcript of ``audio`` (default ``text``).
    audio : path, optional
        A recording to lip-sync to (force-aligned to its transcript, and muxed).
    phones : path, optional
        Timed phones from a TextGrid or HTK ``.lab`` file.
    voice : str, optional
        Default: the neural voice (:data:`vsynth.speech.voice.DEFAULT_VOICE`);
        ``espeak-ng[:LANGUAGE]`` or a Piper ``VOICE.onnx`` (see
        :func:`~vsynth.speech.voice.load_voice`).
    rate : float
        Speaking rate (2 = twice as fast).
    no_audio : bool
        No voice: the duration model times the text, and the video is silent.
    """

    text: str | None = None
    transcript: str | None = None
    audio: str | os.PathLike | None = None
    phones: str | os.PathLike | None = None
    voice: str | None = None
    rate: float = 1.0
    no_audio: bool = False


class Timing(NamedTuple):
    """Timed phones for an utterance, with the audio to mux and where the timing is from.

    Attributes
    ----------
    phones : list of (phone, start_s, end_s)
    audio : ndarray or None
        float32 mono, or None for a silent video.
    sample_rate : int
    voice : str or None
        The voice that spoke the text (None for a recording, a phones file or silence).
    timing_source : str
        ``"voice"`` (the voice's own phone timing), ``"alignment"`` (a forced alignment of
        the voice's audio or of a recording), ``"phones"`` (a phones file) or
        ``"durations"`` (the duration model) or ``"sound"`` (the recording's own sound
        drives the mouth; ``phones`` then holds its alignment, or None without a
        transcript).
    """

    phones: list | None
    audio: np.ndarray | None
    sample_rate: int
    voice: str | None
    timing_source: str

    def provenance(self) -> dict:
        """``{"voice": ..., "timing_source": ...}``, for an output's metadata."""
        return {"voice": self.voice, "timing_source": self.timing_source}


def timed_phones_for(u: Utterance, speech: Speech | None = None) -> Timing:
    """The target phones, the audio to mux and where the timing came from.

    ``speech`` is the voice's speech of ``u.text`` if it was already synthesised
    (:func:`vsynth.pipelines.speech.speak_in_background`); otherwise the voice speaks here.

    Raises
    ------
    UsageError
        For nothing to say, or a voice asked for with a timing of its own (a recording or
        a phones file).
    """
    if (u.voice or u.no_audio) and (u.audio or u.phones):
        raise UsageError("--voice and --no-audio are for spoken text; --audio and --phones "
                         "bring their own timing")
    if u.phones:
        return Timing([tuple(s) for s in timed_phones(u.phones)], None, 16000, None, "phones")
    if u.audio:
        transcript = u.transcript or u.text
        return Timing([tuple(s) for s in timed_phones(u.audio, transcript)],
                      load_audio(u.audio, 16000), 16000, None, "alignment")
    if not u.text or not u.text.strip():
        raise UsageError("nothing to say: give TEXT, --audio or --phones")
    if u.no_audio:
        return Timing([tuple(s) for s in text_to_phones(spoken_text(u.text), rate=u.rate)],
                      None, 16000, None, "durations")
    speech = (speech or load_voice(u.voice).synthesise(u.text, u.rate)).padded(EDGE_SILENCE,
                                                                               EDGE_SILENCE)
    return Timing([tuple(s) for s in speech.phones], speech.audio, speech.sample_rate,
                  speech.voice, speech.timing)


def heard_phones_for(u: Utterance) -> Timing:
    """For the audio-driven mode: the recording's phones (force-aligned to the transcript
    when one is given, else None: the model hears the sound alone), its samples (float32
    mono, 16 kHz) and the rate, with ``timing_source`` ``"sound"``."""
    if u.voice or u.no_audio or u.phones:
        raise UsageError("--voice, --no-audio and --phones do not go with the audio-driven "
                         "mode")
    transcript = u.transcript or u.text
    phones = [tuple(s) for s in timed_phones(u.audio, transcript)] if transcript else None
    return Timing(phones, load_audio(u.audio, RATE), RATE, None, "sound")


class Talker:
    """The ``say`` pipeline with the speaker, voice and motion loaded once.

    Parameters
    ----------
    model : FaceModel
    codebook : Codebook
    options : SynthesisOptions
    still : bool
        No head motion or blinks (the paper's still head).
    size : (height, width), optional
        Video size (default the model's training size).
    """

    def __init__(self, model: FaceModel, codebook: Codebook,
                 options: SynthesisOptions | None = None, still: bool = False, size=None):
        self.model, self.codebook = model, codebook
        self.options = options or SynthesisOptions()
        self.still = still
        self.synthesiser = Synthesiser(model, codebook)
        self.motion = None if still else NonSpeechMotion(model, codebook)
        self.renderer = Renderer(model, size, background=codebook.background)
        self.head = None if still else MovingHead(self.renderer, codebook.background_params)

    @classmethod
    def load(cls, model_path=None, codebook_path=None, options: SynthesisOptions | None = None,
             still: bool = False, size=None) -> Talker:
        """A talker for a model file and a codebook file (default: the bundled speaker)."""
        model = load_model(model_path or default_model_path())
        codebook = load_codebook(codebook_path or default_codebook_path(), model.model_id)
        return cls(model, codebook, options, still, size)

    def trajectory(self, phones, duration: float | None = None, seed: int = 0) -> np.ndarray:
        """Parameters (n_frames, n_params) for timed phones, covering ``duration`` s; the
        head motion and blinks come from the corpus take ``seed`` picks."""
        cb = self.codebook
        traj = self.synthesiser.trajectory(phones, self.options, rest=cb.background_params)
        if duration is not None:  # cover the whole recording
            n = int(np.ceil(duration * cb.fps))
            traj = traj[:n] if len(traj) >= n else np.vstack(
                [traj, np.repeat(traj[-1:], n - len(traj), 0)])
        if self.motion is not None:
            traj = self.motion.apply(traj, cb.background_params[:4], seed)
        return traj

    @property
    def hears(self) -> bool:
        """Whether ``--audio`` drives the mouth from the sound: the codebook has an audio
        model and the mode is ``auto`` (another mode asks for phone-driven synthesis)."""
        return bool(self.codebook.audio) and self.options.mode == "auto"

    def heard(self, audio: np.ndarray, rate: int, phones=None, seed: int = 0) -> np.ndarray:
        """Audio-driven parameters (n_frames, n_params) covering the whole recording
        (``ceil(duration * fps)`` frames), with head motion and blinks as
        :meth:`trajectory`'s.

        Parameters
        ----------
        audio : ndarray, shape (n_samples,)
            Mono samples at ``rate`` (16 kHz).
        phones : sequence of (label, start_s, end_s), optional
            The recording's aligned phones (the model that also reads them is used).
        """
        cb = self.codebook
        n = max(2, int(np.ceil(len(audio) / rate * cb.fps)))
        lm = self.synthesiser.audio_model(phones is not None)
        A = acoustic_frames(audio, rate, lm.config.audio.acoustic)
        traj = self.synthesiser.audio_trajectory(A, n, phones, cb.background_params, lm,
                                                 self.options)
        if self.motion is not None:
            traj = self.motion.apply(traj, cb.background_params[:4], seed)
        return traj

    def write(self, path, trajectory: np.ndarray, audio: np.ndarray | None = None,
              sample_rate: int = 16000, provenance: dict | None = None) -> Path:
        """Render ``trajectory`` to a video at ``path`` with ``audio`` muxed in (AAC);
        ``provenance`` (e.g. :meth:`Timing.provenance`) goes into the file's comment tag."""
        frames = (self.renderer.frames(trajectory) if self.head is None
                  else self.head.frames(trajectory))
        comment = "; ".join(f"{k}={v}" for k, v in (provenance or {}).items() if v)
        with VideoWriter(path, self.codebook.fps, audio=audio, sample_rate=sample_rate,
                         metadata={"comment": f"vsynth say; {comment}"} if comment else None
                         ) as w:
            for frame in progress(frames, total=len(trajectory), desc="rendering",
                                  unit="frame"):
                w.write(frame)
        return Path(path)

    def say(self, utterance: Utterance, out=None, params_out=None, seed: int = 0,
            speech: Speech | None = None) -> np.ndarray:
        """Say ``utterance`` into a video ``out`` and/or a trajectory file ``params_out``
        (``.npz``: ``params`` (n_frames, n_params) float32, the phones, the voice and the
        timing's source); returns the trajectory. A GIF holds no sound: the lips keep the
        voice's timing. ``speech``: the utterance already spoken (see
        :func:`timed_phones_for`)."""
        t0 = time.perf_counter()
        if utterance.audio and self.hears:  # the recording's own sound drives the mouth
            timing = heard_phones_for(utterance)
            traj = self.heard(timing.audio, timing.sample_rate, timing.phones, seed)
        else:
            timing = timed_phones_for(utterance, speech)
            traj = self.trajectory(timing.phones, None if timing.audio is None
                                   else len(timing.audio) / timing.sample_rate, seed)
        phones, audio, rate = timing.phones or [], timing.audio, timing.sample_rate
        t1 = time.perf_counter()
        cb = self.codebook
        log.info("%d phones -> %d frames (%.2f s) in %.0f ms; voice %s, timing from %s",
                 len(phones), len(traj), len(traj) / cb.fps, 1000 * (t1 - t0),
                 timing.voice, timing.timing_source)
        if params_out:
            save_npz(params_out, {"kind": "vsynth.trajectory", "format_version": 1,
                                  "model_id": self.model.model_id, "fps": cb.fps,
                                  "mode": ("audio" if timing.timing_source == "sound"
                                           else self.synthesiser.resolve(self.options).mode),
                                  "still": bool(self.still),
                                  "phones": [list(p) for p in phones],
                                  **timing.provenance()},
                     {"params": traj.astype(np.float32)})
        if out:
            if audio is not None and Path(out).suffix.lower() == ".gif":
                log.info("%s: a GIF has no sound track; the lips keep the voice's timing", out)
                audio = None
            self.write(out, traj, audio, rate, timing.provenance())
            log.info("wrote %s in %.0f ms", Path(out), 1000 * (time.perf_counter() - t1))
        return traj
