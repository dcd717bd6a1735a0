"""Reading and writing video files (PyAV): frames are ``(H, W, 3)`` uint8 BGR arrays.

BGR matches OpenCV, which does the image processing everywhere else.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from fractions import Fraction
from pathlib import Path

import av
import numpy as np

from vsynth.errors import UsageError, VideoError, missing_file
from vsynth.npzfile import atomic_path

__all__ = ["read_frames", "read_clip", "stream_clip", "clip_fps", "iter_frames", "video_info",
           "VideoWriter", "write_video", "encode_picture", "decode_picture", "CONTAINERS"]

#: Output containers by file extension: (PyAV format, video codec, pixel format, audio
#: codec or None). H.264 in MP4/MOV/MKV plays everywhere; WebM is VP9 (+ Opus); GIF uses
#: a fixed 256-colour palette and holds no audio.
CONTAINERS = {
    ".mp4": ("mp4", "libx264", "yuv420p", "aac"),
    ".mov": ("mov", "libx264", "yuv420p", "aac"),
    ".mkv": ("matroska", "libx264", "yuv420p", "aac"),
    ".webm": ("webm", "libvpx-vp9", "yuv420p", "libopus"),
    ".gif": ("gif", "gif", "rgb8", None),
}


@contextmanager
def _video_stream(path: str | os.PathLike):
    """``(container, first video stream)`` of a video file; decoding errors inside the
    block become :class:`VideoError` naming the file."""
    path = Path(path)
    if not path.is_file():
        raise missing_file(path, VideoError)
    try:
        with av.open(str(path)) as c:
            if not c.streams.video:
                raise VideoError(f"{path}: no video stream")
            yield c, c.streams.video[0]
    except av.error.FFmpegError as e:
        raise VideoError(f"{path}: cannot decode video ({e})") from e


def iter_frames(path: str | os.PathLike) -> Iterator[np.ndarray]:
    """Yield the frames of a video file in order.

    Yields
    ------
    frame : ndarray, shape (H, W, 3), uint8, BGR, C-contiguous

    Raises
    ------
    VideoError
        If the file is missing, is not a video, or its stream is corrupt.
    """
    with _video_stream(path) as (c, stream):
        stream.thread_type = "AUTO"
        for frame in c.decode(stream):
            yield np.ascontiguousarray(frame.to_ndarray(format="bgr24"))


def read_frames(path: str | os.PathLike, min_frames: int = 1) -> np.ndarray:
    """Read every frame of a video.

    Returns
    -------
    frames : ndarray, shape (n_frames, H, W, 3), uint8, BGR

    Raises
    ------
    VideoError
        As :func:`iter_frames`, or if fewer than ``min_frames`` frames decode.
    """
    frames = list(iter_frames(path))
    if len(frames) < min_frames:
        raise VideoError(f"{path}: only {len(frames)} frames decoded (need {min_frames})")
    return np.stack(frames)


def read_clip(path: str | os.PathLike, min_frames: int = 1) -> tuple[np.ndarray, float]:
    """Decode every frame of a clip to track, refusing a corrupt or truncated stream.

    Returns
    -------
    frames : ndarray, shape (n_frames, H, W, 3), uint8, BGR
    fps : float

    Raises
    ------
    VideoError
        Naming the file, when decoding fails, when frames are missing (a gap in the
        presentation timestamps, where a corrupt stretch was skipped), or when fewer than
        ``min_frames`` frames decode (a truncated file).
    """
    path = Path(path)
    frames, pts = [], []
    with _video_stream(path) as (c, s):
        fps = float(s.average_rate or s.guessed_rate or 25)
        tb = float(s.time_base) if s.time_base else None
        for fr in c.decode(s):
            frames.append(np.ascontiguousarray(fr.to_ndarray(format="bgr24")))
            pts.append(fr.pts)
    if not frames:
        raise VideoError(f"{path}: no frames decoded")
    if tb and all(p is not None for p in pts) and len(pts) > 1:
        d = np.diff(np.array(pts, np.float64)) * tb * fps
        bad = np.flatnonzero((d > 1.5) | (d <= 0))
        if len(bad):
            i = int(bad[0])
            raise VideoError(f"{path}: corrupt stream: frames missing or out of order after "
                             f"frame {i} (t = {pts[i] * tb:.2f} s, next frame "
                             f"{d[i]:.1f} frame periods later)")
    if len(frames) < max(1, min_frames):
        raise VideoError(f"{path}: truncated or empty stream: {len(frames)} frames decoded, "
                         f"expected at least {min_frames}")
    return np.stack(frames), fps


def clip_fps(path: str | os.PathLike) -> float:
    """A clip's frame rate, as :func:`read_clip` reads it."""
    with _video_stream(path) as (_, s):
        return float(s.average_rate or s.guessed_rate or 25)


