"""Voices: text -> speech audio and the phones the voice itself placed in it.

A :class:`Voice` turns text into a :class:`Speech`: float32 mono samples, their sample
rate and timed ARPAbet phones that are contiguous and cover the audio, so a face can be
lip-synced to the voice's own timing. :class:`ESpeakVoice` drives eSpeak NG (the library
and data bundled by the ``espeakng-loader`` package, through ``ctypes``); its phoneme
events give every phone's start in the audio. :class:`PiperVoiceFile` speaks with a neural
Piper voice file (``.onnx`` with its ``.onnx.json``; needs the ``piper`` extra); its phones
come from force-aligning its audio with pocketsphinx. :func:`load_voice` picks the voice:
eSpeak NG by default, or a voice file the user supplies.
"""

from __future__ import annotations

import ctypes
import logging
import os
import re
import threading
import unicodedata
from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vsynth.errors import SpeechError
from vsynth.speech.align import SAMPLE_RATE, align_audio
from vsynth.speech.segments import Segment

__all__ = ["Speech", "Voice", "ESpeakVoice", "PiperVoiceFile", "VoiceError", "NoVoiceError",
           "load_voice",
           "espeak_to_arpabet", "phones_from_events", "sayable_words"]

log = logging.getLogger(__name__)


class VoiceError(SpeechError):
    """A voice cannot be used: a voice file that cannot be read, an unknown language."""


class NoVoiceError(VoiceError):
    """No text-to-speech engine is installed or it does not start (bad configuration)."""

    exit_code = 78


@dataclass(frozen=True)
class Speech:
    """Synthesised speech.

    Attributes
    ----------
    audio : ndarray, shape (n_samples,), float32 in [-1, 1]
    sample_rate : int
    phones : list of Segment
        ARPAbet phones and ``sil`` / ``sp``, contiguous from 0 to ``duration``.
    dropped : tuple of str
        Words of the text the voice could not say (left out).
    """

    audio: np.ndarray
    sample_rate: int
    phones: list[Segment]
    dropped: tuple[str, ...] = ()

    @property
    def duration(self) -> float:
        """Length of the audio in seconds."""
        return len(self.audio) / self.sample_rate

    def padded(self, lead: float, tail: float) -> Speech:
        """The speech with at least ``lead`` / ``tail`` seconds of silence at each end.

        Silence the voice already put there counts; the edge ``sil`` phones grow to match.
        """
        ph = self.phones
        have_lead = ph[0].end if ph[0].label == "sil" else 0.0
        have_tail = ph[-1].duration if ph[-1].label == "sil" else 0.0
        n0 = int(round(max(0.0, lead - have_lead) * self.sample_rate))
        n1 = int(round(max(0.0, tail - have_tail) * self.sample_rate))
        d0 = n0 / self.sample_rate
        audio = np.concatenate([np.zeros(n0, np.float32), self.audio,
                                np.zeros(n1, np.float32)])
        out = [Segment(p.label, p.start + d0, p.end + d0) for p in ph]
        out = _merge([Segment("sil", 0.0, d0)] + out
                     + [Segment("sil", out[-1].end, len(audio) / self.sample_rate)])
        return Speech(audio, self.sample_rate, out, self.dropped)


class Voice(ABC):
    """A text-to-speech voice. Subclasses implement :meth:`synthesise`."""

    name = "voice"

    @abstractmethod
    def synthesise(self, text: str, rate: float = 1.0) -> Speech:
        """Speak ``text`` at ``rate`` (1.0 normal, 2.0 twice as fast).

        Raises
        ------
        SpeechError
            If nothing in the text can be said.
        """


# ---- text the voices can say ------------------------------------------------------------
_WORD = re.compile(r"\S+")


def _latin(ch: str) -> bool:
    """True for characters an English voice can read: Latin letters (accents allowed),
    digits, punctuation and symbols; False for letters of other scripts and emoji."""
    if ch.isascii():
        return True
    base = unicodedata.normalize("NFKD", ch)[0]
    if base.isascii():
        return True
    cat = unicodedata.category(base)
    if cat.startswith("L"):
        return unicodedata.name(base, "").startswith("LATIN")
    return cat[0] in "PZN" or cat in ("Sc", "Sm")  # punctuation, spaces, numbers, $ + ...


