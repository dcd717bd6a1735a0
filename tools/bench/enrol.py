#!/usr/bin/env python3
"""Enrolment benchmark: a speaker enrolled through the mock camera and microphone, and its
synthesis quality on held-out sentences against the number of enrolment sentences.

    python tools/bench/enrol.py --corpus DIR [--work DIR] [--sizes 20,50,100,200,320]
        [--heldout 40] [-m MODEL] [-j 2] [--grid quick] [--png docs/enrol_curve.png]

``DIR`` is any GRID-layout corpus. ``--heldout`` (40) of its clips are held out: never
recorded or enrolled, and chosen, evenly spread by name, among those the tracking model
never learned from (labelled, refined or validated on, :mod:`vsynth.model.provenance`;
``heldout_overlap`` is 0, ``heldout_pool_unseen`` the clips there were to choose from).
They are tracked and aligned from the corpus files as the references. The rest of the
corpus, in a seeded random order, is played through the mock
camera and its microphone (``mock://?clips=...&first={index}&n=1``: each clip's picture
and sound from its start, in real time, on one clock) and recorded by the enrolment
session (``tools/box/enrol.py``'s takes) -- the nested subsets are the first ``N`` of that
order. Then, as a wearer's box would, ``tools/box/enrol.py --process-only`` turns the
first ``N`` takes into a speaker (align, track, codebook, learned and audio-driven models,
install), in a subprocess whose wall time (after recording) and peak memory are measured:
from scratch for ``--timed`` (100) sentences, the other sizes reusing the alignments and
tracks already made (their codebook and learning are redone). Every installed speaker is
scored on the held-out sentences with the synthesis bench's own scoring
(:class:`vsynth.evaluate.protocol.Evaluator`: each sentence synthesised in the installed
codebook's default mode, as ``say`` resolves ``auto``, from its forced-aligned phones;
``corr_mouth3`` is the mean correlation of the three mouth parameters,
``corr_mouth3_mean``). ``audio_corr_mouth3`` scores the wearer's voice-driven face the
same way: the installed audio model (with the phones) driven by each held-out
recording, as ``say --audio FILE --text ...``. A size larger than the corpus's
non-held-out clips is measured at what there is (say so in ``sizes_run``).

``corr_mouth3_step`` is each size's gain over the size before it, paired on the held-out
sentences (the mean per-sentence difference and its 95% interval).

``--score-only`` scores the speakers an earlier run installed in ``WORK`` again, without
recording or enrolling (no timing or memory keys).

The A/V offset of every take is measured from what it holds, against the source clip
(:func:`firmware_host.enrol.sync.source_offset`); ``av_offset_ms`` is the largest.
The last line printed is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import random
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools" / "box"))

from enrol import corpus_prompts  # noqa: E402

from firmware_host.enrol.session import run_session  # noqa: E402
from firmware_host.enrol.sync import source_offset  # noqa: E402
from firmware_host.enrol.take import take_files  # noqa: E402
from vsynth.codebook import load_codebook  # noqa: E402
from vsynth.evaluate.metrics import mean_ci  # noqa: E402
from vsynth.evaluate.protocol import (  # noqa: E402
    EvalSentence,
    Evaluator,
    Setting,
    load_sentences,
    with_acoustics,
)
from vsynth.model import load_model  # noqa: E402
from vsynth.model.provenance import clips_seen  # noqa: E402
from vsynth.paths import codebook_path  # noqa: E402
from vsynth.pipelines.track import TrackOptions, track_videos  # noqa: E402
from vsynth.speech.batch import align_corpus, find_clips  # noqa: E402
from vsynth.synth import LEARNED_MODES, Synthesiser, SynthesisOptions  # noqa: E402

log = logging.getLogger("bench.enrol")


def split(names: list[str], n_heldout: int, seed: int, seen: set[str] = frozenset()
          ) -> tuple[list[str], list[str]]:
    """The held-out clips and the enrolment order of the others.

    The held-out clips are ``n_heldout`` of those the tracking model never learned from
    (not in ``seen``), evenly spread over them by name (all of them, with a warning, if
    there are fewer); the others are enrolled in a seeded random order."""
    names = sorted(names)
    unseen = [n for n in names if n not in seen]
    if len(unseen) < n_heldout:
        log.warning("only %d clips the tracking model never learned from: all held out",
                    len(unseen))
    k = min(n_heldout, len(unseen))
    held = [unseen[i * len(unseen) // k] for i in range(k)]
    rest = sorted(set(names) - set(held))
    random.Random(seed).shuffle(rest)
    return held, rest


def play_order(corpus: Path, order: list[str], folder: Path) -> Path:
    """A corpus of links whose sorted order is ``order`` (so ``first={index}`` plays the
    ``index``-th prompt)."""
    vdir = folder / "video"
    vdir.mkdir(parents=True, exist_ok=True)
    clips = {p.stem: p for p in (corpus / "video").iterdir()}
    for i, n in enumerate(order):
        link = vdir / f"{i:04d}_{n}{clips[n].suffix}"
        if not link.exists():
            os.symlink(clips[n].resolve(), link)
    return folder


def record(corpus: Path, order: list[str], work: Path, upto: int) -> dict:
    """Record the first ``upto`` prompts (resuming) and measure every new take's offset."""
    prompts = dict(corpus_prompts(corpus))
    plays = play_order(corpus, order, work / "play")
    url = f"mock://?clips={plays}&first={{index}}&n=1&session={{take}}&start=0.3"
    session = work / "session"
    t0 = time.perf_counter()
    res = run_session([(n, prompts[n]) for n in order[:upto]], url + "&format=MJPG", url,
                      session, 3.0)
    log.info("recorded %d takes in %.0f s (%d from before)", len(res.recorded),
             time.perf_counter() - t0, len(res.resumed))
    offsets = {}
    cache = work / "offsets.json"
    if cache.is_file():
        offsets = json.loads(cache.read_text())
    for n in order[:upto]:
        if n not in offsets:
            f = take_files(session, n)
            offsets[n] = source_offset(f["video"], f["wav"], corpus / "video" / f"{n}.mpg")
    cache.write_text(json.dumps(offsets))
    return offsets


