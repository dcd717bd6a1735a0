"""The refit behind ``tools/bench/codec.py --refit``: a stream coding fitted on training
clips and measured on held-out ones (the bench's main figures are the shipped box's).

:func:`run_stream` fits the stream coding on training clips' tracks
(:func:`vsynth.pipelines.coding.fit_coding`), sets its operating point on training clips,
measures its rate-quality curve and its quality under link impairments on held-out clips
(:mod:`vsynth.evaluate.stream`), and writes the model with the coding;
:func:`vsynth.evaluate.stream.report.write_report` reports it beside the video codecs.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from vsynth.codec import CodingDesign, StreamCoding
from vsynth.codec.transform import model_spread
from vsynth.evaluate.stream.metrics import motion_summary
from vsynth.evaluate.stream.ratequality import (
    Channel,
    Clip,
    clip_quality,
    evaluate_coding,
    lossy_playout,
)
from vsynth.fit import load_track
from vsynth.model import load_model
from vsynth.paths import default_codebook_path, default_model_path
from vsynth.pipelines.coding import fit_coding
from vsynth.render import Renderer
from vsynth.render.sensitivity import luma, render_jacobian, render_metric
from vsynth.video import read_frames

__all__ = ["load_clips", "speaker_background", "run_stream", "IMPAIRMENTS"]

#: Link impairments the stream is measured under: (packet loss, mean burst length, bit
#: error rate of the framed serial stream).
IMPAIRMENTS = ((0.05, 1, 0.0), (0.1, 1, 0.0), (0.2, 1, 0.0),
               (0.05, 4, 0.0), (0.1, 4, 0.0), (0.2, 4, 0.0),
               (0.0, 1, 1e-4), (0.0, 1, 1e-3))


def _log(*a) -> None:
    print(*a, file=sys.stderr, flush=True)


def speaker_background(video: Path) -> np.ndarray:
    """The bundled speaker's background (shipped with its codebook: what a receiver draws
    the face into) at the frame size of ``video``: (H, W, 3) uint8."""
    import cv2

    bg = np.load(default_codebook_path(), allow_pickle=False)["background"]
    h, w = read_frames(video)[0].shape[:2]
    return cv2.resize(bg, (w, h)) if bg.shape[:2] != (h, w) else bg


def load_clips(names: list[str], data: Path, tracks: Path,
               background: np.ndarray | None = None) -> list[Clip]:
    """Held-out clips: track, source luma and background (``background``, e.g. the
    speaker's own, which the receiver has with the model; default the first frame)."""
    out = []
    for n in names:
        t = load_track(tracks / f"{n}.npz")
        fr = read_frames(data / "video" / f"{n}.mpg")
        k = min(len(fr), len(t.params))
        bg = fr[0].copy() if background is None else background
        out.append(Clip(n, np.asarray(t.params[:k], np.float32), np.asarray(t.landmarks[:k]),
                        luma(fr[:k]), bg))
    return out


def run_stream(a, held: list[str], rest: list[str], curve: tuple, operating: float) -> dict:
    """Fit the stream coding, measure its rate-quality curve and the operating point.

    ``a`` carries ``data``, ``tracks``, ``model``, ``train``, ``out`` and
    ``keyframe_interval``, ``bundle``, ``quant_offset``, ``calibrate_tracks`` and optionally
    ``target_loss``, ``quality_clips`` (the command-line arguments).  With
    ``target_loss`` the operating point is the coarsest step whose PSNR loss on
    ``quality_clips`` *training* clips is at most ``target_loss`` dB; otherwise the
    ``operating`` rate.
    """
    model = load_model(a.model or default_model_path())
    train_names = getattr(a, "train_names", None)
    if train_names is None:
        avail = [n for n in rest if (a.tracks / f"{n}.npz").is_file()]
        step = max(1, len(avail) // max(1, a.train))
        train_names = avail[::step][: a.train]
    train = [np.asarray(load_track(a.tracks / f"{n}.npz").params, np.float32)
             for n in train_names]
    _log(f"stream: {len(train)} training tracks, {len(held)} held-out clips")
    bg = getattr(a, "background", None)
    clips = load_clips(held, a.data, a.tracks, bg)
    G = render_metric(render_jacobian(model, model_spread(model)))
    kw = {"keyframe_interval": a.keyframe_interval, "offset": a.quant_offset}
    cal = train[: a.calibrate_tracks]
    # Calibrate on a subset (the range coder is pure Python); same basis and spreads.
    coding = fit_coding(model, train, bitrate=operating, G=G, bundle=a.bundle,
                        calibrate_tracks=cal, **kw)
    factor = coding.build["bitrate"] / operating
    renderer = Renderer(model, size=clips[0].size)
    refs: dict = {}
    points = []
    for b in curve:
        c = coding if b == operating else coding.with_build(
            bitrate=b * factor, bitrate_requested=float(b)).trained(train)
        r = evaluate_coding(model, clips, c, bundle=a.bundle, refs=refs, renderer=renderer)
        r["target_bps"] = float(b)
        points.append(r)
        _log(f"  target {b:6.0f}: payload {r['payload_bps']:7.1f} bit/s, loss "
             f"{r['psnr_loss_db']:.3f} dB, +{r['landmark_rms_added_px']:.3f} px")
    target_loss = getattr(a, "target_loss", None)
    if target_loss:
        # The operating point by quality, set on training clips (never the held-out ones):
        # the coarsest step whose PSNR loss there is at most the target.
        qnames = train_names[:: max(1, len(train_names) // max(1, a.quality_clips))]
        qclips = load_clips(qnames[: a.quality_clips], a.data, a.tracks, bg)
        qrefs: dict = {}

        def on_train(t: float) -> tuple[StreamCoding, dict]:
            c = coding.with_build(bitrate=float(t)).trained(train)
            return c, evaluate_coding(model, qclips, c, bundle=a.bundle, refs=qrefs,
                                      renderer=renderer, wire_bundles=())

        lo, hi = np.log2(coding.build["bitrate"]) - 1.5, np.log2(coding.build["bitrate"]) + 1.0
        for _ in range(7):
            mid = 0.5 * (lo + hi)
            if on_train(2 ** mid)[1]["psnr_loss_db"] <= target_loss:
                hi = mid
            else:
                lo = mid
        coding, qr = on_train(2 ** hi)
        coding = coding.with_build(bitrate_requested=round(qr["payload_bps"], 1)).trained(train)
        _log(f"  operating point on {len(qclips)} training clips: payload "
             f"{qr['payload_bps']:.1f} bit/s, loss {qr['psnr_loss_db']:.3f} dB")
        op = evaluate_coding(model, clips, coding, bundle=a.bundle, refs=refs,
                             renderer=renderer)
        op["target_bps"] = round(qr["payload_bps"], 1)
        op["set_on_training_clips"] = {"clips": qnames[: a.quality_clips],
                                       "target_loss_db": float(target_loss),
                                       "payload_bps": qr["payload_bps"],
                                       "psnr_loss_db": qr["psnr_loss_db"]}
        points.append(op)
        _log(f"  operating point on the held-out clips: payload {op['payload_bps']:.1f} "
             f"bit/s, loss {op['psnr_loss_db']:.3f} dB")
    else:
        op = next(p for p in points if p["target_bps"] == operating)
    # The deployment default (periodic keyframes every 2 s) at the same step.
    dep = coding.with_build(keyframe_interval=50).trained(train)
    op_kf50 = evaluate_coding(model, clips, dep, bundle=a.bundle, refs=refs,
                              renderer=renderer, wire_bundles=(1, 4))
    # Per-parameter coding (no metric whitening, no decorrelation), same rate target.
    diag = fit_coding(model, train, bitrate=operating, G=G,
                      design=CodingDesign("diag", "identity", momentum=False),
                      bundle=a.bundle, calibrate_tracks=cal, **kw)
    op_diag = evaluate_coding(model, clips, diag, bundle=a.bundle, refs=refs,
                              renderer=renderer, wire_bundles=())
    # Unquantised rendering's own mouth motion against the source (the ceiling).
    unq = [clip_quality(model, renderer, c, c.params, refs.setdefault(c.name, {}))
           for c in clips]
    unq_motion = motion_summary([u["motion"] for u in unq], [u["source_motion"] for u in unq])
    # Impaired links, back channel on: packet loss (independent and in bursts of 4) and
    # bit errors on the framed serial stream.
    impairments = []
    for loss, burst, ber in getattr(a, "impairments", IMPAIRMENTS):
        shown_loss, stats = [], []
        for i, c in enumerate(clips):
            shown, st = lossy_playout(coding, c.params, Channel(loss, burst, ber, seed=i),
                                      bundle=a.bundle)
            q = clip_quality(model, renderer, c, shown, refs.setdefault(c.name, {}))
            shown_loss.append(q["psnr_loss_db"])
            stats.append(st)
        impairments.append({"loss": loss, "burst": burst, "ber": ber,
                            "psnr_loss_db": float(np.mean(shown_loss)), "per_clip": shown_loss,
                            "playout": {k: int(sum(st.get(k, 0) for st in stats))
                                        for k in stats[0]}})
        _log(f"  loss {loss:.0%} burst {burst} ber {ber:g}: PSNR loss "
             f"{impairments[-1]['psnr_loss_db']:.2f} dB")
    model.extras.update(coding.to_extras())
    out_model = Path(a.out) / "model_with_stream_coding.npz"
    model.save(out_model, float16=True)   # as the bundled model (its id is kept)
    return {"points": points, "operating": op, "operating_keyframe_50": op_kf50,
            "operating_per_parameter": op_diag, "unquantised_motion": unq_motion,
            "impairments": impairments,
            "loss10": next((m for m in impairments
                            if (m["loss"], m["burst"], m["ber"]) == (0.1, 1, 0.0)), None),
            "coding": {"table_hash": coding.table.hash, "model_id": coding.table.model_id,
                       "build": coding.build, "table_info": coding.table.info,
                       "bundle": a.bundle, "train_clips": len(train),
                       "calibration_clips": len(cal), "model_file": str(out_model)},
            "held": held}