def sayable_words(text: str) -> tuple[str, list[str]]:
    """Split ``text`` into what an English voice can say and the words it cannot.

    Returns
    -------
    sayable : str
        ``text`` with the unsayable words removed (punctuation and spacing otherwise kept).
    dropped : list of str
        The removed words (any with a letter of a non-Latin script, or an emoji).
    """
    dropped: list[str] = []

    def keep(m: re.Match) -> str:
        w = m.group(0)
        core = w.strip(".,;:!?\"'()[]")
        if core and not all(_latin(c) for c in core):
            dropped.append(core)
            return w.replace(core, "")
        return w

    return _WORD.sub(keep, text), dropped


# ---- eSpeak NG phonemes -> ARPAbet ------------------------------------------------------
#: eSpeak NG's English phoneme mnemonics (stress marks removed) -> ARPAbet phones. Vowels
#: followed by r in one eSpeak phoneme become two phones.
ESPEAK_ARPABET: dict[str, tuple[str, ...]] = {
    # consonants
    "p": ("P",), "b": ("B",), "t": ("T",), "d": ("D",), "k": ("K",), "g": ("G",),
    "f": ("F",), "v": ("V",), "T": ("TH",), "D": ("DH",), "s": ("S",), "z": ("Z",),
    "S": ("SH",), "Z": ("ZH",), "h": ("HH",), "tS": ("CH",), "dZ": ("JH",), "m": ("M",),
    "n": ("N",), "N": ("NG",), "l": ("L",), "r": ("R",), "j": ("Y",), "w": ("W",),
    "t#": ("T",), "d#": ("D",), "t2": ("T",), "?": ("T",), "x": ("K",), "n-": ("N",),
    "m-": ("M",), "l-": ("L",), "r-": ("R",), "l/": ("L",), "W": ("W",), "C": ("HH",),
    # vowels
    "a": ("AE",), "aa": ("AE",), "a#": ("AH",), "A:": ("AA",), "A": ("AA",), "0": ("AA",),
    "O:": ("AO",), "O": ("AO",), "O2": ("AO",), "oU": ("OW",), "o": ("OW",), "OI": ("OY",),
    "@": ("AH",), "@-": ("AH",), "@2": ("AH",), "@5": ("AH",), "V": ("AH",), "3": ("ER",),
    "3:": ("ER",), "E": ("EH",), "e": ("EH",), "eI": ("EY",), "I": ("IH",), "I#": ("IH",),
    "I2": ("IH",), "i": ("IY",), "i:": ("IY",), "U": ("UH",), "u:": ("UW",), "u": ("UW",),
    "aI": ("AY",), "aU": ("AW",), "@L": ("AH", "L"),
    "A@": ("AA", "R"), "O@": ("AO", "R"), "o@": ("AO", "R"), "e@": ("EH", "R"),
    "i@": ("IH", "R"), "i@3": ("IH", "R"), "I@": ("IH", "R"), "U@": ("UH", "R"),
    "aI@": ("AY", "ER"), "aI3": ("AY", "ER"), "aU@": ("AW", "ER"),
}
_STRESS_MARKS = "',%=!"
_MODIFIERS = "#:-/23456"


def espeak_to_arpabet(name: str) -> tuple[str, ...]:
    """ARPAbet phones of one eSpeak NG phoneme name; ``()`` for a pause or a joiner.

    Pauses (``_``, ``_:``, ...) map to ``("sp",)``; the hiatus marker ``;`` to ``()``.
    An unknown name loses its modifier characters until it is known; failing that it is
    read as a neutral vowel (logged).
    """
    n = name.strip().lstrip(_STRESS_MARKS)
    if not n or n == ";":
        return ()
    if n.startswith("_"):
        return ("sp",)
    while n:
        if n in ESPEAK_ARPABET:
            return ESPEAK_ARPABET[n]
        if n[-1] not in _MODIFIERS:
            break
        n = n[:-1]
    log.warning("eSpeak phoneme %r has no ARPAbet mapping; read as AH", name)
    return ("AH",)


