#!/usr/bin/env python3
"""Benchmark `vsynth say`: synthesise and render a 3 s sentence to MP4; codebook build time.

    python tools/bench/say.py [--model M --codebook C] [--repeats 5]

Times are medians over repeats in one process (model, codebook and lexicon loaded once, as a
server would hold them; the one-off load time is reported as ``load_s``). The codebook build
time rebuilds the given codebook from its own trajectories and phones. Prints one JSON object
as its last line.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from vsynth.codebook import build_codebook, load_codebook  # noqa: E402
from vsynth.model import load_model  # noqa: E402
from vsynth.render import Renderer  # noqa: E402
from vsynth.speaker import default_codebook_path, default_model_path  # noqa: E402
from vsynth.speech import text_to_phones  # noqa: E402
from vsynth.synth import Synthesiser  # noqa: E402
from vsynth.video import VideoWriter  # noqa: E402

SENTENCE = "please set the white chair by the window, then wait"  # about 3 s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model")
    ap.add_argument("--codebook")
    ap.add_argument("--data", help="unused (the bench runs on the bundled speaker)")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    t = time.perf_counter()
    model = load_model(args.model or default_model_path())
    cb = load_codebook(args.codebook or default_codebook_path(), model.model_id)
    text_to_phones("warm up the lexicon")
    load_s = time.perf_counter() - t
    syn = Synthesiser(model, cb)
    renderer = Renderer(model, background=cb.background)
    synth_s, render_s, total_s = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeats):
            t0 = time.perf_counter()
            phones = [tuple(p) for p in text_to_phones(SENTENCE)]
            traj = syn.trajectory(phones, rest=cb.background_params)
            t1 = time.perf_counter()
            with VideoWriter(Path(tmp) / f"{i}.mp4", cb.fps) as w:
                for f in renderer.frames(traj):
                    w.write(f)
            t2 = time.perf_counter()
            synth_s.append(t1 - t0)
            render_s.append(t2 - t1)
            total_s.append(t2 - t0)
    sentences = [(cb.names[s], cb.params[cb.offsets[s]:cb.offsets[s + 1]],
                  cb.sentence_phones(s)) for s in range(cb.n_sentences)]
    builds = []
    for _ in range(3):
        t = time.perf_counter()
        build_codebook(model, sentences, cb.fps)
        builds.append(time.perf_counter() - t)
    print(json.dumps({
        "say_3s_total_s": statistics.median(total_s),
        "say_3s_synth_s": statistics.median(synth_s),
        "say_3s_render_s": statistics.median(render_s),
        "codebook_build_s": statistics.median(builds),
        "sentence_s": len(traj) / cb.fps, "frames": len(traj), "load_s": load_s,
        "codebook_sentences": cb.n_sentences}))


if __name__ == "__main__":
    main()
