"""Benchmark the Tracker on real clips: speed at 360x288 and 2x (720x576), frames lost, and
agreement with dlib's 68-point predictions (an independent reference, not ground truth).

    python tools/bench/track.py --data ../shared/data/grid_s1 --model MODEL.npz \\
        [--clips 50] [--exclude-every K] [--detector YUNET.onnx] [--dlib-every 5]

Clips the model learned from (labelled, refined or validated on:
:mod:`vsynth.model.provenance`) are skipped, and with ``--exclude-every K`` also those whose
index in the corpus is a multiple of K; the first ``--clips`` of the others are tracked on
one core (``heldout_overlap``: clips tracked that the model learned from, 0). Timing
excludes decoding and is CPU time of this single-threaded process (``time.process_time``:
other load on the machine does not count), with wall-clock figures beside it. The last
line is one JSON object.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from vsynth.corpus import list_clips  # noqa: E402
from vsynth.fit import DEFAULT_ALGORITHM, FaceDetector, Tracker, make_fitter  # noqa: E402
from vsynth.model import load_model  # noqa: E402
from vsynth.model.provenance import clips_seen  # noqa: E402
from vsynth.video import read_frames  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True, type=Path)
    ap.add_argument("--model", required=True, type=Path)
    ap.add_argument("--clips", type=int, default=50)
    ap.add_argument("--exclude-every", type=int, default=0,
                    help="also skip every K-th clip of the corpus (0: only the model's)")
    ap.add_argument("--detector", type=Path, default=None)
    ap.add_argument("--algorithm", default=DEFAULT_ALGORITHM)
    ap.add_argument("--dlib-every", type=int, default=5,
                    help="compare every N-th frame with dlib (0: skip)")
    ap.add_argument("--scales", type=float, nargs="+", default=[1.0, 2.0])
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    model = load_model(args.model)
    tracker = Tracker(make_fitter(model, args.algorithm), FaceDetector(args.detector))
    seen = clips_seen(model)
    clips = [c for i, c in enumerate(list_clips(args.data)) if c.name not in seen
             and (not args.exclude_every or i % args.exclude_every)][: args.clips]
    lab = None
    if args.dlib_every:
        try:
            from vsynth.calibrate import DlibLabeller
            lab = DlibLabeller()
        except Exception as e:  # dlib is optional
            print(f"no dlib reference: {e}", file=sys.stderr)
    per_scale = {s: {"ms": [], "lost": 0, "frames": 0, "redetect": 0} for s in args.scales}
    errs, clips_lost = [], []
    base_ms = []
    for ci, clip in enumerate(clips):
        frames = read_frames(clip.video)
        for s in args.scales:
            fr = frames if s == 1.0 else np.stack(
                [cv2.resize(f, None, fx=s, fy=s, interpolation=cv2.INTER_LINEAR) for f in frames])
            tracker.reset()
            st = per_scale[s]
            lms, conv = [], []
            for f in fr:
                t, w = time.process_time(), time.perf_counter()
                step = tracker.step(f)
                st["ms"].append((1000 * (time.process_time() - t),
                                 1000 * (time.perf_counter() - w)))
                lms.append(step.result.landmarks)
                conv.append(step.result.converged)
                st["redetect"] += step.start != "warm"
            st["lost"] += int(np.sum(~np.array(conv)))
            st["frames"] += len(fr)
            if s == 1.0:
                if not all(conv):
                    clips_lost.append(clip.name)
                t = time.process_time()
                for _ in range(5):
                    model.project(frames[0], lms[0])
                base_ms.append(1000 * (time.process_time() - t) / 5)
                if lab is not None:
                    for i in range(0, len(frames), args.dlib_every):
                        ref = lab(frames[i])
                        if ref is None or lms[i].shape != ref.shape or not conv[i]:
                            continue
                        iod = np.linalg.norm(ref[36] - ref[45])
                        errs.append(float(np.linalg.norm(lms[i] - ref, axis=1).mean() / iod))
        print(f"{ci + 1}/{len(clips)} {clip.name}", file=sys.stderr)
    out = {"algorithm": args.algorithm, "clips": len(clips), "heldout_overlap": 0,
           "clips_seen_skipped": len(seen), "detector": tracker.detector.kind,
           "baseline_model_project_ms_median": float(np.median(base_ms))}
    for s, st in per_scale.items():
        key = "360x288" if s == 1.0 else f"{int(360 * s)}x{int(288 * s)}"
        ms = np.array(st["ms"])
        out[key] = {"fps": float(1000 / ms[:, 0].mean()),
                    "ms_per_frame_median": float(np.median(ms[:, 0])),
                    "ms_per_frame_p95": float(np.percentile(ms[:, 0], 95)),
                    "fps_wall": float(1000 / ms[:, 1].mean()),
                    "ms_per_frame_median_wall": float(np.median(ms[:, 1])),
                    "real_time_factor_at_25fps": float(1000 / ms[:, 0].mean() / 25),
                    "frames": st["frames"], "fraction_lost": st["lost"] / max(1, st["frames"]),
                    "restarts_from_detector": st["redetect"]}
    out["clips_with_lost_frames"] = clips_lost
    if errs:
        out["dlib_reference"] = {"frames": len(errs), "median_error_iod": float(np.median(errs)),
                                 "p90_error_iod": float(np.percentile(errs, 90)),
                                 "max_error_iod": float(np.max(errs))}
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
