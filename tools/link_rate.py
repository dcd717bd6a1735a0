"""The shipped link rate by the training-clip rule: the lowest ``link.bitrate`` whose face
PSNR loss on training clips is at most the target.

    python tools/link_rate.py --data ../shared/data/grid_s1 --tracks DIR
        [--model vsynth/data/default_model.npz] [--clips 32] [--target-loss 0.45]
        [--rates 800,850,...,1300]

The clips are ``--clips`` of those the bundled speaker's stream coding is fitted on (the
train half of ``tools/build_default_speaker.py``'s split; never the clips the codec bench
plays), spread evenly; their tracks are read from ``--tracks`` (``vsynth track`` output
made with the model).  Each rate is the coding the daemons build from the model at that
``link.bitrate`` (:func:`vsynth.codec.coding_for_model`), every clip coded as a session of
its own in the shipped bundles, rendered over the speaker's background and compared with
the source video in the face region (:func:`vsynth.evaluate.stream.evaluate_coding`).
Prints a table on stderr and one JSON object: every rate's payload, loss and mouth
motion, and ``chosen``, the rate to write into ``systemd/capture.toml``,
``receive.toml`` and :data:`vsynth.codec.LINK_BITRATE`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


from tools.build_default_speaker import split_test  # noqa: E402

RATES = tuple(range(800, 1301, 50))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, required=True, help="GRID s1 folder (video/*.mpg)")
    ap.add_argument("--tracks", type=Path, required=True, help="the clips' track files")
    ap.add_argument("--model", type=Path, default=None, help="default: the bundled speaker")
    ap.add_argument("--clips", type=int, default=32)
    ap.add_argument("--target-loss", type=float, default=0.45)
    ap.add_argument("--rates", default=",".join(map(str, RATES)), metavar="B,...")
    a = ap.parse_args(argv)

    from vsynth.codec import TRAIN_BUNDLE, coding_for_model
    from vsynth.evaluate.stream import evaluate_coding
    from vsynth.model import load_model
    from vsynth.paths import default_model_path
    from vsynth.pipelines.stream import load_clips, speaker_background
    from vsynth.render import Renderer

    model = load_model(a.model or default_model_path())
    names = sorted(p.stem for p in (a.data / "video").glob("*.mpg"))
    test = set(split_test(names))
    train = [n for n in names if n not in test]
    chosen_clips = train[3::max(1, len(train) // a.clips)][:a.clips]
    missing = [n for n in chosen_clips if not (a.tracks / f"{n}.npz").is_file()]
    if missing:
        raise SystemExit(f"no track in {a.tracks} of: {' '.join(missing)}")
    bg = speaker_background(a.data / "video" / f"{chosen_clips[0]}.mpg")
    clips = load_clips(chosen_clips, a.data, a.tracks, bg)
    renderer, refs, rows = Renderer(model, size=clips[0].size), {}, []
    for b in (float(x) for x in a.rates.split(",")):
        r = evaluate_coding(model, clips, coding_for_model(model, bitrate=b),
                            bundle=TRAIN_BUNDLE, wire_bundles=(), refs=refs, renderer=renderer)
        rows.append({"link_bitrate": b, "payload_bps": r["payload_bps"],
                     "psnr_loss_db": r["psnr_loss_db"], "psnr_mouth_db": r["psnr_mouth_db"],
                     "mouth_motion_ratio": r["mouth_motion_ratio"]})
        print(f"link.bitrate {b:6.0f}: payload {r['payload_bps']:6.0f} bit/s, loss "
              f"{r['psnr_loss_db']:.3f} dB, mouth motion {r['mouth_motion_ratio']:.3f}",
              file=sys.stderr, flush=True)
    ok = [r["link_bitrate"] for r in rows if r["psnr_loss_db"] <= a.target_loss]
    print(json.dumps({"clips": chosen_clips, "target_loss_db": a.target_loss, "rates": rows,
                      "chosen": min(ok) if ok else None}))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
