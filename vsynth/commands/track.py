"""``vsynth track``: fit the face model to every frame of video clips, one track file a clip.

Exit code 0 when every clip was tracked with no lost frame; 1 when some clip failed (its
error is reported and the others still finish) or lost frames (the clips and frame counts
are reported; their track files are written, with the lost frames flagged).
"""

from __future__ import annotations

from pathlib import Path

from vsynth.commands.options import (
    input_dir,
    input_file,
    input_path,
    output_dir,
    output_path,
    positive_int,
)

__all__ = ["register", "run"]


def register(sub) -> None:
    p = sub.add_parser(
        "track", help="track video clips into model parameters (one track file a clip)",
        description="Fit the face model to every frame of each VIDEO (files, or corpus "
                    "folders with video/*.mpg) and write OUTPUT/NAME.npz per clip. Finished "
                    "clips (a readable track file made with the same model) are skipped, so "
                    "an interrupted run resumes. Exit 1 if a clip failed or lost frames.")
    p.add_argument("videos", nargs="+", type=input_path, metavar="VIDEO",
                   help="video files or corpus folders")
    p.add_argument("-m", "--model", type=input_file, required=True, help="face model .npz")
    p.add_argument("-o", "--output", type=output_dir, default="tracks",
                   help="folder for track files")
    p.add_argument("--detector", type=input_file, metavar="PATH",
                   help="YuNet .onnx for cv2.FaceDetectorYN (default: OpenCV's Haar cascade)")
    p.add_argument("--algorithm", default=None,
                   help="fitting algorithm: cootes-gd (the paper's, default) or "
                        "project-out-ic")
    p.add_argument("-j", "--jobs", type=positive_int, default=None,
                   help="parallel worker processes (default: the available cores)")
    p.add_argument("--force", action="store_true", help="re-track clips already done")
    p.add_argument("--min-frames", type=positive_int, default=1, metavar="N",
                   help="refuse (as truncated) a clip decoding fewer than N frames "
                        "(e.g. 74 for GRID)")
    p.add_argument("--calibrate", type=input_dir, metavar="DIR",
                   help="first learn the detector's box-to-shape map and the failure "
                        "threshold from labelled images in DIR (IMAGE + IMAGE.pts, e.g. the "
                        "model's training frames) and store them in the model file")
    p.add_argument("--overlay", type=output_path, metavar="PATH",
                   help="also draw the fitted landmarks on the video: a .mp4 file for one "
                        "clip, else a folder receiving NAME.mp4 per clip")
    p.set_defaults(func=run)


def run(args) -> int:
    # here, not at the top: --help stays free of numpy
    from vsynth.pipelines.track import TrackOptions, track_videos

    r = track_videos(args.videos, args.model, args.output, args.detector, args.algorithm,
                     TrackOptions(args.jobs, args.force, args.min_frames, args.overlay,
                                  args.calibrate))
    done = r["results"]
    print(f"tracked {len(done) - len(r['failed'])} clips "
          f"({sum(x['frames'] for x in done)} frames, {sum(len(x['lost']) for x in done)} "
          f"lost), {r['skipped']} already done, {len(r['failed'])} failed; tracks in "
          f"{Path(args.output)}")
    return 1 if r["failed"] or r["lossy"] else 0
