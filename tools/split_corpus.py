#!/usr/bin/env python3
"""Split a GRID-layout corpus into train and test folders of symbolic links.

    python tools/split_corpus.py ../shared/data/grid_s1 /tmp/vsynth-split [--test-every 5]
        [--offset 1]

Clips are sorted by name; every ``--test-every``-th one from ``--offset`` goes to
``OUT/test``, the rest to ``OUT/train``. Each folder gets ``video/NAME.mpg`` and, where it
exists, ``align/NAME.align``, linked to the source (nothing is copied), so the evaluation
benches (``tools/bench/synthesis.py --train OUT/train --test OUT/test``) see two corpora.
Prints the two counts as one JSON object.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from vsynth.corpus import list_clips  # noqa: E402
from vsynth.errors import VsynthError  # noqa: E402


def link(src: Path, dst: Path) -> None:
    """Point ``dst`` at ``src``, replacing a link left by an earlier split."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    if dst.is_symlink() or dst.exists():
        dst.unlink()
    dst.symlink_to(src.resolve())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("data", type=Path, help="corpus folder (video/*.mpg, align/*.align)")
    ap.add_argument("out", type=Path, help="folder receiving train/ and test/")
    ap.add_argument("--test-every", type=int, default=5)
    ap.add_argument("--offset", type=int, default=1)
    a = ap.parse_args(argv)
    try:
        clips = list_clips(a.data)  # sorted by name
    except VsynthError as e:
        print(f"error: {e}", file=sys.stderr)
        return 66
    counts = {"train": 0, "test": 0}
    for i, c in enumerate(clips):
        part = "test" if i % a.test_every == a.offset % a.test_every else "train"
        link(c.video, a.out / part / "video" / c.video.name)
        if c.align is not None:
            link(c.align, a.out / part / "align" / c.align.name)
        counts[part] += 1
    print(json.dumps(counts))
    return 0


if __name__ == "__main__":
    sys.exit(main())