def _merge(segments: list[Segment]) -> list[Segment]:
    """Drop empty segments and join neighbouring pauses (``sil`` wins over ``sp``)."""
    out: list[Segment] = []
    for s in segments:
        if s.end - s.start <= 1e-9:
            continue
        if out and s.label in ("sil", "sp") and out[-1].label in ("sil", "sp"):
            lab = "sil" if "sil" in (s.label, out[-1].label) else "sp"
            out[-1] = Segment(lab, out[-1].start, s.end)
        else:
            out.append(s)
    return out


def phones_from_events(events: list[tuple[str, float]], duration: float) -> list[Segment]:
    """Timed ARPAbet phones from eSpeak phoneme events.

    Parameters
    ----------
    events : list of (name, start_s)
        eSpeak phoneme names with their start in the audio, in order.
    duration : float
        Length of the audio (s); the last phone ends there.

    Returns
    -------
    list of Segment
        Contiguous from 0 to ``duration``; leading and trailing pauses are ``sil``, inner
        ones ``sp``. A phoneme that maps to two ARPAbet phones is split 60/40; a joiner
        (``;``) lengthens the phone before it.
    """
    ends = [t for _, t in events[1:]] + [duration]
    segs: list[Segment] = []
    for (name, start), end in zip(events, ends, strict=True):
        start, end = min(start, duration), min(max(end, start), duration)
        ph = espeak_to_arpabet(name)
        if not ph:
            if segs:
                segs[-1] = Segment(segs[-1].label, segs[-1].start, end)
            continue
        cuts = [start, start + 0.6 * (end - start), end] if len(ph) == 2 else [start, end]
        segs += [Segment(p, cuts[i], cuts[i + 1]) for i, p in enumerate(ph)]
    first = segs[0].start if segs else duration
    segs = _merge([Segment("sil", 0.0, first)] + segs + [Segment("sil", segs[-1].end if segs
                                                                 else duration, duration)])
    if segs and segs[0].label == "sp":
        segs[0] = Segment("sil", *segs[0][1:])
    if segs and segs[-1].label == "sp":
        segs[-1] = Segment("sil", *segs[-1][1:])
    return segs


# ---- eSpeak NG through ctypes -----------------------------------------------------------
class _EventId(ctypes.Union):
    _fields_ = [("number", ctypes.c_int), ("name", ctypes.c_char_p),
                ("string", ctypes.c_char * 8)]


class _Event(ctypes.Structure):  # espeak_EVENT of speak_lib.h
    _fields_ = [("type", ctypes.c_int), ("unique_identifier", ctypes.c_uint),
                ("text_position", ctypes.c_int), ("length", ctypes.c_int),
                ("audio_position", ctypes.c_int), ("sample", ctypes.c_int),
                ("user_data", ctypes.c_void_p), ("id", _EventId)]


_CALLBACK = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.POINTER(ctypes.c_short), ctypes.c_int,
                             ctypes.POINTER(_Event))
_EVENT_LIST_END, _EVENT_PHONEME = 0, 7
_OUTPUT_SYNCHRONOUS, _PHONEME_EVENTS, _DONT_EXIT = 2, 0x1, 0x8000  # (else it exits)
_CHARS_UTF8, _ENDPAUSE = 0x1, 0x1000
_RATE, _NORMAL_WPM, _MIN_WPM, _MAX_WPM = 1, 175, 80, 450


