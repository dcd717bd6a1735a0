#!/usr/bin/env python3
"""Benchmark the face model: build time, render speed, held-out reconstruction PSNR.

    python tools/bench/model.py --data ../shared/data/grid_s1

Calibrates 100 frames from every 8th clip (dlib labels), builds the model, then on dlib-labelled
frames of other clips measures shape-free and in-image PSNR. Render speed is the median over
repeats of one core (cv2.setNumThreads(1)) at 360x288 and 720x576, with a plain cv2.remap of a
full frame timed beside it as the baseline. Prints one JSON object as its last line.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from vsynth.calibrate import DlibLabeller, label_videos, read_labelled  # noqa: E402
from vsynth.corpus import list_clips  # noqa: E402
from vsynth.model import build_face_model, image_psnr, texture_psnr  # noqa: E402
from vsynth.render import Renderer, mode_sweep  # noqa: E402
from vsynth.video import read_frames  # noqa: E402


def _fps(fn, items, repeats=5):
    rates = []
    for _ in range(repeats):
        t = time.perf_counter()
        for x in items:
            fn(x)
        rates.append(len(items) / (time.perf_counter() - t))
    return statistics.median(rates)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="corpus folder (video/*.mpg)")
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--heldout-clips", type=int, default=20)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    clips = list_clips(args.data)
    train = clips[::8]
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        label_videos([c.video for c in train], tmp, args.frames)
        label_s = time.perf_counter() - t
        _, images, shapes = read_labelled(tmp)
    t = time.perf_counter()
    model = build_face_model(images, shapes)
    build_s = time.perf_counter() - t

    names = {c.name for c in train}
    lab = DlibLabeller()
    him, hsh = [], []
    for c in [c for c in clips if c.name not in names][:: max(1, 280 // args.heldout_clips)]:
        frames = read_frames(c.video)
        for i in range(0, len(frames), 8):
            p = lab(frames[i])
            if p is not None:
                him.append(frames[i])
                hsh.append(p)
    hsh = np.stack(hsh)
    curve = {k: float(np.mean(texture_psnr(model, him, hsh, k)))
             for k in (0, 5, 10, 20, 30, 50, model.n_appearance) if k <= model.n_appearance}

    traj = mode_sweep(model, "combined", 2, steps=10)
    out = {}
    for h, w in ((288, 360), (576, 720)):
        bg = cv2.resize(him[0], (w, h))
        r = Renderer(model, (h, w), background=bg)
        out[f"render_fps_{w}x{h}"] = _fps(r.frame, traj)
        mx, my = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
        out[f"baseline_remap_fps_{w}x{h}"] = _fps(
            lambda _, bg=bg, mx=mx, my=my: cv2.remap(bg, mx, my, cv2.INTER_LINEAR), traj)
    result = {
        "build_s": build_s, "label_s": label_s,
        **out,
        "heldout_psnr_db": curve[model.n_appearance],
        "heldout_image_psnr_db": float(np.mean(image_psnr(model, him, hsh))),
        "heldout_frames": len(him),
        "heldout_psnr_by_components": curve,
        "n_shape": model.n_shape, "n_appearance": model.n_appearance,
        "n_combined": model.n_combined, "reference_pixels": model.frame.n_pixels,
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
