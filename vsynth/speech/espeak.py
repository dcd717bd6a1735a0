"""The eSpeak NG voice: formant synthesis, timed by its own phoneme events.

:class:`ESpeakVoice` drives eSpeak NG (the library and data bundled by the
``espeakng-loader`` package, through ``ctypes``); its phoneme events give every phone's
start in the audio, and :func:`phones_from_events` maps eSpeak's phoneme names onto
ARPAbet. Many languages, the smallest install; harder to understand than a neural voice.
"""

from __future__ import annotations

import ctypes
import logging
import threading

import numpy as np

from vsynth.errors import SpeechError
from vsynth.speech.segments import Segment
from vsynth.speech.voicebase import (
    NoVoiceError,
    Speech,
    Voice,
    VoiceError,
    close_edges,
    prepare_text,
)

__all__ = ["ESpeakVoice", "ESPEAK_ARPABET", "espeak_to_arpabet", "phones_from_events"]

log = logging.getLogger(__name__)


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
    return close_edges([Segment("sil", 0.0, first)] + segs
                       + [Segment("sil", segs[-1].end if segs else duration, duration)])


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
        sayable, dropped = prepare_text(text, rate, self.language.startswith("en"))
        wpm = int(np.clip(round(_NORMAL_WPM * rate), _MIN_WPM, _MAX_WPM))
        samples, events = self._lib.synth(sayable, self.language, wpm)
        sr = self.sample_rate
        if not len(samples):
            raise SpeechError(f"eSpeak NG produced no audio for {text!r}")
        phones = phones_from_events([(n, ms / 1000.0) for n, ms in events], len(samples) / sr)
        return Speech(samples.astype(np.float32) / 32768.0, sr, phones, tuple(dropped),
                      self.name, "voice")


