"""Benchmark: forced-align every GRID clip and compare word boundaries with the corpus.

    python tools/bench/align.py --data ../shared/data/grid_s1 [--jobs 2] [--constrain]

The word boundaries implied by the phone alignment are compared with the corpus
``.align`` word boundaries (every word start and end; silences skipped). The last line
printed is JSON: ``{"clips", "median_word_boundary_err_ms", "p90_word_boundary_err_ms",
"within_50ms", "seconds_per_clip", ...}``; ``seconds_per_clip`` is wall time over the
number of clips with all workers running (``cpu_seconds_per_clip`` is one worker's time
for one clip, model loading included).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from vsynth.speech.batch import align_corpus, boundary_summary, find_clips  # noqa: E402


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", type=Path, default=REPO.parent / "shared" / "data" / "grid_s1",
                   help="GRID speaker folder (video/, align/)")
    p.add_argument("--jobs", type=int, default=None, help="worker processes (default: cores)")
    p.add_argument("--limit", type=int, default=None, help="only the first N clips")
    p.add_argument("--constrain", action="store_true",
                   help="align phones inside the .align word spans (boundaries then agree "
                        "by construction; for timing only)")
    p.add_argument("--out", type=Path, default=Path("/tmp/vsynth-align/bench"),
                   help="where the TextGrids go")
    args = p.parse_args(argv)
    if not (args.data / "video").is_dir():
        print(f"no GRID data at {args.data}", file=sys.stderr)
        return 66
    clips = [c for c in find_clips(args.data) if c.align is not None]
    if args.limit:
        clips = clips[: args.limit]
    t0 = time.perf_counter()
    results = align_corpus(clips, args.out, jobs=args.jobs, constrain=args.constrain)
    wall = time.perf_counter() - t0
    s = boundary_summary(results)
    for r in results:
        if r.error:
            print(f"FAILED {r.name}: {r.error}", file=sys.stderr)
    out = {
        "clips": s["clips"],
        "failed": s["failed"],
        "boundaries": s["boundaries"],
        "median_word_boundary_err_ms": s["median_word_boundary_err_ms"],
        "p90_word_boundary_err_ms": s["p90_word_boundary_err_ms"],
        "within_50ms": s["within_50ms"],
        "seconds_per_clip": round(wall / max(len(clips), 1), 4),
        "cpu_seconds_per_clip": s["seconds_per_clip"],
        "constrained": bool(args.constrain),
    }
    print(json.dumps(out))
    return 0 if not s["failed"] else 1


if __name__ == "__main__":
    sys.exit(main())
