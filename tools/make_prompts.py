#!/usr/bin/env python3
"""Make the shipped enrolment prompt list, ``vsynth/data/prompts.txt``.

    python tools/make_prompts.py [--count 320] [--pool 6000] [--seed 0] [-o PATH]

Sentences of a GRID-like grammar (``command colour object preposition digit adverb``,
six words, about three seconds read aloud; GRID's own words are among them, so a GRID
speaker's corpus and the list share a style) are drawn at random (``--pool``, seeded)
and chosen greedily, one at a time, for what they add: every phone pair (diphone, the
edges as silence) not yet in the list counts 1, every phone said fewer than
``--target`` times so far counts 2 an occurrence, and every new left-right context of a
phone counts 0.5. Ties go to the earlier candidate. The vocabulary reaches all 39 ARPAbet
phones (ER, NG, OY, SH, UH and ZH, which GRID never says, among them); the coverage of
the list is printed as one JSON object.
"""

from __future__ import annotations

import argparse
import json
import random
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from vsynth.npzfile import atomic_write_bytes  # noqa: E402
from vsynth.speech.prompts import coverage, sentence_phones  # noqa: E402

GRAMMAR = (
    "bin lay place set put push bring show join choose measure throw catch fetch give "
    "hold move pull wash draw".split(),
    "blue green red white orange purple yellow brown black beige pink gray silver gold "
    "violet".split(),
    "ball book chair cup ring shoe toy fish box boat cloth page hook thing jar vase bird "
    "coin leaf watch".split(),
    "at by in with under near beside on over from behind through".split(),
    "zero one two three four five six seven eight nine".split(),
    "again now please soon quickly slowly later today usually surely gently together "
    "smoothly there".split(),
)


def gain(phones: list[str], pairs: set, counts: dict, contexts: set, target: int) -> float:
    """What a sentence's phones add to the list so far."""
    new_pairs = {p for p in zip(phones, phones[1:], strict=False) if p not in pairs}
    seen: dict[str, int] = {}
    short = 0
    for p in phones[1:-1]:
        seen[p] = seen.get(p, 0) + 1
        short += counts.get(p, 0) + seen[p] <= target
    new_ctx = {t for t in zip(phones, phones[1:], phones[2:], strict=False)
               if t not in contexts}
    return len(new_pairs) + 2 * short + 0.5 * len(new_ctx)


def choose(pool: list[str], count: int, target: int) -> list[str]:
    cands = [(s, sentence_phones(s)) for s in pool]
    pairs, counts, contexts, out = set(), {}, set(), []
    for _ in range(min(count, len(cands))):
        i = max(range(len(cands)), key=lambda k: (gain(cands[k][1], pairs, counts,
                                                       contexts, target), -k))
        s, ph = cands.pop(i)
        out.append(s)
        pairs.update(zip(ph, ph[1:], strict=False))
        contexts.update(zip(ph, ph[1:], ph[2:], strict=False))
        for p in ph[1:-1]:
            counts[p] = counts.get(p, 0) + 1
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=320)
    ap.add_argument("--pool", type=int, default=6000)
    ap.add_argument("--target", type=int, default=10, help="occurrences wanted per phone")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("-o", "--out", type=Path, default=ROOT / "vsynth/data/prompts.txt")
    a = ap.parse_args()
    rng = random.Random(a.seed)
    pool = list(dict.fromkeys(" ".join(rng.choice(slot) for slot in GRAMMAR)
                              for _ in range(a.pool)))
    chosen = choose(pool, a.count, a.target)
    lines = ["# vsynth enrolment prompts, made by tools/make_prompts.py "
             f"(--count {a.count} --pool {a.pool} --target {a.target} --seed {a.seed}).",
             "# Read in order: any first N are chosen greedily for phone and diphone "
             "coverage.", "# NAME<TAB>words"]
    lines += [f"e{i + 1:03d}\t{s}" for i, s in enumerate(chosen)]
    atomic_write_bytes(a.out, ("\n".join(lines) + "\n").encode())
    cov = {n: coverage(chosen[:n]) for n in (20, 50, 100, len(chosen))}
    print(json.dumps({str(n): {"missing": c["missing"], "diphones": c["diphones"],
                               "min_contexts": c["min_contexts"],
                               "min_occurrences": min(c["phones"].values())}
                      for n, c in cov.items()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
