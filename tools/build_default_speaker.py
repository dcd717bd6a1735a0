#!/usr/bin/env python3
"""Rebuild the bundled default speaker from GRID s1 with ``vsynth speaker build``.

    python tools/build_default_speaker.py --corpus ../shared/data/grid_s1 --work /tmp/speaker \\
        [--detector ../shared/data/models/face_detection_yunet_2026may.onnx] [--install] \\
        [BUILD OPTION ...]

The recipe: 100 dlib-labelled calibration frames from every 8th clip -> model; draft tracks
of the training clips (``tools/split_corpus.py``'s train half, so the benches' test clips
stay unseen) -> the model refined on them with its mouth detail bank; every clip tracked
with the refined model and force-aligned; the codebook; the stream coding (keyframe every
50 frames) fitted on the usable tracks of the train half only (the clips the model learned
from), so the clips the benches play to the codec are new to the coding too; model and
codebook stored as float16. WORK is the speaker folder (resumable: re-running redoes only
what changed). ``--install`` copies its model and codebook into vsynth/data/, where
``vsynth say`` finds them. Further arguments go to ``vsynth speaker
build`` (e.g. ``-j 2``, ``--dask local:2``). Deterministic: every job runs single-threaded
with fixed seeds.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def clip_names(corpus: Path) -> list[str]:
    return sorted(p.stem for p in (corpus / "video").glob("*.mpg"))


def split_test(names: list[str], every: int = 5, offset: int = 1) -> list[str]:
    """The test half of tools/split_corpus.py (its --test-every 5 --offset 1 defaults)."""
    return names[offset::every]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--corpus", required=True, type=Path, help="GRID s1 folder")
    ap.add_argument("--work", required=True, type=Path, help="the speaker folder to build")
    ap.add_argument("--detector", help="YuNet .onnx for face detection (else Haar)")
    ap.add_argument("--install", action="store_true", help="copy the results to vsynth/data")
    args, extra = ap.parse_known_args()
    names = clip_names(args.corpus)
    argv = ["speaker", "build", str(args.corpus), "-o", str(args.work), "--frames", "100",
            "--every", "8", "--keyframe-interval", "50", "--float16",
            "--refine-exclude", *split_test(names), "--coding-exclude", *split_test(names),
            *(["--detector", args.detector] if args.detector else []), *extra]
    print("+ vsynth", " ".join(argv), file=sys.stderr, flush=True)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(REPO), *filter(None, [os.environ.get("PYTHONPATH")])]))
    rc = subprocess.call([sys.executable, "-m", "vsynth.cli", *argv], env=env)
    if rc not in (0, 1):  # 1: some clips left out (listed in speaker.json); the rest is built
        return rc
    if args.install:
        files = json.loads((args.work / "speaker.json").read_text())["files"]
        data = REPO / "vsynth" / "data"
        shutil.copy(args.work / files["model"], data / "default_model.npz")
        shutil.copy(args.work / files["codebook"], data / "default_codebook.npz")
        print(f"installed the default speaker into {data}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
