"""A fresh still of this session, for the receiver to draw faces into, kept fresh.

The model file carries a still of the wearer from the day the model was calibrated; the
receiver starts with it. The sender then takes a still of today: among its first
``candidates`` tracked frames the most restful one (:func:`vsynth.model.still.choose_still`),
decoded at half the camera's size, the inside of the face blurred flat (the receiver draws
the face there) and encoded as one AV1 intra frame; with the frame's parameters it becomes
the blob the packetiser trickles to the receiver (:mod:`vsynth.codec.still`). The same frame
goes first at a quarter of the camera's size (about a third of the bytes), so that a scene
the stored or the last still does not show is roughly right within about a second, and
sharp a few seconds later.

The CRFs match the PSNR-Y of the WebP qualities used before, in fewer bytes (frames of 12
clips the bundled model learned from, 720x576): half size at CRF 34 is 1.9 KB and
37.6 dB (WebP quality 30: 2.5 KB, 37.6 dB), a quarter at CRF 39 0.7 KB and 34.5 dB (WebP
quality 20: 0.95 KB, 34.3 dB). A still costs one encoder of about 15 MB for about 70 ms.

A still goes stale when what lies around the head changes: the camera moves, the light
changes, another scene begins (a cut). Every ``check_every`` frames the frame is compared
with the still at 1/8 size, outside the head (:func:`vsynth.render.head.head_region`,
which the receiver moves with the pose anyway); when the mean difference stays above
``stale_grey`` grey levels for ``stale_checks`` checks in a row, a new still is taken from
the next ``recut_candidates`` frames.
"""

from __future__ import annotations

import logging

import cv2
import numpy as np

from firmware_host.camera import CorruptFrame, Frame
from vsynth.codec import StillBlob, pack_blob
from vsynth.model.still import choose_still, encode_still, flatten_face
from vsynth.render.head import head_region

__all__ = ["SessionStill"]

log = logging.getLogger("vsynth.capture")

#: The still is sent as (octave, AV1 CRF) for each of STEPS in turn, at 1 / 2**octave of
#: the camera's size (180x144, then 360x288 of 720x576), and compared with the camera at
#: 1 / 2**CHECK_OCTAVE (90x72).
STEPS, CHECK_OCTAVE = ((2, 39), (1, 34)), 3


def _grey(image: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY).astype(np.float32)


class SessionStill:
    """Chooses, encodes and keeps fresh the session's still.

    Parameters
    ----------
    candidates : int
        Converged frames the first still is chosen among (25: the first second).
    check_every, stale_grey, stale_checks, recut_candidates
        When a still is stale and how fast a new one is taken (see the module docstring).
    """

    def __init__(self, candidates: int = 25, check_every: int = 5,
                 stale_grey: float = 3.0, stale_checks: int = 2,
                 recut_candidates: int = 5) -> None:
        self.candidates = int(candidates)
        self.check_every, self.stale_grey = int(check_every), float(stale_grey)
        self.stale_checks, self.recut_candidates = int(stale_checks), int(recut_candidates)
        self._frames: list[tuple[Frame, np.ndarray, np.ndarray]] = []
        self._want = self.candidates        # frames still to collect (0: a still is out)
        self._small: np.ndarray | None = None  # the still at CHECK_OCTAVE, luma
        self._outside: np.ndarray | None = None
        self._seen = 0
        self._stale = 0
        self.stills = 0

    def add(self, frame: Frame, params: np.ndarray, landmarks: np.ndarray
            ) -> list[bytes] | None:
        """Offer a converged frame (its camera buffer, parameters and landmarks in camera
        pixels); when a new still is ready, its blobs to send in turn (coarse, then
        sharp), else None."""
        self._seen += 1
        if not self._want:
            if self._seen % self.check_every == 0 and self._is_stale(frame):
                log.info("the still is stale (frame %d): taking a new one", frame.seq)
                self._want = self.recut_candidates
            return None
        self._frames.append((frame, np.array(params, np.float32), np.array(landmarks)))
        if len(self._frames) < self._want:
            return None
        frames, self._frames, self._want = self._frames, [], 0
        return self._encode(*frames[choose_still(np.stack([lm for _, _, lm in frames]))])

    def _encode(self, frame: Frame, params: np.ndarray, landmarks: np.ndarray
                ) -> list[bytes] | None:
        try:
            images = [frame.decode(o) for o, _ in STEPS]
            small = _grey(frame.decode(CHECK_OCTAVE))
        except CorruptFrame as e:        # it decoded once; take the next frames instead
            log.warning("the session's still did not decode: %s", e)
            self._want = self.recut_candidates
            return None
        blobs = []
        for image, (_, crf) in zip(images, STEPS, strict=True):
            scale = image.shape[0] / frame.height
            data = encode_still(flatten_face(image, landmarks * scale), "av1", crf)
            blobs.append(pack_blob(StillBlob("av1", params, data.tobytes())))
        k = small.shape[0] / frame.height
        self._small, self._stale = small, 0
        self._outside = head_region(landmarks * k, small.shape) < 0.05
        self.stills += 1
        log.info("still of the session: frame %d, %s bytes", frame.seq, " then ".join(
            f"{im.shape[1]}x{im.shape[0]} {len(b)}" for im, b in zip(images, blobs,
                                                                    strict=True)))
        return blobs

    def _is_stale(self, frame: Frame) -> bool:
        """Whether the scene around the head has moved away from the still's."""
        try:
            now = _grey(frame.decode(CHECK_OCTAVE))
        except CorruptFrame:
            return False
        if now.shape != self._small.shape or not self._outside.any():
            return False
        diff = float(np.abs(now - self._small)[self._outside].mean())
        self._stale = self._stale + 1 if diff > self.stale_grey else 0
        return self._stale >= self.stale_checks
