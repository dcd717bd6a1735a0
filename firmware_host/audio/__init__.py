"""Microphones: ``open_microphone(url)`` for ALSA devices, sound files and the mock.

=======================================  ==================================================
``alsa://hw:1,0?rate=16000``             an ALSA capture device, e.g. a UVC camera's USB
                                         audio (PyAV's ALSA input)
``file://clip.wav?loop=1``               a sound file, paced
``mock://?clips=DIR&n=1&first=0``        the sound of the clips the mock camera of the
                                         same ``clips``/``first``/``n`` shows, in sync
=======================================  ==================================================

Every microphone returns the next :class:`AudioChunk` from :meth:`Microphone.read`, stamped
with ``time.monotonic()`` like camera frames; device errors derive from ``OSError``. Sound
is recorded beside the picture (:mod:`firmware_host.enrol`); it is never sent on the link.
"""

from __future__ import annotations

from firmware_host.audio.alsa import AlsaMicrophone
from firmware_host.audio.base import (
    AudioChunk,
    Microphone,
    MicrophoneError,
    MicrophoneGone,
    MicrophoneMissing,
    MicrophoneTimeout,
)
from firmware_host.audio.filemic import FileMicrophone
from firmware_host.audio.mock import MockMicrophone
from firmware_host.urls import Registry

__all__ = ["open_microphone", "MICROPHONES", "AudioChunk", "Microphone", "MicrophoneError",
           "MicrophoneGone", "MicrophoneMissing", "MicrophoneTimeout"]

#: URL scheme -> microphone class (a bad microphone URL is a ``ValueError``).
MICROPHONES = Registry("microphone", ValueError,
                       {"alsa": AlsaMicrophone, "file": FileMicrophone,
                        "mock": MockMicrophone})


def open_microphone(url: str) -> Microphone:
    """Open the microphone named by ``url`` (see the module docstring).

    Raises
    ------
    MicrophoneMissing
        The device (or file, or clips folder) is not there.
    ValueError
        A malformed URL or an unknown option (named).
    """
    cls, u = MICROPHONES.check(url)
    return cls(u)
