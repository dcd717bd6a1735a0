#!/usr/bin/env python3
"""Rebuild the bundled default speaker from scratch with the project's own pipeline.

    python tools/build_default_speaker.py --corpus ../shared/data/grid_s1 --work /tmp/speaker \\
        [--detector ../shared/data/models/face_detection_yunet_2026may.onnx] [--install]

Steps (each a ``vsynth`` command, each resumable through its own outputs in WORK):
calibrate (100 dlib-labelled frames from every 8th clip -> model, tracking calibrated),
track every clip, force-align every clip to phones, build the codebook. ``--install``
copies the model and codebook (float16) into vsynth/data/, where ``vsynth say`` finds them.
Deterministic for a given corpus: seeds are fixed and every step sorts its inputs.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def run(*argv: str) -> int:
    """One ``vsynth`` step in a fresh process (each step loads its own libraries)."""
    print("+ vsynth", " ".join(argv), file=sys.stderr, flush=True)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(REPO), *filter(None, [os.environ.get("PYTHONPATH")])]))
    return subprocess.call([sys.executable, "-m", "vsynth.cli", *argv], env=env)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--corpus", required=True, help="corpus folder (video/*.mpg, align/*)")
    ap.add_argument("--work", required=True, help="working folder for every intermediate")
    ap.add_argument("--detector", help="YuNet .onnx for face detection (else Haar)")
    ap.add_argument("--install", action="store_true", help="copy the results to vsynth/data")
    args = ap.parse_args()
    work = Path(args.work)
    model = work / "calibration" / "model.npz"
    det = ["--detector", args.detector] if args.detector else []
    if not model.is_file():
        if run("calibrate", args.corpus, "-o", str(work / "calibration"), "--frames", "100",
               "--every", "8", *det):
            return 1
    rc = run("track", args.corpus, "-m", str(model), "-o", str(work / "tracks"), *det)
    if rc not in (0, 1):  # 1: some frames lost (reported); the codebook interpolates them
        return rc
    if run("align", args.corpus, "-o", str(work / "alignments")) not in (0, 1):
        return 1
    codebook = work / "codebook.npz"
    if run("codebook", "build", "--tracks", str(work / "tracks"), "--alignments",
           str(work / "alignments"), "-m", str(model), "-o", str(codebook)) not in (0, 1):
        return 1
    if args.install:
        sys.path.insert(0, str(REPO))
        from vsynth.codebook import load_codebook
        from vsynth.model import load_model

        data = REPO / "vsynth" / "data"
        load_model(model).save(data / "default_model.npz", float16=True)
        load_codebook(codebook).save(data / "default_codebook.npz", float16=True)
        shutil.copy(work / "calibration" / "montage.png", work / "montage-installed.png")
        print(f"installed the default speaker into {data}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