def references(corpus: Path, held: list[str], model: Path, work: Path, jobs: int) -> list:
    """The held-out sentences' tracks and alignments, from the corpus files."""
    d = work / "heldout"
    track_videos([corpus / "video" / f"{n}.mpg" for n in held], model, d / "tracks",
                 options=TrackOptions(jobs=jobs))
    (d / "align").mkdir(parents=True, exist_ok=True)
    todo = [c for c in find_clips(corpus) if c.name in set(held)
            and not (d / "align" / f"{c.name}.TextGrid").is_file()]
    align_corpus(todo, d / "align", jobs=jobs)
    return load_sentences(d / "tracks", d / "align", held, load_model(model).model_id)


def _link_all(src: Path, dst: Path) -> None:
    dst.mkdir(parents=True, exist_ok=True)
    if src.is_dir():
        for f in src.iterdir():
            if not (dst / f.name).exists():
                os.symlink(f.resolve(), dst / f.name)


def enrol(work: Path, names: list[str], prompts: dict, model: Path, jobs: int, grid: str,
          reuse: list[Path]) -> dict:
    """``tools/box/enrol.py --process-only`` on the takes ``names``; its wall time and
    peak memory (of it and its workers)."""
    run = work / "runs" / str(len(names))
    session = run / "session"
    session.mkdir(parents=True, exist_ok=True)
    for n in names:
        for f in take_files(work / "session", n).values():
            if not (session / f.name).exists():
                os.symlink(f.resolve(), session / f.name)
    for r in reuse:   # alignments and tracks made by an earlier run
        _link_all(r / "work" / "align", run / "work" / "align")
        _link_all(r / "work" / "tracks", run / "work" / "tracks")
    plist = run / "prompts.txt"
    plist.write_text("".join(f"{n}\t{prompts[n]}\n" for n in names))
    cmd = [sys.executable, str(ROOT / "tools" / "box" / "enrol.py"), "--process-only",
           "-m", str(model), "-o", str(run), "--prompts", str(plist), "--count",
           str(len(names)), "-j", str(jobs), "--grid", grid]
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    t0 = time.perf_counter()
    p = subprocess.run(cmd, cwd=ROOT, stdout=subprocess.PIPE, env=dict(
        os.environ, PYTHONPATH=str(ROOT)))
    wall = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    if p.returncode:
        raise SystemExit(f"enrolment of {len(names)} takes failed ({p.returncode})")
    out = json.loads(p.stdout.decode().strip().splitlines()[-1])
    return {"folder": run, "wall_s": round(wall, 1),
            "peak_rss_mb": round(peak / 1024, 1) if peak > before else None,
            "steps_s": out["seconds"], "reused": out["reused"]}


