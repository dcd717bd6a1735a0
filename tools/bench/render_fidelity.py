#!/usr/bin/env python3
"""Rendering fidelity: real tracked frames drawn back into their own video, against the video.

    python tools/bench/render_fidelity.py --data ../shared/data/grid_s1 [--model M.npz] \\
        [--tracks DIR] [--clips 10] [--baseline-model OLD.npz] [--out DIR] [--sheet PNG]

The clips are those of DATA the model never saw (neither its labelled frames' clips nor the
clips its appearance was refined on), the first ``--clips`` of them. Each is tracked with
the model (into OUT/tracks, or read from ``--tracks``), every converged frame's parameters
are drawn into that same source frame (the renderer's feathered face over the video), and
the result is compared with the source in luma (BT.601):

- inside the mouth box (iBUG 48-67 over the clip, padded 4 px): ``mouth_sharpness_ratio``
  (variance of the Laplacian, rendered over source: median over frames, then over clips),
  ``mouth_motion_ratio`` (mean absolute frame-to-frame change, rendered over source, over
  every transition between two converged frames), ``mouth_psnr_y_db``;
- inside the drawn face: ``face_psnr_y_db``.

The ``baseline_*`` keys are the previous renderer in the same run: by default this model's
parameters drawn the old way (bilinear warps, no exemplar detail); with
``--baseline-model`` (e.g. the previous bundled model) the clips are tracked and drawn with
that model and its own renderer. ``render_fps_*`` time the renderer (CPU, one thread) on
the clips' tracks at 360x288 and 720x576. The last line is one JSON object.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import copy  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from vsynth.corpus import list_clips  # noqa: E402
from vsynth.evaluate.sheet import write_png  # noqa: E402
from vsynth.evaluate.stream.metrics import MOUTH, box_from_points, psnr  # noqa: E402
from vsynth.fit import FaceDetector, Tracker, make_fitter  # noqa: E402
from vsynth.fit.trackfile import Track, load_track, save_track  # noqa: E402
from vsynth.model import load_model  # noqa: E402
from vsynth.model.provenance import clips_seen  # noqa: E402
from vsynth.paths import default_model_path  # noqa: E402
from vsynth.render import Renderer  # noqa: E402
from vsynth.video import read_frames  # noqa: E402


def track_clip(model, frames, detector) -> Track:
    tracker = Tracker(make_fitter(model), detector)
    steps = tracker.track(frames)
    return Track(np.stack([s.result.params for s in steps]),
                 np.stack([s.result.landmarks for s in steps]),
                 np.array([s.result.residual for s in steps]),
                 np.array([s.result.converged for s in steps]), 25.0, model.model_id)


def tracks_for(model, clips, folder: Path, detector) -> list[Track]:
    """The clips' tracks with ``model``: read from ``folder`` or made there."""
    out = []
    for c in clips:
        p = folder / f"{c.name}.npz"
        try:
            out.append(load_track(p, model.model_id))
            continue
        except Exception:                     # missing, stale or another model's: redo it
            pass
        t = track_clip(model, read_frames(c.video), detector)
        save_track(p, t)
        out.append(t)
    return out


def luma(img: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY).astype(np.float32)


def lap_var(y: np.ndarray, box) -> float:
    x0, y0, x1, y1 = box
    return float(np.var(cv2.Laplacian(y[y0:y1, x0:x1], cv2.CV_32F)))


def draw(model, renderer, frame, params, old: bool) -> np.ndarray:
    """One source frame with the face of ``params`` drawn into it (``old``: bilinear, no
    detail)."""
    out = frame.copy()
    if not old:
        return renderer.frame(params, background=frame)
    ref = copy.copy(model.frame)
    ref.interpolation = cv2.INTER_LINEAR
    return ref.render(model.texture(params, detail=False), model.landmarks(params), out,
                      renderer.alpha)


def quality(model, clips_frames, tracks, old: bool) -> dict:
    """The four quality keys of one renderer on the clips."""
    r = Renderer(model)
    sharp, mse_m, mse_f, mot_r, mot_s = [], [], [], 0.0, 0.0
    for frames, tr in zip(clips_frames, tracks, strict=True):
        ok = tr.converged
        box = box_from_points(tr.landmarks[ok][:, MOUTH], frames.shape[1:3], margin=0,
                              min_margin=4)
        x0, y0, x1, y1 = box
        src = np.stack([luma(f) for f in frames])
        ren = np.stack([luma(draw(model, r, f, p, old)) if c else luma(f)
                        for f, p, c in zip(frames, tr.params, ok, strict=True)])
        idx = np.flatnonzero(ok)
        sharp.append(np.median([lap_var(ren[i], box) for i in idx])
                     / np.median([lap_var(src[i], box) for i in idx]))
        d = (ren[idx, y0:y1, x0:x1] - src[idx, y0:y1, x0:x1]).astype(np.float64)
        mse_m.append((float((d * d).sum()), d.size))
        for i in idx:
            m = model.frame.coverage(tr.landmarks[i].astype(np.float64), frames.shape[1:3])
            e = (ren[i][m] - src[i][m]).astype(np.float64)
            mse_f.append((float((e * e).sum()), e.size))
        pairs = idx[np.isin(idx + 1, idx)]
        mot_r += float(np.abs(ren[pairs + 1, y0:y1, x0:x1] - ren[pairs, y0:y1, x0:x1]).mean(
            axis=(1, 2)).sum())
        mot_s += float(np.abs(src[pairs + 1, y0:y1, x0:x1] - src[pairs, y0:y1, x0:x1]).mean(
            axis=(1, 2)).sum())

    def pooled(x):
        return psnr(sum(a for a, _ in x) / sum(n for _, n in x))

    return {"mouth_sharpness_ratio": float(np.median(sharp)),
            "mouth_motion_ratio": mot_r / mot_s if mot_s else 1.0,
            "mouth_psnr_y_db": pooled(mse_m), "face_psnr_y_db": pooled(mse_f)}


