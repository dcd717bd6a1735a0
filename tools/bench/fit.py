"""Benchmark the AAM fitters by k-fold cross-validation on labelled images of one person.

    python tools/bench/fit.py --images DIR [--folds 5] [--detector YUNET.onnx] \
        [--eye-corners I J]

DIR holds images of one person (any size) with ``.pts`` or ``.ljson`` landmarks (any point
count; ``--eye-corners`` names the outer eye corners, iBUG 36 and 45 by default). Images
named ``CLIP_fNNN`` (calibration frames) are grouped by clip: the frames of one clip are
never in both the training and the test folds. For each fold a model is built on the other
folds at the default reference-frame size (and its fitter calibrated on them: the
detector's box-to-shape map and the failure threshold), then every held-out image is fitted
from (a) the detector start (an image where the detector finds no face counts as a failed
fit, error infinite) and (b) seeded ±5% and ±10% similarity perturbations of its true shape
(scale 1 ± f, rotation ± 100 f degrees, translation ± f of the shape's mean bounding-box
side, about the centroid). Error = mean point-to-point distance / outer-eye-corner distance.
A warm-started tracking step is timed from the converged fit moved by a ±2% perturbation.
Failure AUC: residuals of the good detector-start fits (error < 0.05) against fits on the
same images with the face blanked out and fits started one face width off. The last line is
one JSON object.

Times are CPU time of this (single-threaded) process, ``time.process_time``, so that other
load on the machine does not count; wall-clock medians are reported beside them
(``*_wall``).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from vsynth.fit import (  # noqa: E402
    DEFAULT_ALGORITHM,
    FITTERS,
    FaceDetector,
    blank_face,
    calibrate_fitter,
    make_fitter,
)
from vsynth.geometry import (
    ImagePyramid,  # noqa: E402
    read_landmarks,  # noqa: E402
)
from vsynth.model import build_face_model  # noqa: E402


def clip_of(name: str) -> str:
    """The source clip of a calibration frame ``CLIP_fNNN.png`` (else the image itself)."""
    stem = Path(name).stem
    head, sep, tail = stem.rpartition("_f")
    return head if sep and tail.isdigit() else stem


def group_folds(names, k: int) -> np.ndarray:
    """Fold (n,) of each image: whole clips to a fold, clips dealt round in sorted order."""
    groups = sorted({clip_of(n) for n in names})
    index = {g: i % k for i, g in enumerate(groups)}
    return np.array([index[clip_of(n)] for n in names])


def load_images(folder: Path):
    ims, pts, names = [], [], []
    for p in sorted(folder.iterdir()):
        if p.suffix.lower() not in (".png", ".jpg", ".jpeg", ".bmp"):
            continue
        for ext in (".pts", ".ljson"):
            lm = p.with_suffix(ext)
            if lm.is_file():
                ims.append(cv2.imread(str(p)))
                pts.append(read_landmarks(lm))
                names.append(p.name)
                break
    return ims, np.stack(pts), names


def clocks():
    return time.process_time(), time.perf_counter()


def since(t0):
    c, w = clocks()
    return 1000 * (c - t0[0]), 1000 * (w - t0[1])


def perturb(shape: np.ndarray, f: float, rng) -> np.ndarray:
    c = shape.mean(0)
    s = 1 + rng.uniform(-f, f)
    th = np.deg2rad(rng.uniform(-100 * f, 100 * f))
    size = float(np.mean(shape.max(0) - shape.min(0)))
    t = rng.uniform(-f, f, 2) * size
    R = s * np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    return (shape - c) @ R.T + c + t


def error(fit, truth, corners) -> float:
    i, j = corners
    return float(np.linalg.norm(fit - truth, axis=1).mean() / np.linalg.norm(truth[i] - truth[j]))


def auc(pos_scores, neg_scores) -> float:
    """P(score of a failure > score of a good fit); ties count half."""
    p = np.asarray(pos_scores)[:, None]
    n = np.asarray(neg_scores)[None, :]
    return float(((n > p).sum() + 0.5 * (n == p).sum()) / (p.size * n.size))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--images", required=True, type=Path)
    ap.add_argument("--folds", type=int, default=5)
    ap.add_argument("--detector", type=Path, default=None, help="YuNet .onnx (default Haar)")
    ap.add_argument("--eye-corners", type=int, nargs=2, default=(36, 45), metavar=("I", "J"))
    ap.add_argument("--algorithms", nargs="+", default=list(FITTERS))
    ap.add_argument("--draws", type=int, default=2, help="perturbed starts per image and level")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-images", type=int, default=None)
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    ims, pts, names = load_images(args.images)
    if args.max_images:
        ims, pts, names = ims[: args.max_images], pts[: args.max_images], names[: args.max_images]
    n = len(ims)
    if n < 2 * args.folds:
        print(f"need at least {2 * args.folds} labelled images, found {n}", file=sys.stderr)
        return 2
    detector = FaceDetector(args.detector)
    folds = group_folds(names, args.folds)
    if len(set(folds.tolist())) < args.folds:
        print(f"only {len(set(folds.tolist()))} clips: cannot make {args.folds} folds",
              file=sys.stderr)
        return 2
    stats = {a: {"fit_ms": [], "track_ms": [], "err_det": [], "err": {0.05: [], 0.10: []},
                 "good_res": [], "bad_res": [], "det_conv": [], "missed": 0}
             for a in args.algorithms}
    base_ms, det_ms = [], []
    for k in range(args.folds):
        tr, te = np.flatnonzero(folds != k), np.flatnonzero(folds == k)
        t0 = time.perf_counter()
        model = build_face_model([ims[i] for i in tr], pts[tr])
        print(f"fold {k}: model {model.n_shape} shape / {model.n_appearance} appearance "
              f"components ({time.perf_counter() - t0:.1f} s)", file=sys.stderr)
        for a in args.algorithms:
            fitter = make_fitter(model, a)
            calibrate_fitter(fitter, [ims[i] for i in tr], pts[tr], detector)
            st = stats[a]
            rng = np.random.default_rng(args.seed + k)
            for i in te:
                im, truth = ims[i], pts[i]
                t = clocks()
                box = detector.detect(im)
                det_ms.append(since(t))
                t = clocks()
                model.project(im, truth)
                base_ms.append(since(t))
                if box is None:            # no start: this image's fit failed
                    st["err_det"].append(np.inf)
                    st["det_conv"].append(False)
                    st["missed"] += 1
                    r_landmarks = truth
                else:
                    t = clocks()
                    r = fitter.fit(im, detector.initial_pose(box, model))
                    st["fit_ms"].append(since(t))
                    e = error(r.landmarks, truth, args.eye_corners)
                    st["err_det"].append(e)
                    st["det_conv"].append(r.converged)
                    if e < 0.05:
                        st["good_res"].append(r.residual)
                    r_landmarks = r.landmarks
                # A warm-started tracking step as the Tracker runs it.
                warm = perturb(r_landmarks, 0.02, rng)
                t = clocks()
                pyr = ImagePyramid(im)
                fitter.fit(pyr, warm, (0,), (3,))
                st["track_ms"].append(since(t))
                for f in (0.05, 0.10):
                    for _ in range(args.draws):
                        rr = fitter.fit(im, perturb(truth, f, rng))
                        st["err"][f].append(error(rr.landmarks, truth, args.eye_corners))
                # Failures: the face blanked out; a start one face width off.
                st["bad_res"].append(fitter.fit(blank_face(im, truth), truth).residual)
                w = float(np.ptp(truth[:, 0]))
                off = truth + np.array([w * (1 if truth[:, 0].mean() < im.shape[1] / 2
                                             else -1), 0.0])
                st["bad_res"].append(fitter.fit(im, off, (0,), (4,)).residual)
    out = {}
    for a, st in stats.items():
        e10 = np.array(st["err"][0.10])
        e05 = np.array(st["err"][0.05])
        fit_ms, track_ms = np.array(st["fit_ms"]), np.array(st["track_ms"])
        out[a] = {"ms_per_fit_median": float(np.median(fit_ms[:, 0])),
                  "ms_per_frame_tracking_median": float(np.median(track_ms[:, 0])),
                  "ms_per_fit_median_wall": float(np.median(fit_ms[:, 1])),
                  "ms_per_frame_tracking_median_wall": float(np.median(track_ms[:, 1])),
                  "median_error_iod": float(np.median(st["err_det"])),
                  "converged_under_005_from_10pct": float((e10 < 0.05).mean()),
                  "failure_auc": auc(st["good_res"], st["bad_res"]),
                  "median_error_iod_from_5pct": float(np.median(e05)),
                  "median_error_iod_from_10pct": float(np.median(e10)),
                  "converged_under_005_from_5pct": float((e05 < 0.05).mean()),
                  "detector_start_under_005": float((np.array(st["err_det"]) < 0.05).mean()),
                  "detector_start_flagged_converged": float(np.mean(st["det_conv"])),
                  "detector_missed": st["missed"],
                  "p90_error_iod_detector": float(np.percentile(st["err_det"], 90))}
    top = dict(out.get(DEFAULT_ALGORITHM, next(iter(out.values()))))
    top.update({"algorithm": DEFAULT_ALGORITHM if DEFAULT_ALGORITHM in out else next(iter(out)),
                "algorithms": out, "n_images": n, "folds": args.folds,
                "n_clips": len({clip_of(x) for x in names}),
                "image_size_median": [int(np.median([im.shape[1] for im in ims])),
                                      int(np.median([im.shape[0] for im in ims]))],
                "face_width_px_median": float(np.median(np.ptp(pts[:, :, 0], axis=1))),
                "n_points": int(pts.shape[1]),
                "detector": detector.kind,
                "detector_ms_median": float(np.median(np.array(det_ms)[:, 0])),
                "baseline_model_project_ms_median": float(np.median(np.array(base_ms)[:, 0])),
                "baseline_model_project_ms_median_wall": float(np.median(
                    np.array(base_ms)[:, 1])),
                "timing": "CPU ms of one single-threaded process (time.process_time)"})
    for a in out:
        out[a]["fit_vs_project_ratio"] = out[a]["ms_per_fit_median"] / \
            top["baseline_model_project_ms_median"]
        out[a]["tracking_vs_project_ratio"] = out[a]["ms_per_frame_tracking_median"] / \
            top["baseline_model_project_ms_median"]
    print(json.dumps(top))
    return 0


if __name__ == "__main__":
    sys.exit(main())
