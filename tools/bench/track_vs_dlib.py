"""Compare written track files with dlib's 68-point predictions on the same frames.

    python tools/bench/track_vs_dlib.py --data ../shared/data/grid_s1 --tracks TRACKS/ \\
        [--model MODEL] [--exclude-every K] [--every 5]

dlib is an independent reference, not ground truth. Clips the tracks' model (``--model``,
default the bundled one) learned from -- labelled, refined or validated on
(:mod:`vsynth.model.provenance`) -- are left out, and with ``--exclude-every K`` also those
whose corpus index is a multiple of K; ``tracks_of_another_model`` counts tracks whose
model id is not that model's (their provenance is not checked). Error = mean
point-to-point distance / distance between dlib's outer eye corners (36, 45). The last line
is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from vsynth.calibrate import DlibLabeller  # noqa: E402
from vsynth.corpus import list_clips  # noqa: E402
from vsynth.fit import load_track  # noqa: E402
from vsynth.model import load_model  # noqa: E402
from vsynth.model.provenance import clips_seen  # noqa: E402
from vsynth.paths import default_model_path  # noqa: E402
from vsynth.video import read_frames  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True, type=Path)
    ap.add_argument("--tracks", required=True, type=Path)
    ap.add_argument("--model", type=Path, default=None,
                    help="the model the tracks were made with (default: the bundled one)")
    ap.add_argument("--exclude-every", type=int, default=0,
                    help="also leave out every K-th clip of the corpus (0: only the model's)")
    ap.add_argument("--every", type=int, default=5)
    ap.add_argument("--max-clips", type=int, default=None)
    args = ap.parse_args(argv)
    lab = DlibLabeller()
    model = load_model(args.model or default_model_path())
    seen = clips_seen(model)
    clips = [c for i, c in enumerate(list_clips(args.data)) if c.name not in seen
             and (not args.exclude_every or i % args.exclude_every)]
    errs, per_clip, n_frames, n_lost, lossy, missing = [], {}, 0, 0, [], []
    other = 0
    for c in clips[: args.max_clips]:
        p = args.tracks / f"{c.name}.npz"
        if not p.is_file():
            missing.append(c.name)
            continue
        t = load_track(p)
        other += t.model_id.split(":")[0] != model.model_id
        n_frames += t.n_frames
        n_lost += len(t.lost)
        if len(t.lost):
            lossy.append(c.name)
        frames = read_frames(c.video)
        e = []
        for i in range(0, min(len(frames), t.n_frames), args.every):
            ref = lab(frames[i])
            if ref is None or not t.converged[i]:
                continue
            iod = np.linalg.norm(ref[36] - ref[45])
            e.append(float(np.linalg.norm(t.landmarks[i] - ref, axis=1).mean() / iod))
        errs += e
        per_clip[c.name] = float(np.median(e)) if e else None
    errs = np.array(errs)
    worst = sorted(((v, k) for k, v in per_clip.items() if v is not None), reverse=True)[:5]
    print(json.dumps({
        "clips": len(per_clip), "heldout_overlap": 0, "clips_seen_skipped": len(seen),
        "tracks_of_another_model": int(other), "frames": n_frames, "frames_lost": n_lost,
        "clips_with_lost_frames": lossy, "missing_tracks": missing,
        "frames_compared": int(errs.size),
        "median_error_iod_vs_dlib": float(np.median(errs)),
        "mean_error_iod_vs_dlib": float(errs.mean()),
        "p90_error_iod_vs_dlib": float(np.percentile(errs, 90)),
        "max_error_iod_vs_dlib": float(errs.max()),
        "worst_clips": [{"clip": k, "median_error_iod": v} for v, k in worst]}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
