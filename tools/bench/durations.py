"""Benchmark: phone inventory and held-out duration-model error on an aligned corpus.

    python tools/bench/durations.py --alignments /tmp/vsynth-align/bench [--holdout 5]

``--alignments`` is a folder of TextGrids written by ``vsynth align`` (or by
``tools/bench/align.py``). Every Nth clip (sorted by name) is held out; the model is
fitted on the rest and its RMS error on the held-out phone durations is compared with
the baseline of each phone's mean duration over the training clips. The last line is
JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1].parent
sys.path.insert(0, str(REPO))

from vsynth.speech import (  # noqa: E402
    default_lexicon,
    evaluate_durations,
    fit_corpus,
    phone_inventory,
    read_textgrid,
)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--alignments", type=Path, default=Path("/tmp/vsynth-align/bench"))
    p.add_argument("--holdout", type=int, default=5, help="hold out every Nth clip")
    args = p.parse_args(argv)
    files = sorted(args.alignments.glob("*.TextGrid"))
    if not files:
        print(f"no TextGrids in {args.alignments}; run tools/bench/align.py first",
              file=sys.stderr)
        return 66
    utts = []
    for f in files:
        t = read_textgrid(f)
        utts.append(tuple([s._replace(label=s.label or "sil") for s in t[k]]
                          for k in ("words", "phones")))
    inv = phone_inventory(ph for _, ph in utts)
    lex = default_lexicon()
    train = [u for i, u in enumerate(utts) if i % args.holdout]
    test = [u for i, u in enumerate(utts) if i % args.holdout == 0]
    model = fit_corpus(train, lex)
    res = evaluate_durations(model, train, test, lex)
    out = {"clips": len(utts), "train_clips": len(train), "test_clips": len(test),
           "phones": inv["n_phones"], "phone_types": 39 - len(inv["missing"]),
           "triphone_types": inv["n_triphone_types"], "missing_phones": inv["missing"],
           **res}
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
