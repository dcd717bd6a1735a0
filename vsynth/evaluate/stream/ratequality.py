"""The parameter stream's rate against its quality loss, measured on real tracks.

For each clip (a track of the speaker and its source video) and each codec table:

* **payload rate**: range-coded bytes (the FRAMES data) in bit/s at the table's frame
  rate, coded in bundles as the capture box sends them;
* **wire rate**: every packet the :class:`~vsynth.codec.Packetiser` emits (HELLO, FRAMES with
  their msgpack headers) after COBS + CRC-16 framing and the delimiter, bit/s;
* **PSNR loss**: face-region PSNR (luma, against the source video) of the rendering of
  the unquantised parameters minus that of the decoded parameters, in dB; the face
  region is the model's coverage at the unquantised shape, frame by frame.  Also
  reported: the PSNR of the decoded rendering against the unquantised rendering in the
  same region (``psnr_vs_unquantised_db``);
* **added landmark error**: RMS distance (px) between the landmarks of the decoded and
  the unquantised parameters;
* **mouth motion** of the decoded rendering against the source video in the clip's mouth
  box (:mod:`vsynth.evaluate.stream.metrics`), as for the video codecs.

Renderings composite the face over the clip's first source frame (the receiver's
background frame of the speaker, sent once; not counted in the rate).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vsynth.codec import (
    Depacketiser,
    FramesEvent,
    Packetiser,
    PlayoutBuffer,
    PlayoutState,
    StreamCoding,
    encode_track,
    frame,
)
from vsynth.evaluate.stream.metrics import (
    box_psnr,
    face_box,
    mask_psnr,
    motion_summary,
    mouth_box,
    mouth_motion,
)
from vsynth.model import FaceModel
from vsynth.render import Renderer
from vsynth.render.sensitivity import luma

__all__ = ["Channel", "Clip", "code_track", "wire_bits", "lossy_playout", "render_luma",
           "face_masks", "clip_quality", "evaluate_coding", "SERIAL_BAUDS", "bauds_that_fit"]

#: Standard serial rates checked for the stream (8N1: 10 bits on the line per byte).
SERIAL_BAUDS = (1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200)


@dataclass
class Clip:
    """One held-out clip: its track and the source video.

    Attributes
    ----------
    name : str
    params : ndarray, shape (n_frames, n_params), float32
        The track (unquantised parameters).
    landmarks : ndarray, shape (n_frames, 68, 2)
        The track's landmarks (for the mouth and face boxes).
    source_y : ndarray, shape (n_frames, H, W), float32
        Luma of the source video.
    background : ndarray, shape (H, W, 3), uint8
        The first source frame (BGR), the receiver's background.
    source_bgr : ndarray, shape (n_frames, H, W, 3), uint8, optional
        The source frames (for the video codecs).
    """

    name: str
    params: np.ndarray
    landmarks: np.ndarray
    source_y: np.ndarray
    background: np.ndarray
    source_bgr: np.ndarray | None = None

    @property
    def size(self) -> tuple[int, int]:
        return tuple(self.source_y.shape[1:3])

    @property
    def mouth_box(self) -> tuple[int, int, int, int]:
        return mouth_box(self.landmarks, self.size)

    @property
    def face_box(self) -> tuple[int, int, int, int]:
        return face_box(self.landmarks, self.size)


def code_track(coding: StreamCoding, params: np.ndarray, bundle: int = 4
               ) -> tuple[np.ndarray, int]:
    """Code a track in bundles; return what the decoder reconstructs and the payload bits.

    Returns
    -------
    decoded : ndarray of float32, shape (n_frames, n_params)
        Parameters (back from the codec coordinates).
    bits : int
        Range-coded bits (the FRAMES data only).
    """
    dec, nbytes = encode_track(coding.table, coding.forward(params), bundle)
    return coding.inverse(dec), 8 * nbytes


def wire_bits(coding: StreamCoding, params: np.ndarray, bundle: int = 1,
              hello_interval: float = 5.0) -> int:
    """Bits on a framed byte stream (HELLO + FRAMES packets, COBS + CRC + delimiter)."""
    table = coding.table
    now = [0.0]
    s = Packetiser(table, bundle=bundle, hello_interval=hello_interval, clock=lambda: now[0])
    total = 0
    for f in coding.forward(params):
        now[0] += 1.0 / table.fps
        total += sum(len(frame(p)) for p in s.push(f))
    total += sum(len(frame(p)) for p in s.flush())
    return 8 * total


class Channel:
    """A seeded impaired channel: packet loss (independent or in bursts) or bit errors.

    With ``ber`` = 0 packets are datagrams, each lost with probability ``loss``; with
    ``burst`` > 1 losses come in runs of mean length ``burst`` (a two-state Gilbert
    channel with the same overall loss). With ``ber`` > 0 packets are COBS + CRC framed
    onto a byte stream and every bit is flipped with probability ``ber``; the receiver
    deframes it (a frame whose CRC fails is dropped there).
    """

    def __init__(self, loss: float = 0.0, burst: float = 1.0, ber: float = 0.0,
                 seed: int = 0) -> None:
        self.rng = np.random.default_rng(seed)
        self.loss, self.ber = float(loss), float(ber)
        b = max(float(burst), 1.0)
        self.p_bad_to_good = 1.0 / b
        self.p_good_to_bad = self.loss / (b * (1.0 - self.loss)) if self.loss < 1 else 1.0
        self.bad = False
        self.dropped = 0

    def deliver(self, packet: bytes, receiver: Depacketiser) -> list:
        """Send ``packet`` through the channel into ``receiver``; the events it yields."""
        if self.ber > 0:
            data = np.frombuffer(frame(packet), np.uint8).copy()
            flips = self.rng.random(data.size * 8) < self.ber
            data ^= np.packbits(flips)
            return receiver.feed(data.tobytes())
        if self.p_bad_to_good < 1.0:
            self.bad = (self.rng.random() >= self.p_bad_to_good) if self.bad \
                else (self.rng.random() < self.p_good_to_bad)
            lost = self.bad
        else:
            lost = self.rng.random() < self.loss
        if lost:
            self.dropped += 1
            return []
        return receiver.feed_datagram(packet)


def lossy_playout(coding: StreamCoding, params: np.ndarray, channel: Channel, bundle: int = 4,
                  back_channel: bool = True) -> tuple[np.ndarray, dict]:
    """What a receiver plays out when the packets cross an impaired ``channel``.

    Packetiser -> ``channel`` -> :class:`~vsynth.codec.Depacketiser` ->
    :class:`~vsynth.codec.PlayoutBuffer` (interpolation, hold, decay); the receiver's
    KEYFRAME_REQUESTs reach the sender (one frame later, unimpaired) when ``back_channel``.

    Returns
    -------
    shown : ndarray of float32, shape (n_frames, n_params)
        The frame shown for each source frame (aligned by frame index; frames before
        playback starts show the first decoded frame).
    stats : dict
        Playout state counts, packets the channel dropped and frames never shown.
    """
    table = coding.table
    x = coding.forward(params)
    n = len(x)
    now = [0.0]
    clock = lambda: now[0]  # noqa: E731
    s = Packetiser(table, bundle=bundle, clock=clock)
    r = Depacketiser(table, clock=clock)
    play = PlayoutBuffer(table.mean, table.fps, bundle=bundle)   # as the receiver sizes it
    shown: dict[int, np.ndarray] = {}
    replies: list[bytes] = []
    for i in range(n + 3 * bundle + 8):
        now[0] += 1.0 / table.fps
        sent = [q for p in replies for q in s.handle(p)]
        sent += s.push(x[i]) if i < n else (s.flush() if i == n else [])
        for q in sent:
            for ev in channel.deliver(q, r):
                if isinstance(ev, FramesEvent):
                    play.push(ev.first_index, ev.frames)
        replies = r.replies() if back_channel else []
        f, state = play.pop()
        # What the display shows for each frame it plays (a held tick waits for its frame)
        if state in (PlayoutState.GOOD, PlayoutState.INTERPOLATED) and play.index < n:
            shown[play.index] = f
    first = min(shown) if shown else None
    res = np.empty_like(x)
    last = table.mean.astype(np.float32) if first is None else shown[first]
    for k in range(n):
        last = shown.get(k, last)
        res[k] = last
    stats = {k: int(v) for k, v in play.stats.items()}
    stats["packets_dropped"] = channel.dropped
    stats["frames_missing"] = int(n - len(shown))
    stats["crc_errors"] = int(r.deframer.stats["crc_errors"])
    return coding.inverse(res), stats


def render_luma(renderer: Renderer, params: np.ndarray, background: np.ndarray) -> np.ndarray:
    """Luma (n_frames, H, W) float32 of a track rendered over ``background``."""
    return np.stack([luma(renderer.frame(p, background)) for p in params])


def face_masks(model: FaceModel, params: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """The model's coverage (n_frames, H, W) bool at each frame's shape."""
    return np.stack([model.frame.coverage(model.landmarks(p), size) for p in params])


def clip_quality(model: FaceModel, renderer: Renderer, clip: Clip, decoded: np.ndarray,
                 ref: dict | None = None) -> dict:
    """Quality of ``decoded`` parameters against the clip's unquantised track and source.

    Parameters
    ----------
    model, renderer
    clip : Clip
    decoded : ndarray, shape (n_frames, n_params)
    ref : dict, optional
        A cache for the unquantised rendering (filled on first use): keys ``y``,
        ``masks``, ``landmarks``.

    Returns
    -------
    dict
        ``psnr_face_unquantised_db`` and ``psnr_face_decoded_db`` (face region vs the
        source), ``psnr_loss_db`` (their difference), ``psnr_vs_unquantised_db``,
        ``psnr_mouth_db`` and ``psnr_facebox_db`` (decoded rendering vs source in the
        mouth and face boxes), ``landmark_rms_added_px``, ``motion`` and
        ``source_motion`` (per-transition mouth-box motion arrays).
    """
    ref = {} if ref is None else ref
    if "y" not in ref:
        ref["y"] = render_luma(renderer, clip.params, clip.background)
        ref["masks"] = face_masks(model, clip.params, clip.size)
        ref["landmarks"] = np.stack([model.landmarks(p) for p in clip.params])
        ref["source_motion"] = mouth_motion(clip.source_y, clip.mouth_box)
    y = render_luma(renderer, decoded, clip.background)
    lm = np.stack([model.landmarks(p) for p in decoded])
    p_ref = mask_psnr(ref["y"], clip.source_y, ref["masks"])
    p_dec = mask_psnr(y, clip.source_y, ref["masks"])
    return {"psnr_face_unquantised_db": p_ref, "psnr_face_decoded_db": p_dec,
            "psnr_loss_db": p_ref - p_dec,
            "psnr_vs_unquantised_db": mask_psnr(y, ref["y"], ref["masks"]),
            "psnr_mouth_db": box_psnr(y, clip.source_y, clip.mouth_box),
            "psnr_facebox_db": box_psnr(y, clip.source_y, clip.face_box),
            "psnr_mouth_unquantised_db": box_psnr(ref["y"], clip.source_y, clip.mouth_box),
            "landmark_rms_added_px": float(np.sqrt(np.mean(
                np.sum((lm - ref["landmarks"]) ** 2, axis=-1)))),
            "motion": mouth_motion(y, clip.mouth_box),
            "source_motion": ref["source_motion"]}


def evaluate_coding(model: FaceModel, clips: list[Clip], coding: StreamCoding, bundle: int = 4,
                   wire_bundles: tuple[int, ...] = (1, 2, 4), refs: dict | None = None,
                   renderer: Renderer | None = None) -> dict:
    """Rate and quality of one stream coding over clips (pooled rates, clip-mean PSNRs).

    Returns
    -------
    dict
        ``payload_bps``, ``payload_bits_per_frame``, ``wire_bps`` (dict bundle -> bit/s),
        the clip means of :func:`clip_quality`'s numbers (``landmark_rms_added_px``
        pooled as an RMS), and the pooled mouth motion ratio and frozen share.
    """
    renderer = renderer or Renderer(model, size=clips[0].size)
    refs = {} if refs is None else refs
    frames = sum(len(c.params) for c in clips)
    bits = 0
    wire = dict.fromkeys(wire_bundles, 0)
    rows = []
    for c in clips:
        dec, b = code_track(coding, c.params, bundle)
        bits += b
        for wb in wire_bundles:
            wire[wb] += wire_bits(coding, c.params, wb)
        rows.append(clip_quality(model, renderer, c, dec, refs.setdefault(c.name, {})))
    fps = coding.table.fps
    out = {"payload_bps": bits / frames * fps, "payload_bits_per_frame": bits / frames,
           "wire_bps": {str(k): v / frames * fps for k, v in wire.items()}}
    for k in ("psnr_face_unquantised_db", "psnr_face_decoded_db", "psnr_loss_db",
              "psnr_vs_unquantised_db", "psnr_mouth_db", "psnr_facebox_db",
              "psnr_mouth_unquantised_db"):
        out[k] = float(np.mean([r[k] for r in rows]))
    out["landmark_rms_added_px"] = float(np.sqrt(np.mean(
        [r["landmark_rms_added_px"] ** 2 for r in rows])))
    out.update(motion_summary([r["motion"] for r in rows], [r["source_motion"] for r in rows]))
    return out


def bauds_that_fit(wire_bps: float, bauds=SERIAL_BAUDS, bits_per_byte: int = 10) -> list[int]:
    """Serial rates (8N1: 10 line bits a byte) whose capacity covers ``wire_bps``."""
    return [b for b in bauds if b / bits_per_byte * 8 >= wire_bps]
