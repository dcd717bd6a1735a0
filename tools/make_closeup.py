#!/usr/bin/env python3
"""Turn a GRID-layout corpus into a head-mounted-camera close-up corpus at 720x576.

    python tools/make_closeup.py ../shared/data/grid_s1 /tmp/closeup [--clips 40] \\
        [--every 8] [--face-width 400] [--size 720 576]

For each clip: dlib's 68 points are found on every source frame; one fixed similarity
(scale and shift, no rotation) per clip puts the clip's median face at ``--face-width``
pixels (jaw width, iBUG points 0-16) in the middle of a ``--size`` frame, and every frame is
warped with it (bicubic). Written into OUT, in the GRID layout the rest of vsynth reads:

- ``video/NAME.mp4``: H.264 + AAC (the clip's own audio, resampled to 44.1 kHz mono);
- ``align/NAME.align``: the word timings, copied;
- ``reference/NAME.npy``: float32 (n_frames, 68, 2), 0-based ``(x, y)`` in the new frame:
  the source landmarks mapped by the same similarity (NaN where dlib found no face).

Clips already written are skipped (re-runs are cheap); every file is written atomically.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from vsynth.calibrate import DlibLabeller  # noqa: E402
from vsynth.corpus import list_clips  # noqa: E402
from vsynth.errors import VsynthError  # noqa: E402
from vsynth.npzfile import atomic_path  # noqa: E402
from vsynth.speech.audio import load_audio  # noqa: E402
from vsynth.video import VideoWriter, read_frames  # noqa: E402

AUDIO_RATE = 44100


def closeup_transform(landmarks: np.ndarray, face_width: float, size: tuple[int, int]
                      ) -> np.ndarray:
    """The 2x3 affine (scale, shift) putting a clip's median face in the frame's middle.

    Parameters
    ----------
    landmarks : ndarray, shape (n_frames, 68, 2)
        Source landmarks (NaN rows for frames without a face).
    face_width : float
        Target jaw width (points 0-16) in output pixels.
    size : (width, height)
        Output frame size.
    """
    ok = np.all(np.isfinite(landmarks), axis=(1, 2))
    if not ok.any():
        raise ValueError("no frame of the clip has a face")
    lm = landmarks[ok]
    width = float(np.median(np.ptp(lm[:, :17, 0], axis=1)))
    lo, hi = np.median(lm.min(1), 0), np.median(lm.max(1), 0)
    centre = 0.5 * (lo + hi)
    s = face_width / width
    w, h = size
    return np.array([[s, 0, w / 2 - s * centre[0]], [0, s, h / 2 - s * centre[1]]])


def make_clip(clip, out: Path, labeller, face_width: float, size: tuple[int, int]) -> int:
    """Write one clip's close-up video, alignment and reference landmarks; returns frames."""
    frames = read_frames(clip.video)
    lms = []
    for f in frames:
        p = labeller(f)
        lms.append(np.full((68, 2), np.nan) if p is None else p)
    lms = np.stack(lms)
    M = closeup_transform(lms, face_width, size)
    ref = (lms @ M[:, :2].T + M[:, 2]).astype(np.float32)
    audio = load_audio(clip.video, AUDIO_RATE)
    with VideoWriter(out / "video" / f"{clip.name}.mp4", 25.0, crf=16, preset="medium",
                     audio=audio, sample_rate=AUDIO_RATE) as w:
        for f in frames:
            w.write(cv2.warpAffine(f, M, size, flags=cv2.INTER_CUBIC,
                                   borderMode=cv2.BORDER_REPLICATE))
    if clip.align is not None:
        tmp, final = atomic_path(out / "align" / f"{clip.name}.align", ".align")
        shutil.copyfile(clip.align, tmp)
        tmp.replace(final)
    tmp, final = atomic_path(out / "reference" / f"{clip.name}.npy", ".npy")
    with open(tmp, "wb") as fh:
        np.save(fh, ref, allow_pickle=False)
    tmp.replace(final)
    return len(frames)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("corpus", type=Path, help="GRID-layout corpus (video/, align/)")
    ap.add_argument("out", type=Path, help="close-up corpus folder to write")
    ap.add_argument("--clips", type=int, default=0, help="at most this many clips (0: all)")
    ap.add_argument("--every", type=int, default=1, help="every K-th clip, sorted by name")
    ap.add_argument("--offset", type=int, default=0, help="first clip index for --every")
    ap.add_argument("--face-width", type=float, default=400.0,
                    help="jaw width of the face in output pixels (default 400)")
    ap.add_argument("--size", type=int, nargs=2, default=(720, 576), metavar=("W", "H"))
    args = ap.parse_args(argv)
    clips = list_clips(args.corpus)[args.offset::args.every]
    if args.clips:
        clips = clips[: args.clips]
    for sub in ("video", "align", "reference"):
        (args.out / sub).mkdir(parents=True, exist_ok=True)
    labeller = DlibLabeller()
    todo = [c for c in clips if not (args.out / "reference" / f"{c.name}.npy").is_file()]
    failed = []
    for clip in tqdm(todo, desc="close-ups", unit="clip"):
        try:
            make_clip(clip, args.out, labeller, args.face_width, tuple(args.size))
        except (ValueError, OSError, VsynthError) as e:
            failed.append(clip.name)
            print(f"{clip.name}: {e}", file=sys.stderr)
    print(f"{len(clips) - len(failed)} close-up clips in {args.out} "
          f"({len(todo) - len(failed)} new)", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
