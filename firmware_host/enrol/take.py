"""One take: a sentence's picture and sound recorded together, on one clock, to files.

:func:`record_take` reads the camera and the microphone side by side for a number of
seconds. Both stamp what they deliver with ``time.monotonic()``; the sound is placed on
the picture's time line by those stamps (sample ``i`` of the microphone at ``t_first +
(i - i_first) / rate``), so the written sound starts with the first frame, whatever the
devices' start-up delays were (the *raw* offset, measured and recorded, not assumed). A
frame the camera dropped is repeated, and samples the microphone lost are silence, so
neither stream slides against the other. :func:`write_take` writes ``NAME.mp4`` (H.264
with the sound as AAC), ``NAME.wav`` (the sound as recorded, 16-bit mono), ``NAME.txt``
(the words) and last ``NAME.take.json`` (what the take measured), each atomically: a
take is complete when its ``.take.json`` exists.
"""

from __future__ import annotations

import json
import time
import wave
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from firmware_host.audio import AudioChunk, Microphone, MicrophoneError
from firmware_host.camera import Camera, CorruptFrame, Frame
from vsynth.npzfile import atomic_path, atomic_write_bytes
from vsynth.video import VideoWriter

__all__ = ["Take", "record_take", "place_sound", "write_take", "write_wav", "take_files",
           "take_done"]


@dataclass
class Take:
    """A recorded take.

    Attributes
    ----------
    frames : list of ndarray, each (H, W, 3) uint8 BGR
        One per frame period from the first frame (drops repeated).
    fps : float
    audio : ndarray, shape (n_samples,), int16
        The sound from the first frame's time on, as long as the picture.
    rate : int
    info : dict
        ``frames``, ``dropped`` (repeated for the camera's drops), ``corrupt``,
        ``audio_lead_ms`` (the microphone's first sample's time minus the first frame's:
        how far apart the two devices started, compensated), ``audio_gaps`` (samples lost),
        ``audio_drift_ms`` (the largest disagreement between a chunk's stamp and its place
        on the sample clock).
    """

    frames: list
    fps: float
    audio: np.ndarray
    rate: int
    info: dict = field(default_factory=dict)


def _decode(frames: list[Frame], n: int) -> tuple[list[np.ndarray], int, int]:
    """``n`` images, frame ``k`` the one of sequence ``seq0 + k`` (a missing or corrupt one
    repeats its predecessor); and the counts repeated for drops and for corruption."""
    by_seq = {f.seq: f for f in frames}
    seq0 = frames[0].seq
    out, dropped, corrupt, last = [], 0, 0, None
    for k in range(n):
        f = by_seq.get(seq0 + k)
        img = None
        if f is not None:
            try:
                img = f.image
            except CorruptFrame:
                corrupt += 1
        elif k:
            dropped += 1
        if img is None:
            img = last if last is not None else np.zeros(
                (frames[0].height, frames[0].width, 3), np.uint8)
        out.append(img)
        last = img
    return out, dropped, corrupt


def place_sound(chunks: list[AudioChunk], t0: float, n_samples: int
                ) -> tuple[np.ndarray, dict]:
    """The microphone's sound from time ``t0`` on, ``n_samples`` long (int16).

    The chunks' sample numbers are put on the clock of the first chunk's stamp; samples
    before the first or after the last chunk, or lost between them, are silence.

    Returns
    -------
    audio : ndarray, shape (n_samples,), int16
    info : dict
        ``audio_lead_ms``, ``audio_gaps``, ``audio_drift_ms`` (see :class:`Take`).
    """
    if not chunks:
        raise MicrophoneError("the microphone delivered no sound during the take")
    rate, first = chunks[0].rate, chunks[0]
    start = first.index + int(round((t0 - first.timestamp) * rate))
    out = np.zeros(n_samples, np.int16)
    gaps, expected, drift = 0, first.index, 0.0
    for c in chunks:
        gaps += max(0, c.index - expected)
        expected = c.index + len(c.samples)
        drift = max(drift, abs(first.timestamp + (c.index - first.index) / rate - c.timestamp))
        a, b = c.index - start, c.index - start + len(c.samples)
        lo, hi = max(a, 0), min(b, n_samples)
        if hi > lo:
            out[lo:hi] = c.samples[lo - a:hi - a]
    return out, {"audio_lead_ms": round((first.timestamp - t0) * 1000, 3),
                 "audio_gaps": int(gaps), "audio_drift_ms": round(drift * 1000, 3)}


