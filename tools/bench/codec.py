"""The face-parameter stream on real GRID tracks, against x264, x265 and SVT-AV1.

    python tools/bench/codec.py --data ../shared/data/grid_s1 [--tracks /tmp/speaker/tracks]
        [--model MODEL.npz] [--out /tmp/vsynth-rate] [--clips 10] [--offset 7] [--jobs 2]

Held-out clips: every 32nd of the sorted clip names starting at ``--offset`` (10 of
GRID s1's 320); the stream's coding (image metric, decorrelating basis, rate calibration)
is measured on up to ``--train`` of the other clips' tracks (context priors and
momentum included), and the operating point is set on ``--quality-clips`` of those
training clips: the coarsest step whose PSNR loss there is at most ``--target-loss``
(0.5 dB); the held-out clips only measure it.  Prints

* the stream's rate-quality curve (payload and wire bit/s, PSNR loss, added landmark
  RMS, mouth motion) and the operating point measured on the held-out clips; the loss
  with 10% of the packets dropped; the serial baud rates the stream fits (8N1);
* per video-codec setting: floor rate, PSNR there, mouth motion ratio and frozen share,
  the rate for <= 5% frozen and the rate for our mouth-box PSNR;

writes ``results.json``, ``rate_quality.png`` and ``codecs.png`` to ``--out`` (encodings
are cached in ``--out/cache``: a rerun only encodes what is missing), and prints the
summary JSON as its last line.  See :mod:`vsynth.evaluate.stream` for the definitions.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import multiprocessing
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from vsynth.evaluate.stream.compare import ABR_TARGET, measure_encoding  # noqa: E402
from vsynth.evaluate.stream.videocodec import SETTINGS  # noqa: E402

CURVE = (400, 600, 800, 1000, 1100, 1200, 1300, 1400, 1500, 1600, 2000, 2600)
OPERATING = 1300


def _log(*a) -> None:
    print(*a, file=sys.stderr, flush=True)


def select_clips(data: Path, offset: int, n: int) -> tuple[list[str], list[str]]:
    names = sorted(p.stem for p in (data / "video").glob("*.mpg"))
    step = max(1, len(names) // n)
    held = names[offset::step][:n]
    return held, [x for x in names if x not in set(held)]


def _task(args) -> list[tuple[str, dict]]:
    """Encode one clip with one setting at every missing operating point (worker)."""
    video, track, setting_name, modes, cache = args
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from vsynth.evaluate.stream.metrics import face_box, mouth_box
    from vsynth.evaluate.stream.videocodec import source_luma
    from vsynth.fit import load_track
    from vsynth.npzfile import atomic_write_bytes
    from vsynth.video import read_frames
    t = load_track(track)
    fr = read_frames(video)
    k = min(len(fr), len(t.params))
    fr, lm = fr[:k], t.landmarks[:k]
    size = fr.shape[1:3]
    mb, fb = mouth_box(lm, size), face_box(lm, size)
    src = source_luma(fr)
    out = []
    for mode in modes:
        q, br = (None, ABR_TARGET) if mode == "abr" else (int(mode), None)
        r = measure_encoding(fr, SETTINGS[setting_name], mb, fb, q, br, src_y=src)
        atomic_write_bytes(cache / f"{setting_name}_{Path(video).stem}_{mode}.json",
                           json.dumps(r).encode())
        out.append((mode, r))
    return out


def run_codecs(held, data: Path, tracks: Path, cache: Path, jobs: int, settings) -> dict:
    """Encode (or read from the cache) every clip x setting x operating point."""
    cache.mkdir(parents=True, exist_ok=True)
    results: dict = {s: {} for s in settings}
    todo = []
    for s in settings:
        modes = [str(q) for q in SETTINGS[s].qualities] + ["abr"]
        for c in held:
            missing = []
            for m in modes:
                f = cache / f"{s}_{c}_{m}.json"
                if f.is_file():
                    results[s].setdefault(m, {})[c] = json.loads(f.read_text())
                else:
                    missing.append(m)
            if missing:
                todo.append((str(data / "video" / f"{c}.mpg"), str(tracks / f"{c}.npz"), s,
                             missing, cache))
    _log(f"video codecs: {len(todo)} clip x setting tasks to encode")
    t0 = time.time()
    with ProcessPoolExecutor(max_workers=max(1, jobs),
                             mp_context=multiprocessing.get_context("spawn")) as ex:
        for args, res in zip(todo, ex.map(_task, todo), strict=True):
            for m, r in res:
                results[args[2]].setdefault(m, {})[Path(args[0]).stem] = r
            _log(f"  {args[2]} {Path(args[0]).stem} done ({time.time() - t0:.0f} s)")
    return results


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, required=True, help="GRID s1 folder (video/*.mpg)")
    ap.add_argument("--tracks", type=Path, default=Path("/tmp/speaker/tracks"))
    ap.add_argument("--model", type=Path, default=None,
                    help="face model (default: the bundled one)")
    ap.add_argument("--out", type=Path, default=Path("/tmp/vsynth-rate"))
    ap.add_argument("--clips", type=int, default=10)
    ap.add_argument("--offset", type=int, default=7)
    ap.add_argument("--train", type=int, default=80, help="training tracks (max)")
    ap.add_argument("--calibrate-tracks", type=int, default=30,
                    help="training tracks the rate calibration codes")
    ap.add_argument("--keyframe-interval", type=int, default=75,
                    help="stream keyframe interval (75: one a clip, as the video codecs)")
    ap.add_argument("--bundle", type=int, default=4, help="frames a FRAMES packet")
    ap.add_argument("--quant-offset", type=float, default=0.25,
                    help="quantiser rounding offset (dead zone (1 - offset) steps; the "
                         "codec's default is 0.4)")
    ap.add_argument("--target-loss", type=float, default=0.5,
                    help="operating point: the coarsest step whose PSNR loss on training "
                         "clips is at most this (dB); 0: the fixed 1300 bit/s target")
    ap.add_argument("--quality-clips", type=int, default=10,
                    help="training clips (with video) that set the operating point")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--settings", nargs="*", default=list(SETTINGS))
    ap.add_argument("--codecs-only", action="store_true",
                    help="only fill the encoding cache")
    ap.add_argument("--no-codecs", action="store_true", help="skip the video codecs")
    a = ap.parse_args()

    held, rest = select_clips(a.data, a.offset, a.clips)
    _log("held-out clips:", " ".join(held))
    codec_res = {} if a.no_codecs else run_codecs(held, a.data, a.tracks, a.out / "cache",
                                                  a.jobs, a.settings)
    if a.codecs_only:
        return
    import vsynth.codec as vc
    from vsynth.evaluate.stream.report import run_stream, write_report
    from vsynth.npzfile import atomic_write_bytes
    src = b"".join(p.read_bytes() for p in sorted(Path(vc.__file__).parent.glob("*.py")))
    key = {"codec": hashlib.sha256(src).hexdigest()[:16], "held": held, "train": a.train,
           "calibrate_tracks": a.calibrate_tracks,
           "keyframe_interval": a.keyframe_interval, "bundle": a.bundle,
           "quant_offset": a.quant_offset, "target_loss": a.target_loss,
           "quality_clips": a.quality_clips,
           "model": str(a.model), "curve": list(CURVE), "operating": OPERATING}
    cached = a.out / "stream.json"
    stream = None
    if cached.is_file():
        c = json.loads(cached.read_text())
        if c.get("key") == key:
            stream = c["stream"]
            _log(f"stream: reusing {cached}")
    if stream is None:
        stream = run_stream(a, held, rest, CURVE, OPERATING)
        from vsynth.evaluate.stream.report import _jsonable
        atomic_write_bytes(cached, json.dumps({"key": key, "stream": stream},
                                              default=_jsonable).encode())
    report = write_report(a.out, stream, codec_res, held)
    print(json.dumps(report["summary"]))


if __name__ == "__main__":
    main()
