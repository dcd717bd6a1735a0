"""The wearer's still: one frame of the speaker at rest, and its parameters.

A receiver draws every face it receives into the still, the head, hair and ears moving
with the face's pose (:class:`vsynth.render.MovingHead`), so the far end sees a whole
frame at the camera's framing rather than a face cut out on black. The still is chosen
where the model is built (:func:`choose_still`: neutral, eyes open, mouth closed, the head
where it usually is) and travels in the model file as two extras, so both ends of a link
have it without configuration:

``still_image``   the frame, encoded (PNG bytes, uint8 (n,)), at the size of the
                  model's training images
``still_params``  its parameters, float32 (n_params,), pose in that image's pixels

Extras are not part of the model id: attaching a still changes no track or codebook.
The sender may also send a fresh still of the session in-band (``vsynth.codec`` STILL
packets), encoded by :func:`encode_still`.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from vsynth.errors import ModelError, VideoError
from vsynth.geometry import IBUG68
from vsynth.video import decode_picture, encode_picture

__all__ = ["Still", "choose_still", "still_from_frames", "still_of", "attach_still",
           "encode_still", "flatten_face", "decode_still_image", "MAX_STILL_PIXELS"]

#: Largest still accepted (pixels): 1920 x 1080.
MAX_STILL_PIXELS = 1920 * 1080
_IMAGE, _PARAMS = "still_image", "still_params"


@dataclass(frozen=True, eq=False)
class Still:
    """A frame of the speaker and the parameters of the face in it.

    Attributes
    ----------
    image : ndarray, shape (H, W, 3), uint8
        BGR.
    params : ndarray, shape (n_params,), float32
        Separate layout; the pose in ``image``'s pixels.
    """

    image: np.ndarray
    params: np.ndarray


def _mouth_gap(points: np.ndarray) -> np.ndarray:
    """Inner-lip opening over mouth width, (n,) for landmarks (n, 68, 2)."""
    upper, lower = points[:, [61, 62, 63]], points[:, [67, 66, 65]]
    gap = np.linalg.norm(upper - lower, axis=-1).mean(-1)
    width = np.linalg.norm(points[:, 54] - points[:, 48], axis=-1)
    return gap / np.maximum(width, 1e-6)


def _eye_open(points: np.ndarray) -> np.ndarray:
    """Mean eye aspect ratio (lid distance over eye width), (n,)."""
    out = []
    for eye in (IBUG68["right_eye"], IBUG68["left_eye"]):
        e = points[:, eye]                      # 6 points: corner, 2 upper, corner, 2 lower
        lids = (np.linalg.norm(e[:, 1] - e[:, 5], axis=-1)
                + np.linalg.norm(e[:, 2] - e[:, 4], axis=-1)) / 2
        out.append(lids / np.maximum(np.linalg.norm(e[:, 3] - e[:, 0], axis=-1), 1e-6))
    return np.mean(out, axis=0)


def choose_still(landmarks: np.ndarray) -> int:
    """The index of the frame most at rest among faces ``landmarks`` (n, 68, 2).

    At rest: the mouth closed (small inner-lip gap), the eyes open (no blink or squint: an
    eye opening at or above the frames' median), and the head where and as large as it
    usually is (the face's centre and size near their medians). Each is measured in units
    of its spread over the frames; the frame with the least sum wins.

    Raises
    ------
    ValueError
        With no frame to choose from.
    """
    pts = np.asarray(landmarks, np.float64)
    if pts.ndim != 3 or pts.shape[1:] != (68, 2) or not len(pts):
        raise ValueError(f"choose_still needs landmarks (n, 68, 2), got {pts.shape}")
    ok = np.all(np.isfinite(pts), axis=(1, 2))
    if not ok.any():
        raise ValueError("no frame with finite landmarks to choose a still from")

    def spread(v):
        return (v - np.median(v[ok])) / (np.std(v[ok]) + 1e-9)

    mouth = spread(_mouth_gap(pts))
    eyes = np.minimum(spread(_eye_open(pts)), 0.0)      # open enough is all we ask
    centre = pts.mean(1)
    size = np.linalg.norm(pts[:, 16] - pts[:, 0], axis=-1)
    place = np.linalg.norm(centre - np.median(centre[ok], 0), axis=-1)
    score = mouth - eyes + spread(place) + np.abs(spread(size))
    score[~ok] = np.inf
    return int(np.argmin(score))


def still_from_frames(model, images, landmarks: np.ndarray) -> Still:
    """The still among frames whose landmarks are known (labelled or tracked frames).

    Parameters
    ----------
    model : FaceModel
    images : sequence of ndarray (H, W, 3) uint8
        Frames at the model's training image size.
    landmarks : ndarray, shape (n, 68, 2)
    """
    i = choose_still(landmarks)
    return Still(np.ascontiguousarray(images[i], np.uint8),
                 model.project(images[i], np.asarray(landmarks[i], np.float64)))


def flatten_face(image: np.ndarray, landmarks: np.ndarray) -> np.ndarray:
    """``image`` (H, W, 3) uint8 with the inside of the face (68 ``landmarks``, (68, 2) in
    its pixels) blurred flat: the receiver draws the face over it, so the bytes of a still
    sent on the link are better spent on the hair, ears and background. The edge of the
    face, which the receiver blends, is kept."""
    face = np.zeros(image.shape[:2], np.uint8)
    hull = cv2.convexHull(np.round(landmarks[:27]).astype(np.int32))
    cv2.fillConvexPoly(face, hull, 255)
    width = float(np.ptp(landmarks[:17, 0]))
    k = max(3, int(0.08 * width) | 1)
    inner = cv2.erode(face, np.ones((k, k), np.uint8)) > 0
    out = image.copy()
    out[inner] = cv2.blur(image, (4 * k + 1, 4 * k + 1))[inner]
    return out


def encode_still(image: np.ndarray, fmt: str = "png", quality: int = 90) -> np.ndarray:
    """``image`` (H, W, 3) uint8 encoded as PNG (lossless), WebP at ``quality`` (0-100,
    higher is better) or one AV1 intra frame at CRF ``quality`` (0-63, *lower* is better;
    :func:`vsynth.video.encode_picture`); returns the bytes as uint8 (n,)."""
    if fmt == "av1":
        return np.frombuffer(encode_picture(image, quality), np.uint8)
    if fmt == "png":
        ok, buf = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    elif fmt == "webp":
        ok, buf = cv2.imencode(".webp", image, [cv2.IMWRITE_WEBP_QUALITY, int(quality)])
    else:
        raise ValueError(f"still format {fmt!r}: png, webp or av1")
    if not ok:
        raise ValueError("the still could not be encoded")
    return buf.reshape(-1)


def decode_still_image(data: np.ndarray | bytes, what: str = "still",
                       fmt: str | None = None) -> np.ndarray:
    """Decode an encoded still to (H, W, 3) uint8 BGR: PNG, WebP or JPEG bytes (found from
    the bytes), or an AV1 picture if ``fmt`` is ``"av1"``.

    Raises
    ------
    ModelError
        If the bytes are not an image, or the image is empty or larger than
        :data:`MAX_STILL_PIXELS`.
    """
    buf = np.frombuffer(bytes(data), np.uint8) if not isinstance(data, np.ndarray) \
        else np.ascontiguousarray(data, np.uint8).reshape(-1)
    if fmt == "av1":
        try:
            img = decode_picture(buf.tobytes(), MAX_STILL_PIXELS)
        except VideoError as e:
            raise ModelError(f"{what}: {e}") from None
    else:
        img = cv2.imdecode(buf, cv2.IMREAD_COLOR) if buf.size else None
    if img is None or img.ndim != 3 or img.shape[2] != 3:
        raise ModelError(f"{what}: not an image")
    if img.shape[0] * img.shape[1] > MAX_STILL_PIXELS:
        raise ModelError(f"{what}: {img.shape[1]}x{img.shape[0]} is larger than a still "
                         "may be")
    return img


def still_of(model) -> Still | None:
    """The still a model file carries, or None.

    Raises
    ------
    ModelError
        If the model carries a still that is corrupt (not an image, parameters of the
        wrong length or not finite).
    """
    if _IMAGE not in model.extras and _PARAMS not in model.extras:
        return None
    try:
        image = decode_still_image(model.extras[_IMAGE], "the model's still")
        params = np.asarray(model.extras[_PARAMS], np.float32).reshape(-1)
    except KeyError as e:
        raise ModelError(f"the model's still lacks {e}") from None
    if params.shape != (model.n_params,) or not np.all(np.isfinite(params)):
        raise ModelError(f"the model's still has parameters {params.shape}, not "
                         f"({model.n_params},) finite numbers")
    return Still(image, params)


def attach_still(model, image: np.ndarray, params: np.ndarray) -> None:
    """Store ``image`` (H, W, 3) uint8 and its ``params`` (n_params,) as the model's still
    (PNG: what a receiver shows should not carry a second generation of artefacts)."""
    params = np.asarray(params, np.float32).reshape(-1)
    if params.shape != (model.n_params,):
        raise ValueError(f"still parameters {params.shape}, the model has {model.n_params}")
    model.extras[_IMAGE] = encode_still(np.ascontiguousarray(image, np.uint8))
    model.extras[_PARAMS] = params
