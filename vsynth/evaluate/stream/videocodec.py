"""Real video codecs on the same clips: PyAV's libx264, libx265 and libsvtav1.

Each clip is encoded as one group of pictures (one keyframe, ``gop = n_frames``) at
25 fps from ``yuv420p`` (libswscale's BT.601 conversion of the source's BGR frames),
decoded again, and measured on the luma plane, rescaled to full range
(``(Y - 16) * 255 / 219``) so the numbers compare with the model rendering's BT.601 luma.

Rate: the sum of the encoded packet sizes in bit/s at 25 fps, excluding SEI NAL units
(H.264 type 6, HEVC types 39/40: x264 and x265 write their settings string there, some
hundreds of bytes a clip that carry no picture).  Parameter sets and the keyframe count.

A setting's *floor* is the lowest rate it reaches on a clip: its constant-quality control
at the maximum (``crf`` 51 for x264/x265, 63 for SVT-AV1) or average-bitrate mode with a
1 kbit/s target, whichever is lower (x264 reaches lower rates in ABR mode because the
rate control may raise the keyframe's quantiser too).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from fractions import Fraction

import av
import numpy as np

__all__ = ["CodecSetting", "SETTINGS", "encode_clip", "encode_clip_detail", "encode_psnr",
           "source_luma", "stream_bytes"]


@dataclass(frozen=True)
class CodecSetting:
    """One encoder configuration.

    Attributes
    ----------
    name : str
        E.g. ``"x264-veryslow"``.
    encoder, decoder : str
        PyAV codec names.
    options : dict
        Encoder options (preset, tune, ...).
    quality : str
        The constant-quality option swept (``crf``).
    qualities : tuple of int
        Values swept, coarsest first (the first is the maximum).
    kind : str
        ``"offline"`` (a strong, slow preset) or ``"real-time"``.
    nal : str
        ``"h264"``, ``"hevc"`` or ``"av1"`` (which SEI units to leave out of the count).
    """

    name: str
    encoder: str
    decoder: str
    options: dict = field(default_factory=dict)
    quality: str = "crf"
    qualities: tuple = ()
    kind: str = "offline"
    nal: str = "h264"


_X26 = (51, 46, 41, 36, 31, 26)
_AV1 = (63, 56, 49, 42, 35, 28)
_X265 = "log-level=error:info=0"

#: The settings compared: a strong offline preset and a real-time one per encoder.
SETTINGS = {
    "x264-veryslow": CodecSetting("x264-veryslow", "libx264", "h264",
                                  {"preset": "veryslow", "tune": "psnr"}, "crf", _X26),
    "x264-veryfast": CodecSetting("x264-veryfast", "libx264", "h264",
                                  {"preset": "veryfast", "tune": "zerolatency"}, "crf", _X26,
                                  "real-time"),
    "x265-slow": CodecSetting("x265-slow", "libx265", "hevc",
                              {"preset": "slow", "tune": "psnr", "x265-params": _X265},
                              "crf", _X26, nal="hevc"),
    "x265-fast": CodecSetting("x265-fast", "libx265", "hevc",
                              {"preset": "fast", "tune": "zerolatency", "x265-params": _X265},
                              "crf", _X26, "real-time", "hevc"),
    "svtav1-p2": CodecSetting("svtav1-p2", "libsvtav1", "libdav1d", {"preset": "2"}, "crf",
                              _AV1, nal="av1"),
    "svtav1-p10": CodecSetting("svtav1-p10", "libsvtav1", "libdav1d", {"preset": "10"}, "crf",
                               _AV1, "real-time", "av1"),
}


def _annexb_units(data: bytes):
    """``(begin, header, end)`` of each NAL unit of an Annex B byte string: ``begin`` is
    where its start code (3 or 4 bytes) begins, ``header`` its first payload byte."""
    marks = []
    i = 0
    while True:
        j = data.find(b"\x00\x00\x01", i)
        if j < 0:
            break
        marks.append((j - 1 if j > 0 and data[j - 1] == 0 else j, j + 3))
        i = j + 3
    for k, (b, h) in enumerate(marks):
        yield b, h, marks[k + 1][0] if k + 1 < len(marks) else len(data)


def stream_bytes(packets: list[bytes], nal: str) -> int:
    """Bytes of the packets without SEI units (see the module notes)."""
    total = 0
    for p in packets:
        if nal not in ("h264", "hevc") or not (p.startswith(b"\x00\x00\x01")
                                               or p.startswith(b"\x00\x00\x00\x01")):
            total += len(p)
            continue
        keep = len(p)
        for b, h, e in _annexb_units(p):
            if h >= e:
                continue
            t = p[h] & 0x1F if nal == "h264" else (p[h] >> 1) & 0x3F
            if (nal == "h264" and t == 6) or (nal == "hevc" and t in (39, 40)):
                keep -= e - b
        total += keep
    return total


def _to_yuv(frames_bgr: np.ndarray) -> list[av.VideoFrame]:
    out = []
    for i, f in enumerate(frames_bgr):
        vf = av.VideoFrame.from_ndarray(np.ascontiguousarray(f), format="bgr24")
        vf = vf.reformat(format="yuv420p")
        vf.pts = i
        out.append(vf)
    return out


def _luma(vf: av.VideoFrame) -> np.ndarray:
    y = vf.to_ndarray(format="yuv420p")[: vf.height]
    return (y.astype(np.float32) - 16.0) * np.float32(255.0 / 219.0)


def source_luma(frames_bgr: np.ndarray) -> np.ndarray:
    """Full-range luma (n, H, W) float32 of the frames as the encoders receive them."""
    return np.stack([_luma(v) for v in _to_yuv(frames_bgr)])


def encode_clip(frames_bgr: np.ndarray, setting: CodecSetting, quality: int | None = None,
                bit_rate: int | None = None, fps: int = 25) -> tuple[int, np.ndarray]:
    """Encode and decode one clip (see :func:`encode_clip_detail`): ``(bits, decoded)``."""
    bits, y, _ = encode_clip_detail(frames_bgr, setting, quality, bit_rate, fps)
    return bits, y


def _context(setting: CodecSetting, size: tuple[int, int], n: int, quality, bit_rate,
             fps: int) -> av.CodecContext:
    """An encoder for one group of ``n`` pictures of ``size`` (H, W), one keyframe."""
    cc = av.CodecContext.create(setting.encoder, "w")
    cc.height, cc.width = size
    cc.pix_fmt = "yuv420p"
    cc.time_base = Fraction(1, fps)
    cc.framerate = Fraction(fps, 1)
    cc.gop_size = n
    cc.thread_count = 1
    opts = dict(setting.options)
    if bit_rate is not None:
        cc.bit_rate = int(bit_rate)
    elif quality is not None:
        opts[setting.quality] = str(int(quality))
    if setting.encoder == "libx264":
        opts["x264-params"] = f"keyint={n}:min-keyint={n}:scenecut=0"
    elif setting.encoder == "libx265":
        opts["x265-params"] = opts.get("x265-params", "") + f":keyint={n}:min-keyint={n}" \
            ":scenecut=0"
    elif setting.encoder == "libsvtav1":
        opts["svtav1-params"] = f"keyint={n}:scd=0"
    cc.options = opts
    return cc


def encode_psnr(frames, n: int, size: tuple[int, int], setting: CodecSetting,
                quality: int | None = None, bit_rate: int | None = None,
                fps: int = 25) -> tuple[int, np.ndarray]:
    """Encode ``n`` frames streamed one by one (BGR (H, W, 3) uint8 of ``size``) as one
    group of pictures, decode them, and measure each decoded frame's whole-frame PSNR-Y
    against its source as it goes (a long session never sits in memory).

    Returns
    -------
    bits : int
        Coded bits (see :func:`stream_bytes`).
    psnr : ndarray, shape (n,), float64
        Full-range luma PSNR of each frame, dB.
    """
    cc = _context(setting, size, n, quality, bit_rate, fps)
    dec = av.CodecContext.create(setting.decoder, "r")
    dec.thread_count = 1
    src: list[np.ndarray] = []
    psnr: list[float] = []
    bits = 0

    def take(packets):
        nonlocal bits
        data = [bytes(p) for p in packets]
        bits += 8 * stream_bytes(data, setting.nal)
        for p in packets:
            for v in dec.decode(p):
                err = np.mean((_luma(v) - src.pop(0)) ** 2)
                psnr.append(10 * np.log10(255.0 ** 2 / max(float(err), 1e-10)))

    for i, f in enumerate(frames):
        vf = _to_yuv(f[None])[0]
        vf.pts = i
        src.append(_luma(vf))
        take(cc.encode(vf))
    take(cc.encode(None))
    for v in dec.decode(None):
        err = np.mean((_luma(v) - src.pop(0)) ** 2)
        psnr.append(10 * np.log10(255.0 ** 2 / max(float(err), 1e-10)))
    if len(psnr) != n:
        raise RuntimeError(f"{setting.name}: decoded {len(psnr)} of {n} frames")
    return bits, np.array(psnr)


def encode_clip_detail(frames_bgr: np.ndarray, setting: CodecSetting,
                       quality: int | None = None, bit_rate: int | None = None,
                       fps: int = 25) -> tuple[int, np.ndarray, int]:
    """Encode and decode one clip; also the bits of its first packet (the keyframe).

    Parameters
    ----------
    frames_bgr : ndarray, shape (n_frames, H, W, 3), uint8
    setting : CodecSetting
    quality : int, optional
        Value of ``setting.quality`` (constant quality).
    bit_rate : int, optional
        Average-bitrate target in bit/s instead.
    fps : int

    Returns
    -------
    bits : int
        Coded bits (see :func:`stream_bytes`).
    decoded : ndarray, shape (n_frames, H, W), float32
        Full-range luma of the decoded frames.
    key_bits : int
        Bits of the first coded packet (the keyframe, parameter sets included).
    """
    n = len(frames_bgr)
    cc = _context(setting, frames_bgr.shape[1:3], n, quality, bit_rate, fps)
    packets = []
    for vf in _to_yuv(frames_bgr):
        packets += cc.encode(vf)
    packets += cc.encode(None)
    data = [bytes(p) for p in packets]
    dec = av.CodecContext.create(setting.decoder, "r")
    dec.thread_count = 1
    out = []
    for p in packets:
        out += dec.decode(p)
    out += dec.decode(None)
    if len(out) != n:
        raise RuntimeError(f"{setting.name}: decoded {len(out)} of {n} frames")
    return (8 * stream_bytes(data, setting.nal), np.stack([_luma(v) for v in out]),
            8 * stream_bytes(data[:1], setting.nal))