def record_take(camera: Camera, mic: Microphone, seconds: float, timeout: float = 2.0,
                on_frame=None) -> Take:
    """Record ``seconds`` of picture and sound; see the module docstring.

    ``on_frame(k, n)`` is called after each frame (a progress bar).

    Raises
    ------
    CameraError, MicrophoneError
        A device that stalls for ``timeout`` seconds or goes away.
    """
    fps = float(camera.fps)
    n = max(1, int(round(seconds * fps)))
    # sound queued before the first frame is kept: place_sound cuts it at the first
    # frame's time, so a late first frame (a loaded box) costs no sound at the start
    chunks: list[AudioChunk] = mic.drain()
    frames: list[Frame] = []
    while True:
        try:
            f = camera.read(timeout)
        except CorruptFrame:
            continue                 # counted; its slot repeats the frame before
        chunks += mic.drain()
        if frames and f.seq - frames[0].seq >= n:
            break
        frames.append(f)
        if on_frame is not None:
            on_frame(len(frames), n)
        if f.seq - frames[0].seq >= n - 1:
            break
    t0 = frames[0].timestamp
    t_end = t0 + n / fps
    deadline = time.monotonic() + timeout
    while not chunks or chunks[-1].timestamp + chunks[-1].duration < t_end:
        try:
            chunks.append(mic.read(max(0.0, deadline - time.monotonic())))
        except MicrophoneError:
            if time.monotonic() >= deadline:
                raise
    images, dropped, corrupt = _decode(frames, n)
    audio, info = place_sound(chunks, t0, int(round(n / fps * mic.rate)))
    info.update(frames=n, dropped=dropped, corrupt=corrupt, fps=fps, rate=mic.rate,
                first_frame_monotonic=t0)
    return Take(images, fps, audio, mic.rate, info)


def write_wav(path: str | Path, audio: np.ndarray, rate: int) -> Path:
    """Write mono int16 ``audio`` (n_samples,) as a WAV file, atomically."""
    tmp, final = atomic_path(path, ".wav")
    try:
        with wave.open(str(tmp), "wb") as w:
            w.setnchannels(1)
            w.setsampwidth(2)
            w.setframerate(int(rate))
            w.writeframes(np.ascontiguousarray(audio, "<i2").tobytes())
        tmp.replace(final)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return final


def take_files(folder: str | Path, name: str) -> dict[str, Path]:
    """The files of take ``name`` in ``folder``: ``video``, ``wav``, ``words``, ``info``."""
    d = Path(folder)
    return {"video": d / f"{name}.mp4", "wav": d / f"{name}.wav", "words": d / f"{name}.txt",
            "info": d / f"{name}.take.json"}


def take_done(folder: str | Path, name: str) -> bool:
    """Whether take ``name`` was written completely (its files all there)."""
    return all(p.is_file() for p in take_files(folder, name).values())


def write_take(take: Take, folder: str | Path, name: str, words: str) -> dict[str, Path]:
    """Write a take's files (see the module docstring); returns them by kind."""
    files = take_files(folder, name)
    files["info"].unlink(missing_ok=True)      # incomplete until rewritten, last
    Path(folder).mkdir(parents=True, exist_ok=True)
    with VideoWriter(files["video"], take.fps, audio=take.audio, sample_rate=take.rate,
                     metadata={"comment": f"vsynth enrolment take: {words}"}) as w:
        for img in take.frames:
            w.write(img)
    write_wav(files["wav"], take.audio, take.rate)
    atomic_write_bytes(files["words"], (words.strip() + "\n").encode())
    atomic_write_bytes(files["info"], json.dumps({"name": name, "words": words.strip(),
                                                  **take.info}, indent=1).encode())
    return files


