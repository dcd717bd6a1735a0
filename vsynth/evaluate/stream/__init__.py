"""Measuring the face-parameter stream: rate, quality loss, and real video codecs beside it.

Modules, in the order a measurement uses them:

``metrics``      mouth and face boxes, PSNR, mouth motion ratio and frozen-mouth share
``ratequality``  payload / wire rate, PSNR loss, added landmark error, packet loss
``videocodec``   libx264 / libx265 / libsvtav1 through PyAV, one keyframe per clip
``compare``      pooling, codec floors, rate for <= 5 % frozen, rate for equal mouth PSNR
``sessions``     the video codecs on long sessions (clips back to back), cut-free estimate
``report``       the refit's report (``tools/bench/codec.py --refit``): JSON, plots, tables

The stream coding these measure is :class:`vsynth.codec.StreamCoding`, fitted by
:mod:`vsynth.pipelines.coding` from the image metric of :mod:`vsynth.render.sensitivity`
(which also gives the BT.601 luma); the refit's run is :mod:`vsynth.pipelines.stream`.
The shipped box's own wire is measured by ``tools/harness/wire.py`` (the daemons'
pipelines, which this library does not import).

Definitions (all on BT.601 luma, full range, grey levels):

* payload rate: range-coded FRAMES data, bit/s at 25 fps; wire rate: every packet the
  sender emits (HELLO, FRAMES headers) after COBS + CRC-16 framing.
* PSNR loss: face-region PSNR against the source video of the rendering of the
  unquantised track minus that of the decoded track; face region = the model's coverage
  at the unquantised shape, per frame.  Renderings composite over the clip's first frame.
* added landmark RMS: RMS distance between decoded and unquantised landmarks (px).
* mouth box: landmarks 48-67 of the clip's track over all frames, +15 % margin (>= 4 px),
  fixed per clip; face box: all 68 landmarks, +5 %.
* mouth motion ratio: sum over transitions of the mean |frame-to-frame change| in the
  mouth box, decoded over source.  Frozen share: of the transitions where the source's
  mouth box changes by > 2 grey levels, the fraction where the decoded one changes by
  < 0.25.  For the stream, "decoded" is the rendering of the decoded parameters.
"""

from vsynth.evaluate.stream.compare import interpolate_rate, pool, summarise_setting
from vsynth.evaluate.stream.metrics import (
    box_psnr,
    face_box,
    mask_psnr,
    motion_summary,
    mouth_box,
    mouth_motion,
    psnr,
)
from vsynth.evaluate.stream.ratequality import (
    Clip,
    bauds_that_fit,
    clip_quality,
    code_track,
    evaluate_coding,
    lossy_playout,
    wire_bits,
)
from vsynth.evaluate.stream.videocodec import SETTINGS, CodecSetting, encode_clip

__all__ = [
    "mouth_box", "face_box", "psnr", "box_psnr", "mask_psnr", "mouth_motion",
    "motion_summary", "Clip", "code_track", "wire_bits", "lossy_playout", "clip_quality",
    "evaluate_coding", "bauds_that_fit", "SETTINGS", "CodecSetting", "encode_clip",
    "pool", "summarise_setting", "interpolate_rate",
]