def mouth_sheet(model, clips_frames, tracks, per_clip: int = 2, zoom: int = 3) -> np.ndarray:
    """Mouths side by side, one row per frame: source | previous renderer | this renderer.

    The frames are each clip's most open mouths (largest lip gap, iBUG 62/66), so the
    rows show where softness shows most. Returns an (R*h, 3*w, 3) uint8 image.
    """
    r, rows = Renderer(model), []
    for frames, tr in zip(clips_frames, tracks, strict=True):
        ok = np.flatnonzero(tr.converged)
        gap = tr.landmarks[ok, 66, 1] - tr.landmarks[ok, 62, 1]
        box = box_from_points(tr.landmarks[ok][:, MOUTH], frames.shape[1:3], margin=0,
                              min_margin=4)
        x0, y0, x1, y1 = box
        for i in ok[np.argsort(-gap)[:per_clip]]:
            cells = [frames[i]] + [draw(model, r, frames[i], tr.params[i], old)
                                   for old in (True, False)]
            rows.append(np.concatenate(
                [cv2.resize(c[y0:y1, x0:x1], None, fx=zoom, fy=zoom,
                            interpolation=cv2.INTER_NEAREST) for c in cells], 1))
    w = max(row.shape[1] for row in rows)
    return np.concatenate([cv2.copyMakeBorder(row, 0, 2, 0, w - row.shape[1],
                                              cv2.BORDER_CONSTANT, value=(255, 255, 255))
                           for row in rows], 0)


def render_fps(model, tracks, size, repeats: int = 3) -> float:
    """Frames per second of CPU (one thread) drawing the tracks at ``size`` (H, W)."""
    params = np.concatenate([t.params[t.converged] for t in tracks])[:300]
    bg = np.full((*size, 3), 128, np.uint8)
    r = Renderer(model, size=size, background=bg)
    rates = []
    for _ in range(repeats):
        t = time.process_time()
        for p in params:
            r.frame(p)
        rates.append(len(params) / (time.process_time() - t))
    return float(np.median(rates))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True, type=Path, help="corpus of the model's speaker")
    ap.add_argument("--model", type=Path, default=None, help="default: the bundled speaker")
    ap.add_argument("--tracks", type=Path, default=None, help="the model's tracks of DATA")
    ap.add_argument("--clips", type=int, default=10)
    ap.add_argument("--baseline-model", type=Path, default=None)
    ap.add_argument("--detector", type=Path, default=None, help="YuNet .onnx (default Haar)")
    ap.add_argument("--out", type=Path, default=None, help="work folder (default: a temp one)")
    ap.add_argument("--sheet", type=Path, default=None,
                    help="write a PNG of mouths: source | previous renderer | this one")
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    model = load_model(args.model or default_model_path())
    base_model = load_model(args.baseline_model) if args.baseline_model else None
    seen = clips_seen(model) | (clips_seen(base_model) if base_model else set())
    clips = [c for c in list_clips(args.data) if c.name not in seen][: args.clips]
    if not clips:
        print("no clip of DATA is unseen by the model", file=sys.stderr)
        return 1
    out = args.out or Path(tempfile.mkdtemp(prefix="render-fidelity-"))
    det = FaceDetector(args.detector)
    tracks = tracks_for(model, clips, args.tracks or out / "tracks", det)
    frames = [read_frames(c.video)[: t.n_frames] for c, t in zip(clips, tracks, strict=True)]
    result = {"clips": len(clips), "model_id": model.model_id}
    result.update(quality(model, frames, tracks, old=False))
    if base_model is None:
        base = quality(model, frames, tracks, old=True)
    else:
        btracks = tracks_for(base_model, clips, out / "baseline-tracks", det)
        base = quality(base_model, frames, btracks, old=False)
        result["baseline_model_id"] = base_model.model_id
    result.update({f"baseline_{k}": v for k, v in base.items()})
    if args.sheet:
        write_png(args.sheet, mouth_sheet(model, frames[:5], tracks[:5]))
    result["render_fps_360x288"] = render_fps(model, tracks, (288, 360))
    result["render_fps_720x576"] = render_fps(model, tracks, (576, 720))
    result["load_avg"] = os.getloadavg()[0]
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