def score(model, speaker: Path, test: list) -> dict:
    """The installed speaker on the held-out sentences: its default mode (as ``say``
    resolves ``auto``) from their phones, and its audio-driven mode (as ``say --audio FILE
    --text ...``: with the phones when it has that model) from their recordings."""
    cb = load_codebook(codebook_path(speaker), model.model_id).bind(model)
    train = [EvalSentence(cb.names[s], cb.params[cb.offsets[s]:cb.offsets[s + 1]],
                          cb.sentence_phones(s)) for s in range(cb.n_sentences)]
    ev = Evaluator(model, train, test, pixel_every=0)
    syn = Synthesiser(model, cb)
    options = syn.resolve(SynthesisOptions())
    learned = options.mode in LEARNED_MODES
    settings = [Setting(options.mode, options.mode if learned else "synth", options,
                        pixels=False, learned=syn.learned if learned else None)]
    if cb.audio:
        settings.append(Setting("audio", "audio", pixels=False,
                                learned=syn.audio_model(with_phones=True)))
    scored = ev.run(settings)["settings"]
    rows = [r["summary"] for r in scored]

    def mean(row, key, digits=4):
        return round(float(row[key]["mean"]), digits)
    out = {"mode": options.mode, "kind": settings[0].kind,
           "corr_mouth3_mean": mean(rows[0], "corr_mouth3_mean"),
           "corr_mouth3_ci95": [round(float(rows[0]["corr_mouth3_mean"][k]), 4)
                                for k in ("lo", "hi")],
           "corr_mouth3_speech": mean(rows[0], "corr_mouth3_mean_speech"),
           "rms_landmarks_mouth_px": mean(rows[0], "rms_landmarks_mouth_px", 3),
           "per_sentence": [round(float(x), 4)
                            for x in scored[0]["per_sentence"]["corr_mouth3_mean"]]}
    if cb.audio:
        out["audio_corr_mouth3_mean"] = mean(rows[1], "corr_mouth3_mean")
    return out


def steps(curve: dict) -> dict:
    """Each size's gain in ``corr_mouth3`` over the size before it, on the same held-out
    sentences: the mean of the paired per-sentence differences and its 95% interval
    (far narrower than either size's own, which holds how sentences differ)."""
    ns = sorted(curve, key=int)
    out = {}
    for a, b in zip(ns, ns[1:], strict=False):
        d = mean_ci(np.subtract(curve[b]["per_sentence"], curve[a]["per_sentence"]))
        out[b] = {"gain": round(d["mean"], 4), "ci95": [round(d["lo"], 4), round(d["hi"], 4)]}
    return out


def curve_keys(curve: dict) -> dict:
    """The learning curve's keys of the JSON line from each size's :func:`score`."""
    return {"corr_mouth3_by_sentences": {k: v["corr_mouth3_mean"] for k, v in curve.items()},
            "corr_mouth3_step": steps(curve),
            "corr_mouth3_speech_by_sentences": {k: v["corr_mouth3_speech"]
                                                for k, v in curve.items()},
            "mode_by_sentences": {k: v["mode"] for k, v in curve.items()},
            "corr_mouth3_at_100": curve.get("100", {}).get("corr_mouth3_mean"),
            "corr_mouth3_at_100_ci95": curve.get("100", {}).get("corr_mouth3_ci95"),
            "audio_corr_mouth3_by_sentences": {k: v.get("audio_corr_mouth3_mean")
                                               for k, v in curve.items()},
            "audio_corr_mouth3_at_100": curve.get("100", {}).get("audio_corr_mouth3_mean")}