class _ESpeakLibrary:
    """The process-wide eSpeak NG library (it keeps global state), used under a lock."""

    _instance: _ESpeakLibrary | None = None
    _lock = threading.Lock()

    def __init__(self):
        try:
            import espeakng_loader
        except ImportError:
            raise NoVoiceError("no text-to-speech voice is available: the espeakng-loader "
                               "package is not installed (pip install espeakng-loader); use "
                               "--no-audio for a silent video") from None
        try:
            self.lib = ctypes.CDLL(espeakng_loader.get_library_path())
            data = espeakng_loader.get_data_path()
        except (OSError, RuntimeError) as e:
            raise NoVoiceError(f"no text-to-speech voice is available: eSpeak NG cannot be "
                               f"loaded ({e}); use --no-audio for a silent video") from None
        self.sample_rate = self.lib.espeak_Initialize(_OUTPUT_SYNCHRONOUS, 0, data.encode(),
                                                      _PHONEME_EVENTS | _DONT_EXIT)
        if self.sample_rate <= 0:
            raise NoVoiceError(f"no text-to-speech voice is available: eSpeak NG did not "
                               f"start with its data at {data}; use --no-audio for a silent "
                               "video")
        self._chunks: list[np.ndarray] = []
        self._events: list[tuple[str, int]] = []
        self._cb = _CALLBACK(self._collect)  # kept referenced: eSpeak calls it later
        self.lib.espeak_SetSynthCallback(self._cb)
        self.lib.espeak_SetVoiceByName.argtypes = [ctypes.c_char_p]
        self.lib.espeak_Synth.argtypes = [ctypes.c_char_p, ctypes.c_size_t, ctypes.c_uint,
                                          ctypes.c_int, ctypes.c_uint, ctypes.c_uint,
                                          ctypes.c_void_p, ctypes.c_void_p]

    @classmethod
    def get(cls) -> _ESpeakLibrary:
        with cls._lock:
            if cls._instance is None:
                cls._instance = cls()
            return cls._instance

    def _collect(self, wav, n, events) -> int:
        if n > 0:
            self._chunks.append(np.ctypeslib.as_array(wav, (n,)).copy())
        i = 0
        while events[i].type != _EVENT_LIST_END:
            e = events[i]
            if e.type == _EVENT_PHONEME:
                name = bytes(e.id.string).split(b"\0", 1)[0].decode("utf-8", "replace")
                self._events.append((name, e.audio_position))
            i += 1
        return 0

    def select(self, language: str) -> None:
        """Switch to the eSpeak NG voice ``language`` (call under the lock)."""
        if self.lib.espeak_SetVoiceByName(language.encode()) != 0:
            raise VoiceError(f"eSpeak NG has no voice {language!r} (try en-us or en)")

    def synth(self, text: str, language: str, wpm: int) -> tuple[np.ndarray, list]:
        """int16 samples and ``[(phoneme, start_ms), ...]`` of ``text``."""
        with self._lock:
            self.select(language)
            self.lib.espeak_SetParameter(_RATE, int(wpm), 0)
            self._chunks, self._events = [], []
            data = text.encode("utf-8")
            err = self.lib.espeak_Synth(data, len(data) + 1, 0, 1, 0, _CHARS_UTF8 | _ENDPAUSE,
                                        None, None)
            if err != 0 or self.lib.espeak_Synchronize() != 0:
                raise SpeechError(f"eSpeak NG failed on {text!r} (error {err})")
            audio = np.concatenate(self._chunks) if self._chunks else np.zeros(0, np.int16)
            return audio, list(self._events)


class ESpeakVoice(Voice):
    """eSpeak NG (formant synthesis, 22.05 kHz), phone timings from its phoneme events.

    Parameters
    ----------
    language : str
        An eSpeak NG voice name (default ``"en-us"``: its phonemes map onto ARPAbet).
    """

    def __init__(self, language: str = "en-us"):
        self.language = language
        self.name = f"espeak-ng:{language}"
        self._lib = _ESpeakLibrary.get()
        with self._lib._lock:
            self._lib.select(language)
        self.sample_rate = self._lib.sample_rate

    def synthesise(self, text: str, rate: float = 1.0) -> Speech:
        sayable, dropped = _check_text(text, rate)
        wpm = int(np.clip(round(_NORMAL_WPM * rate), _MIN_WPM, _MAX_WPM))
        samples, events = self._lib.synth(sayable, self.language, wpm)
        sr = self.sample_rate
        if not len(samples):
            raise SpeechError(f"eSpeak NG produced no audio for {text!r}")
        phones = phones_from_events([(n, ms / 1000.0) for n, ms in events], len(samples) / sr)
        return Speech(samples.astype(np.float32) / 32768.0, sr, phones, tuple(dropped))


def _check_text(text: str, rate: float) -> tuple[str, list[str]]:
    """The sayable part of ``text`` and the dropped words, after checking ``rate``."""
    if not rate > 0:
        raise SpeechError(f"speaking rate must be positive, not {rate}")
    sayable, dropped = sayable_words(text)
    if dropped:
        log.warning("the voice cannot say %d word(s), left out: %s", len(dropped),
                    " ".join(dropped))
    if not re.search(r"\w", sayable):
        raise SpeechError(f"nothing the voice can say in {text!r}"
                          + (f" (dropped: {' '.join(dropped)})" if dropped else ""))
    return sayable, dropped


