"""Measuring a recording's A/V offset from what it holds: a flash in the picture and a
click in the sound made at the same instant (a clapperboard).

:func:`sync_clip` writes such a clip (grey frames, white from ``flash_at`` on; silence, a
1 kHz burst from the same instant), for the mock camera and microphone to play;
:func:`flash_time` and :func:`click_time` find the two onsets in a recording and
:func:`av_offset` subtracts them (positive: the sound is late).

A recording of a clip whose own sound and picture are in sync (a corpus clip the mock
devices played) needs no clapperboard: :func:`source_offset` finds where in the clip the
take's picture and its sound start (the best-matching frames, the peak of the circular
cross-correlation of the sounds) and subtracts those.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vsynth.speech.audio import load_audio
from vsynth.video import VideoWriter, read_frames, video_info

__all__ = ["sync_clip", "flash_time", "click_time", "av_offset", "source_offset"]


def sync_clip(path: str | Path, seconds: float = 3.0, flash_at: float = 1.0,
              fps: float = 25.0, rate: int = 16000, size: tuple[int, int] = (288, 360)
              ) -> Path:
    """Write a click-and-flash clip (H.264 + AAC) to ``path``; ``size`` is (H, W)."""
    n = int(round(seconds * fps))
    audio = np.zeros(int(round(seconds * rate)), np.float32)
    k = int(round(flash_at * rate))
    t = np.arange(len(audio) - k) / rate
    audio[k:] = 0.8 * np.sin(2 * np.pi * 1000 * t) * (t < 0.2)
    with VideoWriter(path, fps, audio=audio, sample_rate=rate) as w:
        for i in range(n):
            w.write(np.full((*size, 3), 230 if i >= flash_at * fps - 1e-9 else 40, np.uint8))
    return Path(path)


def flash_time(frames: np.ndarray, fps: float) -> float:
    """Seconds from the first frame to the first frame brighter than the midpoint of the
    darkest and brightest frames; ``frames`` (n_frames, H, W, 3)."""
    level = np.asarray(frames, np.float32).mean(axis=(1, 2, 3))
    mid = (level.min() + level.max()) / 2
    if level.max() - level.min() < 20:
        raise ValueError("no flash in the picture")
    return float(np.argmax(level > mid)) / fps


def click_time(audio: np.ndarray, rate: int) -> float:
    """Seconds from the first sample to the first one louder than half the loudest;
    ``audio`` (n_samples,)."""
    a = np.abs(np.asarray(audio, np.float32))
    if a.max() <= 0:
        raise ValueError("no click in the sound")
    return float(np.argmax(a > a.max() / 2)) / rate


def av_offset(video: str | Path, sound: str | Path | None = None, rate: int = 16000
              ) -> float:
    """The click's time minus the flash's, in seconds, in a recording (the sound from
    ``sound`` if given, else the video's own)."""
    frames = read_frames(video)
    fps = video_info(video)["fps"] or 25.0
    return click_time(load_audio(sound or video, rate), rate) - flash_time(frames, fps)


def _gray(frames: np.ndarray, size: tuple[int, int] = (45, 36)) -> np.ndarray:
    """Frames (n, H, W, 3) as small float grey images (n, 36, 45), for matching."""
    import cv2  # here: only frame matching needs OpenCV
    return np.stack([cv2.resize(cv2.cvtColor(f, cv2.COLOR_BGR2GRAY), size,
                                interpolation=cv2.INTER_AREA) for f in frames]
                    ).astype(np.float32)


def source_offset(take_video: str | Path, take_sound: str | Path, source: str | Path,
                  rate: int = 16000, match: int | None = None) -> dict:
    """The A/V offset of a take of a looping, in-sync source clip, from what it holds.

    Each of the take's first ``match`` frames (default all, at most the source's length:
    the quiet frames before speech alone are ambiguous) is matched to its nearest source
    frame, and the commonest shift between the two frame numbers says where the take's
    picture starts (source frame ``k``: time ``v = k / fps``); its
    sound's start in the source (``a``) is the peak of the circular cross-correlation of
    the two sounds, each as long as the source's loop. A source event at time ``T`` is at
    ``T - v`` in the take's picture and ``T - a`` in its sound.

    Returns
    -------
    dict
        ``offset_s`` (``v - a``: positive, the sound is late), ``video_start_s`` (``v``),
        ``audio_start_s`` (``a``).
    """
    src, take = read_frames(source), read_frames(take_video)
    fps = video_info(source)["fps"] or 25.0
    n = len(src)
    g_src, g_take = _gray(src), _gray(take[:min(match or n, n)])
    # each take frame's best source frame, as a shift; the commonest shift wins (frames a
    # loaded recorder dropped are repeats, matched to an earlier frame: a minority)
    shifts = [(int(np.argmin(((g_src - g) ** 2).mean(axis=(1, 2)))) - j) % n
              for j, g in enumerate(g_take)]
    v = float(np.bincount(shifts, minlength=n).argmax()) / fps
    loop = int(round(n / fps * rate))
    a_src = np.zeros(loop, np.float32)
    s = load_audio(source, rate)[:loop]
    a_src[:len(s)] = s
    a_take = np.zeros(loop, np.float32)
    t = load_audio(take_sound, rate)[:loop]
    a_take[:len(t)] = t
    xc = np.fft.irfft(np.fft.rfft(a_src) * np.conj(np.fft.rfft(a_take)), loop)
    a = int(np.argmax(xc)) / rate
    # both starts lie on the loop: take the difference nearest zero
    d = (v - a + n / fps / 2) % (n / fps) - n / fps / 2
    return {"offset_s": float(d), "video_start_s": v, "audio_start_s": a}