def stream_clip(path: str | os.PathLike, min_frames: int = 1) -> Iterator[np.ndarray]:
    """:func:`read_clip`'s frames one at a time, checked as they are decoded, so a whole
    clip is never held (tracking an hour of video holds one frame, not 28 GB).

    Yields
    ------
    frame : ndarray, shape (H, W, 3), uint8, BGR, C-contiguous

    Raises
    ------
    VideoError
        As :func:`read_clip`, when the gap or the shortfall is reached (frames already
        yielded stay yielded: the caller keeps nothing it made of a clip that failed).
    """
    path = Path(path)
    n, prev = 0, None
    with _video_stream(path) as (c, s):
        fps = float(s.average_rate or s.guessed_rate or 25)
        tb = float(s.time_base) if s.time_base else None
        for fr in c.decode(s):
            if tb and prev is not None and fr.pts is not None:
                d = (fr.pts - prev) * tb * fps
                if d > 1.5 or d <= 0:
                    raise VideoError(f"{path}: corrupt stream: frames missing or out of order "
                                     f"after frame {n - 1} (t = {prev * tb:.2f} s, next frame "
                                     f"{d:.1f} frame periods later)")
            prev = fr.pts
            n += 1
            yield np.ascontiguousarray(fr.to_ndarray(format="bgr24"))
    if not n:
        raise VideoError(f"{path}: no frames decoded")
    if n < max(1, min_frames):
        raise VideoError(f"{path}: truncated or empty stream: {n} frames decoded, "
                         f"expected at least {min_frames}")


def video_info(path: str | os.PathLike) -> dict:
    """Return ``{"width", "height", "fps", "frames"}`` from the container (frames may be 0)."""
    try:
        with av.open(str(path)) as c:
            s = c.streams.video[0]
            return {"width": s.codec_context.width, "height": s.codec_context.height,
                    "fps": float(s.average_rate or s.guessed_rate or 25), "frames": s.frames}
    except (av.error.FFmpegError, IndexError) as e:
        raise VideoError(f"{path}: cannot read video header ({e})") from e