class PiperVoiceFile(Voice):
    """A Piper neural voice (VITS exported to ONNX); phones from aligning its audio.

    Parameters
    ----------
    path : path-like
        The ``.onnx`` voice; its configuration ``PATH.json`` (Piper's naming) or, failing
        that, the ``.json`` beside it.
    sentence_pause : float
        Silence (s) between sentences (Piper speaks each sentence on its own).

    Raises
    ------
    NoVoiceError
        If the ``piper-tts`` package is not installed.
    VoiceError
        If the file or its configuration cannot be loaded.
    """

    def __init__(self, path: str | os.PathLike, sentence_pause: float = 0.25):
        try:
            import piper
        except ImportError:
            raise NoVoiceError(f"{path}: Piper voices need the piper-tts package (pip install "
                               "'vsynth[piper]'); without it use the built-in eSpeak NG "
                               "voice or --no-audio") from None
        path = Path(path)
        config = next((c for c in (Path(f"{path}.json"), path.with_suffix(".json"))
                       if c.is_file()), None)
        if config is None:
            raise VoiceError(f"{path}: a Piper voice needs its configuration {path}.json")
        try:
            self._voice = piper.PiperVoice.load(path, config)
        except Exception as e:  # onnxruntime's errors derive from Exception only
            raise VoiceError(f"{path}: cannot load the Piper voice ({e})") from None
        self._config = piper.SynthesisConfig
        self.name = f"piper:{path.name}"
        self.sample_rate = int(self._voice.config.sample_rate)
        self.sentence_pause = sentence_pause

    def synthesise(self, text: str, rate: float = 1.0) -> Speech:
        from scipy.signal import resample_poly

        sayable, dropped = _check_text(text, rate)
        gap = np.zeros(int(self.sentence_pause * self.sample_rate), np.float32)
        parts: list[np.ndarray] = []
        for chunk in self._voice.synthesize(sayable, self._config(length_scale=1.0 / rate)):
            parts += [gap] * bool(parts) + [chunk.audio_int16_array.astype(np.float32) / 32768]
        if not parts:
            raise SpeechError(f"the Piper voice produced no audio for {text!r}")
        audio = np.concatenate(parts)
        sr = self.sample_rate
        phones = align_audio(resample_poly(audio, SAMPLE_RATE, sr).astype(np.float32),
                             SAMPLE_RATE, sayable)
        end = len(audio) / sr  # the aligner's 10 ms frames may stop short of the last sample
        phones[-1] = Segment(phones[-1].label, phones[-1].start, end)
        return Speech(audio, sr, phones, tuple(dropped))


def load_voice(path: str | os.PathLike | None = None) -> Voice:
    """The voice to speak with: eSpeak NG by default, or a voice file.

    Parameters
    ----------
    path : path-like, optional
        A Piper voice file (``.onnx``, see :class:`PiperVoiceFile`), or an eSpeak NG
        voice by name (``espeak-ng:en-us``, the default, ``espeak-ng:en``, ...).

    Raises
    ------
    VoiceError
        If no voice is available, or the file is not a voice vsynth can use.
    FileNotFoundError
        If ``path`` does not exist.
    """
    if path is None:
        return ESpeakVoice()
    spec = str(path)
    if spec.startswith("espeak-ng:") or spec.startswith("espeak:"):
        return ESpeakVoice(spec.split(":", 1)[1] or "en-us")
    p = Path(spec)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such voice file")
    try:
        with open(p, "rb") as f:
            f.read(1)
    except OSError as e:
        raise VoiceError(f"{p}: cannot read the voice file ({e.strerror})") from None
    if p.suffix.lower() == ".onnx":
        return PiperVoiceFile(p)
    raise VoiceError(f"{p}: not a voice vsynth can use; supported: Piper voices (.onnx with "
                     "their .onnx.json) and the built-in eSpeak NG voices "
                     "(espeak-ng:LANGUAGE)")