def plot(curve: dict, png: Path, note: str) -> None:
    import matplotlib  # here: only the figure needs it

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # here: only the figure needs it

    from vsynth.npzfile import atomic_path  # here: beside its one use

    ns = sorted(int(k) for k in curve)
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(ns, [curve[str(n)]["corr_mouth3_mean"] for n in ns], "o-",
            label="corr_mouth3 (whole sentence)")
    ax.plot(ns, [curve[str(n)]["corr_mouth3_speech"] for n in ns], "s--",
            label="corr_mouth3 (speech frames)")
    voiced = [n for n in ns if curve[str(n)].get("audio_corr_mouth3_mean") is not None]
    if voiced:
        ax.plot(voiced, [curve[str(n)]["audio_corr_mouth3_mean"] for n in voiced], "^-.",
                label="corr_mouth3, driven by the recording (say --audio)")
    ax.axhline(0.70, color="grey", lw=0.8, ls=":", label="target at 100 (0.70, text)")
    ax.set_xscale("log")
    ax.minorticks_off()
    ax.set_xticks(ns, [str(n) for n in ns])
    ax.set_xlabel("enrolment sentences")
    ax.set_ylabel("held-out mouth correlation")
    ax.set_title("Learning curve of an enrolled speaker", fontsize=10)
    ax.text(0.01, 0.98, note, transform=ax.transAxes, fontsize=6, va="top")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    tmp, final = atomic_path(png, ".png")
    fig.savefig(tmp, dpi=110)
    tmp.replace(final)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--corpus", required=True, type=Path)
    ap.add_argument("--work", type=Path, default=Path("/tmp/enrol-work/bench"))
    ap.add_argument("--sizes", default="20,50,100,200,320")
    ap.add_argument("--timed", type=int, default=100,
                    help="the size enrolled from scratch (its compute and memory)")
    ap.add_argument("--heldout", type=int, default=40)
    ap.add_argument("-m", "--model", type=Path, default=ROOT / "vsynth/data/default_model.npz")
    ap.add_argument("-j", "--jobs", type=int, default=2)
    ap.add_argument("--grid", choices=("quick", "full"), default="quick")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--png", type=Path, help="draw the learning curve here")
    ap.add_argument("--score-only", action="store_true",
                    help="score the speakers an earlier run installed in --work again")
    a = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, stream=sys.stderr,
                        format="%(levelname)s %(name)s: %(message)s")
    names = sorted(p.stem for p in (a.corpus / "video").iterdir()
                   if p.suffix.lower() in (".mpg", ".mp4"))
    model = load_model(a.model)
    learned_from = clips_seen(model)
    held, order = split(names, a.heldout, a.seed, learned_from)
    want = sorted({int(x) for x in a.sizes.split(",")})
    sizes = sorted({min(n, len(order)) for n in want})
    timed = min(a.timed, len(order))
    a.work.mkdir(parents=True, exist_ok=True)
    test = with_acoustics(references(a.corpus, held, a.model, a.work, a.jobs))
    heldout = {"heldout": len(test), "heldout_overlap": len(set(held) & learned_from),
               "heldout_pool_unseen": len(set(names) - learned_from)}
    title = (f"{a.corpus.name}: {len(test)} held-out sentences, model {model.model_id}, "
             f"grid {a.grid}")
    if a.score_only:
        curve = {str(n): score(model, a.work / "runs" / str(n) / "speaker", test)
                 for n in sizes}
        if a.png:
            plot(curve, a.png, title)
        print(json.dumps({"sentences": max(sizes), **heldout, "score_only": True,
                          **curve_keys(curve), "model_id": model.model_id}))
        return 0
    prompts = dict(corpus_prompts(a.corpus))
    offsets, runs, curve = {}, {}, {}
    # the timed size first (from scratch), then the smaller ones reusing it, then larger
    for n in [timed] + [s for s in sizes if s < timed] + [s for s in sizes if s > timed]:
        offsets.update(record(a.corpus, order, a.work, n))
        reuse = [runs[m]["folder"] for m in sorted(runs) if n != timed]
        runs[n] = enrol(a.work, order[:n], prompts, a.model, a.jobs, a.grid, reuse)
        curve[str(n)] = score(model, runs[n]["folder"] / "speaker", test)
        log.info("%d sentences: %s (enrolment %.0f s)", n, curve[str(n)], runs[n]["wall_s"])
        print(json.dumps({"partial": True, "sentences": n, **curve[str(n)],
                          **{k: v for k, v in runs[n].items() if k != "folder"}}),
              flush=True)
    worst = max(abs(o["offset_s"]) for o in offsets.values())
    line = {"sentences": max(sizes), **heldout, "sizes_asked": want,
            "sizes_run": sizes, "av_offset_ms": round(worst * 1000, 1),
            "av_offset_ms_mean": round(1000 * sum(abs(o["offset_s"]) for o in
                                                  offsets.values()) / len(offsets), 2),
            "takes_measured": len(offsets),
            "enrol_compute_s": runs[timed]["wall_s"], "enrol_compute_sentences": timed,
            "enrol_steps_s": runs[timed]["steps_s"],
            "peak_rss_mb": max(r["peak_rss_mb"] or 0 for r in runs.values()),
            "enrol_compute_s_by_sentences": {str(n): r["wall_s"] for n, r in runs.items()},
            **curve_keys(curve), "grid": a.grid, "jobs": a.jobs, "model_id": model.model_id,
            "load_average": [round(x, 2) for x in os.getloadavg()]}
    if a.png:
        plot(curve, a.png, title)
    print(json.dumps(line))
    return 0


if __name__ == "__main__":
    sys.exit(main())