class VideoWriter:
    """Write frames to a video file, optionally with audio; the extension picks the
    container and codecs (:data:`CONTAINERS`; H.264 yuv420p MP4 is browser-playable).

    The file is written to a temporary name and renamed into place on :meth:`close`, so a
    crash never leaves a half-written video under the final name.

    Parameters
    ----------
    path : path-like
    fps : float
    crf : int
        x264 constant rate factor (lower is better quality; VP9 gets ``crf + 11``).
    audio : ndarray, shape (n_samples,) or (n_samples, n_channels), optional
        float32 in [-1, 1] or int16; muxed as AAC (Opus in WebM).
    sample_rate : int
    fragmented : bool
        MP4/MOV only: write a fragmented file (an empty ``moov``, then one fragment per
        keyframe, a keyframe every half second, flushed to disk as it is written), which
        stays readable up to its last fragment if the process is killed: recordings.
    metadata : dict of str, optional
        Container tags (``{"comment": ...}``: how the video was made).

    Raises
    ------
    VideoError
        For an extension not in :data:`CONTAINERS`.
    UsageError
        For audio with a container that cannot hold it (GIF).
    """

    def __init__(self, path, fps: float = 25.0, crf: int = 20, preset: str = "veryfast",
                 audio: np.ndarray | None = None, sample_rate: int = 16000,
                 fragmented: bool = False, metadata: dict[str, str] | None = None):
        suffix = Path(path).suffix.lower()
        if suffix not in CONTAINERS:
            raise VideoError(f"{path}: cannot write {suffix or 'a file without extension'}"
                             f" (video formats: {', '.join(CONTAINERS)})")
        fmt, self._codec, self._pix, self._acodec = CONTAINERS[suffix]
        if audio is not None and self._acodec is None:
            raise UsageError(f"{path}: {suffix} holds no audio; use .mp4, .mkv or .webm")
        self._opts = {"libx264": {"crf": str(crf), "preset": preset},
                      "libvpx-vp9": {"crf": str(crf + 11), "b": "0", "deadline": "realtime",
                                     "cpu-used": "8", "row-mt": "1"}}.get(self._codec, {})
        self._tmp, self._final = atomic_path(path, suffix)
        self._fps = Fraction(fps).limit_denominator(1001)
        container = {}
        if fragmented:
            if fmt not in ("mp4", "mov"):
                raise VideoError(f"{path}: only .mp4 and .mov can be written fragmented")
            # no encoder look-ahead and a short GOP: each fragment is at most half a second
            self._opts.update(tune="zerolatency", g=str(max(1, round(fps / 2))))
            container = {"movflags": "frag_keyframe+empty_moov+default_base_moof",
                         "flush_packets": "1"}
        self._fragmented = fragmented
        try:
            self._c = av.open(str(self._tmp), mode="w", format=fmt, options=container)
        except BaseException:
            self._tmp.unlink(missing_ok=True)
            raise
        self._c.metadata.update(metadata or {})
        self._v = None
        self._audio, self._rate = audio, sample_rate
        self.n_frames = 0

    def write(self, frame: np.ndarray) -> None:
        """Append one ``(H, W, 3)`` uint8 BGR frame (H and W even)."""
        if self._v is None:
            h, w = frame.shape[:2]
            self._v = self._c.add_stream(self._codec, rate=self._fps, options=self._opts)
            self._v.width, self._v.height, self._v.pix_fmt = w - w % 2, h - h % 2, self._pix
            if self._audio is not None:  # every stream must exist before the first mux
                self._a = self._c.add_stream(self._acodec, rate=self._stream_rate(),
                                             layout=self._layout())
        vf = av.VideoFrame.from_ndarray(
            np.ascontiguousarray(frame[: self._v.height, : self._v.width]), format="bgr24")
        for pkt in self._v.encode(vf):
            self._c.mux(pkt)
        self.n_frames += 1

    def _stream_rate(self) -> int:
        """Opus codes 8, 12, 16, 24 or 48 kHz only; other rates are resampled to 48 kHz."""
        if self._acodec == "libopus" and self._rate not in (8000, 12000, 16000, 24000, 48000):
            return 48000
        return self._rate

    def _layout(self) -> str:
        return "mono" if np.ndim(self._audio) == 1 or np.shape(self._audio)[1] == 1 else "stereo"

    def _mux_audio(self) -> None:
        a = np.asarray(self._audio)
        if a.dtype != np.int16:
            a = (np.clip(a, -1, 1) * 32767).astype(np.int16)
        if a.ndim == 1:
            a = a[:, None]
        layout, s = self._layout(), self._a
        resample = None
        if self._stream_rate() != self._rate:
            resample = av.AudioResampler(format="s16", layout=layout, rate=self._stream_rate())
        chunk = 1024
        for i in range(0, len(a) + chunk, chunk):
            if i < len(a):
                part = np.ascontiguousarray(a[i:i + chunk].T.reshape(1, -1))
                af = av.AudioFrame.from_ndarray(part, format="s16", layout=layout)
                af.sample_rate = self._rate
                af.pts = i
            else:  # flush the resampler
                af = None
                if resample is None:
                    break
            for f in resample.resample(af) if resample is not None else [af]:
                for pkt in s.encode(f):
                    self._c.mux(pkt)
        for pkt in s.encode(None):
            self._c.mux(pkt)

    def close(self) -> Path:
        """Flush, close and move the file into place; returns the final path."""
        try:
            if self._v is None:
                raise VideoError(f"{self._final}: no frames were written")
            if self._audio is not None:
                self._mux_audio()
            for pkt in self._v.encode(None):
                self._c.mux(pkt)
            self._c.close()
            os.replace(self._tmp, self._final)
        except BaseException:
            if self._fragmented:    # readable up to its last fragment: keep it to recover
                self.abandon()
            else:
                self.abort()
            raise
        return self._final

    def abort(self) -> None:
        """Close and delete the temporary file."""
        try:
            self._c.close()
        finally:
            self._tmp.unlink(missing_ok=True)

    def abandon(self) -> Path:
        """Stop writing after a failure (a full disk), keeping the temporary file: a
        fragmented video stays readable up to its last whole fragment. Returns its path."""
        try:
            self._c.close()
        except (av.error.FFmpegError, OSError):
            pass                    # the failure that brought us here, again
        return self._tmp

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:
            self.abort()


