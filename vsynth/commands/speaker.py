"""``vsynth speaker build|info``: a speaker folder from raw recordings, in one command."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

from vsynth.commands.options import given

log = logging.getLogger("vsynth.speaker")

DESCRIPTION = """\
Build a speaker folder from a corpus of recordings (GRID-style video/ + align/ folders, or
media files with NAME.txt transcripts): calibration frames with proposed landmarks and a
review montage, the face model, draft tracks and the model refined on them (vsynth model
refine), a track and a phone alignment per clip, the codebook and its learned synthesis
model (vsynth codebook learn), the stream coding, and
speaker.json (ids, content hashes, counts, failures, timings). Use the
folder with 'vsynth say -s DIR' or as the daemons' model.

Every job is keyed by a hash of its inputs' contents and settings: a re-run (after an
interruption, an extension of the corpus, a changed option or a corrected .pts in
calibration/) redoes only what changed. Failed clips are listed with their reason and the
rest completes (exit 1).

Work runs on single-threaded worker processes: on this machine (-j N, the default), on a
Dask LocalCluster (--dask local:N) or on a Dask cluster (--scheduler tcp://HOST:8786;
pip install 'vsynth[dask]'). Every worker must see the corpus and the output folder at the
same paths (a shared filesystem) and run the same vsynth; results are identical on every
backend."""


def register(sub) -> None:
    p = sub.add_parser("speaker", help="build a speaker folder from recordings, or describe one",
                       description="Build or inspect a speaker folder.")
    s = p.add_subparsers(dest="speaker_command", metavar="ACTION", required=True)
    b = s.add_parser("build", help="calibrate, model, track, align, codebook, stream coding",
                     description=DESCRIPTION,
                     formatter_class=argparse.RawDescriptionHelpFormatter)
    b.add_argument("corpus", type=Path, help="corpus folder")
    b.add_argument("-o", "--out", type=Path, required=True, help="speaker folder to write")
    g = b.add_argument_group("where the work runs")
    g.add_argument("-j", "--jobs", type=int, help="local worker processes (default: cores)")
    g.add_argument("--dask", metavar="local:N", help="a Dask LocalCluster of N workers")
    g.add_argument("--scheduler", metavar="tcp://HOST:8786", help="a running Dask scheduler")
    g = b.add_argument_group("calibration and model")
    g.add_argument("--frames", type=int, default=100, help="frames to label (default 100)")
    g.add_argument("--every", type=int, default=8,
                   help="calibrate on every K-th clip, sorted by name (default 8)")
    g.add_argument("--stride", type=int, default=3,
                   help="every S-th frame of a clip is a candidate (default 3)")
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--recalibrate", action="store_true",
                   help="relabel although calibration/ has labels (hand-edited .pts stay)")
    g.add_argument("--detector", metavar="YUNET.onnx",
                   help="YuNet face detector for tracking (default: OpenCV's Haar cascade)")
    for part in ("shape", "appearance", "combined"):
        g.add_argument(f"--{part}-variance", type=float, default=0.98,
                       help=f"share of {part} variance kept (default 0.98)")
    g = b.add_argument_group("refining the model on tracked frames (vsynth model refine)")
    g.add_argument("--no-refine", action="store_true",
                   help="keep the model as built from the labels (no draft tracks, no "
                        "refinement, no detail bank)")
    g.add_argument("--refine-frames", type=int, default=2000,
                   help="tracked frames to refine on, spread over the clips (2000)")
    g.add_argument("--refine-components", type=int,
                   help="appearance components (default: as many as the built model)")
    g.add_argument("--refine-exemplars", type=int, default=1000,
                   help="frames in the mouth detail bank (1000)")
    g.add_argument("--refine-exclude", nargs="+", default=[], metavar="CLIP",
                   help="clips kept out of the refinement (e.g. a benchmark's test clips)")
    g = b.add_argument_group("tracking, alignment, codebook")
    g.add_argument("--algorithm", help="fitting algorithm: cootes-gd (default) or "
                                       "project-out-ic")
    g.add_argument("--min-frames", type=int, default=1, metavar="N",
                   help="refuse (as truncated) a clip of fewer than N frames (74 for GRID)")
    g.add_argument("--constrain", action="store_true",
                   help="align phones inside the word spans of the .align files")
    g.add_argument("--max-lost", type=float, default=0.2,
                   help="leave out of the codebook sentences with more lost frames (0.2)")
    g.add_argument("--nu", type=float, help="similarity spread (default: from the data)")
    g = b.add_argument_group("learned synthesis (vsynth codebook learn)")
    g.add_argument("--no-learn", action="store_true",
                   help="leave the learned synthesis model out (unit selection only)")
    g.add_argument("--learn-grid", choices=["full", "quick"], default="full",
                   help="settings searched on validation sentences: full (minutes of CPU "
                        "on a few hundred sentences) or quick")
    g = b.add_argument_group("stream coding (vsynth codec fit)")
    g.add_argument("--bitrate", type=float,
                   help="payload bit/s (default: the shipped link rate)")
    g.add_argument("--keyframe-interval", type=int, default=25, help="frames (25)")
    g.add_argument("--bundle", type=int,
                   help="frames a packet (default: the shipped sender's, 6)")
    g.add_argument("--calibrate-tracks", type=int, default=30,
                   help="tracks coded to calibrate the rate (30)")
    g.add_argument("--quant-offset", type=float,
                   help="quantiser rounding offset (default: the shipped one)")
    g.add_argument("--coding-exclude", nargs="+", default=[], metavar="CLIP",
                   help="clips kept out of the coding fit (e.g. a benchmark's held-out set)")
    b.add_argument("--float16", action="store_true",
                   help="store model and codebook at half size (as the bundled speaker)")
    b.set_defaults(func=run_build)
    i = s.add_parser("info", help="summarise a speaker folder's manifest")
    i.add_argument("folder", type=Path)
    i.set_defaults(func=run_info)


def run_build(args) -> int:
    # here, not at the top: --help stays free of numpy
    from vsynth.speaker.build import BuildOptions, build_speaker
    from vsynth.speaker.pipeline import coding_defaults  # here too: it imports the coding pipeline

    options = BuildOptions(
        frames=args.frames, every=args.every, stride=args.stride, seed=args.seed,
        recalibrate=args.recalibrate,
        detector=str(Path(args.detector).resolve()) if args.detector else None,
        model={f"{k}_variance": getattr(args, f"{k}_variance")
               for k in ("shape", "appearance", "combined")},
        refine=not args.no_refine,
        refine_options={"frames": args.refine_frames, "components": args.refine_components,
                        "exemplars": args.refine_exemplars},
        refine_exclude=sorted(args.refine_exclude),
        algorithm=args.algorithm, min_frames=args.min_frames, constrain=args.constrain,
        max_lost=args.max_lost, nu=args.nu,
        coding={**coding_defaults(), **given(
            bitrate=args.bitrate, bundle=args.bundle, keyframe_interval=args.keyframe_interval,
            calibrate_tracks=args.calibrate_tracks, quant_offset=args.quant_offset)},
        coding_exclude=sorted(args.coding_exclude), learn=not args.no_learn,
        learn_grid=args.learn_grid, float16=args.float16)
    m = build_speaker(args.corpus, args.out, options, args.jobs, args.dask, args.scheduler)
    for f in m["failures"]:
        log.error("%s %s: %s", f["stage"], f["clip"], f["reason"])
    for r in m["requeued"]:
        log.warning("%s %s: re-run after %d worker death(s)", r["stage"], r["clip"],
                    r["lost_workers"])
    print(json.dumps(_summary(m)))
    log.info("speaker ready: vsynth say -s %s \"...\" -o out.mp4", Path(args.out).resolve())
    return 1 if m["failures"] else 0


def _summary(m: dict) -> dict:
    return {"model_id": m["model_id"], "codebook_id": m["codebook_id"],
            "coding_table": m["coding_table"], "clips": m["clips"],
            "failures": len(m["failures"]), "requeued": len(m["requeued"]),
            "ran": {s: v["ran"] for s, v in m["stages"].items()},
            "build_s": m["timings"]["build_s"]}


def run_info(args) -> int:
    # here, not at the top: --help stays free of numpy
    from vsynth.speaker.build import speaker_info

    json.dump(speaker_info(args.folder), sys.stdout, indent=1)
    print()
    return 0
