"""A fresh still of this session, for the receiver to draw faces into.

The model file carries a still of the wearer from the day the model was calibrated; the
receiver starts with it. The sender then takes a still of today: among its first
``candidates`` tracked frames the most restful one (:func:`vsynth.model.still.choose_still`),
decoded at half the camera's size, the inside of the face blurred flat (the receiver draws
the face there) and encoded as WebP; with the frame's parameters it becomes the blob the
packetiser trickles to the receiver (:mod:`vsynth.codec.still`).
"""

from __future__ import annotations

import logging

import numpy as np

from firmware_host.camera import CorruptFrame, Frame
from vsynth.codec import StillBlob, pack_blob
from vsynth.model.still import choose_still, encode_still, flatten_face

__all__ = ["SessionStill"]

log = logging.getLogger("vsynth.capture")

#: The still is decoded at 1 / 2**OCTAVE of the camera's size (360x288 of 720x576).
OCTAVE = 1


class SessionStill:
    """Collects tracked frames until it can choose and encode the session's still.

    Parameters
    ----------
    candidates : int
        Converged frames to choose among (25: the first second).
    quality : int
        WebP quality (1-100).
    """

    def __init__(self, candidates: int = 25, quality: int = 50) -> None:
        self.candidates, self.quality = int(candidates), int(quality)
        self._frames: list[tuple[Frame, np.ndarray, np.ndarray]] = []
        self.done = False

    def add(self, frame: Frame, params: np.ndarray, landmarks: np.ndarray) -> bytes | None:
        """Offer a converged frame (its camera buffer, parameters and landmarks in camera
        pixels); the blob once enough frames were seen (then never again), else None."""
        if self.done:
            return None
        self._frames.append((frame, np.array(params, np.float32), np.array(landmarks)))
        if len(self._frames) < self.candidates:
            return None
        self.done = True
        frames, self._frames = self._frames, []
        i = choose_still(np.stack([lm for _, _, lm in frames]))
        frame, params, landmarks = frames[i]
        try:
            image = frame.decode(OCTAVE)
        except CorruptFrame as e:        # it decoded once; give up on a still rather than fail
            log.warning("the session's still did not decode: %s", e)
            return None
        scale = image.shape[0] / frame.height
        data = encode_still(flatten_face(image, landmarks * scale), "webp", self.quality)
        blob = pack_blob(StillBlob("webp", params, data.tobytes()))
        log.info("still of the session: frame %d, %dx%d, %d bytes", frame.seq,
                 image.shape[1], image.shape[0], len(blob))
        return blob