def write_video(path, frames, fps: float = 25.0, **kw) -> Path:
    """Write an iterable of BGR frames to a video file; see :class:`VideoWriter`."""
    with VideoWriter(path, fps, **kw) as w:
        for f in frames:
            w.write(f)
    return Path(path)


def encode_picture(image: np.ndarray, crf: int, preset: int = 4) -> bytes:
    """``image`` (H, W, 3) uint8 BGR as one AV1 intra frame (SVT-AV1, raw OBUs, no
    container): a still picture in about a quarter fewer bytes than WebP at the same
    PSNR-Y. ``crf`` 0-63, higher for fewer bytes. One thread, intra only: 11-17 MB and
    about 70 ms for 360x288 at ``preset`` 4."""
    os.environ.setdefault("SVT_LOG", "1")       # errors only: else a banner on stderr
    h, w = image.shape[:2]
    cc = av.CodecContext.create("libsvtav1", "w")
    cc.width, cc.height, cc.pix_fmt = w, h, "yuv420p"
    cc.time_base = Fraction(1, 25)
    cc.options = {"crf": str(int(crf)), "preset": str(int(preset)),
                  "svtav1-params": "lp=1:keyint=1"}
    frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image, np.uint8), format="bgr24")
    return b"".join(bytes(p) for p in cc.encode(frame.reformat(format="yuv420p"))
                    + cc.encode(None))


def decode_picture(data: bytes, max_pixels: int) -> np.ndarray:
    """The picture of :func:`encode_picture`'s bytes, (H, W, 3) uint8 BGR.

    Raises
    ------
    VideoError
        If ``data`` is not an AV1 picture, or its sequence header declares more than
        ``max_pixels`` (checked before anything is decoded).
    """
    cc = av.CodecContext.create("libdav1d", "r")
    try:
        packets = cc.parse(bytes(data))
        if cc.width * cc.height > max_pixels:
            raise VideoError(f"an AV1 picture of {cc.width}x{cc.height} (at most "
                             f"{max_pixels} pixels)")
        cc.options = {"max_pixels": str(int(max_pixels))}   # dav1d's own bound as well
        frames = [f for p in packets for f in cc.decode(p)] + list(cc.decode(None))
    except av.error.FFmpegError as e:
        raise VideoError(f"not an AV1 picture ({e})") from e
    if not frames:
        raise VideoError("not an AV1 picture (nothing decoded)")
    return np.ascontiguousarray(frames[0].to_ndarray(format="bgr24"))
