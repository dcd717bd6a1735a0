#!/usr/bin/env python3
"""Synthesis benchmark: train on one corpus folder, test on another, beside the baselines.

    python tools/bench/synthesis.py --train CORPUS_DIR --test CORPUS_DIR [--work DIR]

Each corpus folder is laid out like GRID (``video/NAME.mpg``, ``align/NAME.align``). The
chain runs with the default speaker model (``vsynth/data/default_model.npz`` unless
``--model``): every clip needs a track and a phone alignment, taken, in this order, from the
work dir's cache (``WORK/tracks``, ``WORK/align``), from ``--tracks`` / ``--alignments``
folders of existing ones (copied into the cache), or made here (``vsynth track`` and the
pocketsphinx aligner). Then :func:`vsynth.evaluate.run.evaluate_corpus` chooses every
setting on validation sentences split from the training corpus (unit selection's mode, n
and C; the learned model's settings; the default mode), trains the learned model on the
training corpus, and measures the chosen settings, the baselines and diagnostics on the
test corpus; JSON, plots, contact sheets, report and video go to ``WORK/eval``. The last
line printed is one JSON object: the default mode's held-out figures (keys as issue 15
lists them) and issue 28's: speech-frame figures, the audio-driven models (trained on the
training clips' own sound, read from their videos), the lip figures before any gain or
closure rule (``*_raw``), the machine Turing test (``discriminator_acc_*``) and the
within-take bound, from a second track of every test clip made with the other fitter
(``--alt-algorithm``, cached in ``WORK/tracks_alt``) and from dlib's landmarks (cached in
``WORK/dlib``).
Test clips the tracking model learned from (labelled, refined or validated on,
:mod:`vsynth.model.provenance`: their tracks, the synthesis's targets, and its pixel errors
would be flattered) are skipped with a warning; ``test_clips_skipped_seen`` counts them and
``heldout_overlap`` (0) says none is scored (``tools/split_corpus.py``'s test half is what
the bundled model never saw).
"""

from __future__ import annotations

import argparse
import json
import logging
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

log = logging.getLogger("bench.synthesis")

NOTES = """

Protocol: each test sentence is synthesised with its own (forced-aligned) phone timings, so
the real and synthetic tracks are frame-aligned. Only the speech parameters are synthesised;
the head pose and photometric values come from the real track for every comparison. The
synthesiser gets one background frame per take (the take's mean pose): with `pose_offset`
its centred unit blend is placed at the mean that codebook takes with that head pose have
(`*_still` rows: at the pooled mean, a still head). The real take's own speech parameters
are never used, except in the column marked *oracle take mean*, a diagnostic.
Mouth parameters: the first three components of a PCA of the Procrustes-aligned mouth
points (iBUG 48-67) over the training tracks (pooled); *within-take PCA* is the same with
each sentence's mean removed before the PCA (diagnostic). Baselines: per-phone mean
trajectory (time-warped, smoothed), n = 1 nearest unit (the paper's raw joins), Cohen-Massaro
dominance functions (one rate for all phones, targets by least squares), and the per-phone
mean with the same pose-conditioned offset as ours (`baseline_phone_mean_pose`).
`learned` is the learned mode (a sliding-window regression from phone features to speech
parameters, after Taylor et al. 2017), trained on the whole training corpus with the
settings chosen on validation.
`paper_*` rows are the paper's raw cut-and-join synthesis (no centring, hard joins,
smoothing 2). `oracle_*` rows choose each phone's units by their distance to the real track
(they look at the answer): the ceiling of unit selection with this codebook, a diagnostic.
`audio` is the audio-driven learned model (the recording's log-mel, energy, voicing and
pitch in a ±200 ms window; no phones, no transcript); `audio_phones` adds the phone
features. `*_speech` metrics are over the frames inside non-pause phones only. `*_raw` rows
are the learned models before any output gain or closure rule. The machine Turing test
trains logistic regression and a 64-unit MLP on 1 s windows of mouth parameters (values,
first and second differences) of validation sentences, real against each mode's synthesis
by the models trained on the fit sentences, and tests them on the held-out sentences.
Intervals in the JSON are 95 % t intervals over sentences.
"""


def _ints(text):
    from vsynth.commands.evaluate import _ints as f
    return f(text)


def prepare(corpus: Path, work: Path, model_path: Path, model_id: str, tracks_from=(),
            align_from=(), jobs: int = 1) -> list[str]:
    """Make sure every clip of ``corpus`` has WORK/tracks/NAME.npz and WORK/align/NAME.TextGrid."""
    from vsynth.corpus.layout import list_clips
    from vsynth.evaluate.protocol import read_params
    tdir, adir = work / "tracks", work / "align"
    tdir.mkdir(parents=True, exist_ok=True)
    adir.mkdir(parents=True, exist_ok=True)
    clips = list_clips(corpus)
    need_track, need_align = [], []
    for c in clips:
        t = tdir / f"{c.name}.npz"
        if not t.is_file():
            for d in tracks_from:
                src = Path(d) / f"{c.name}.npz"
                if src.is_file():
                    try:
                        read_params(src, model_id, max_lost=1.0)
                    except Exception as e:  # another model's track: not usable
                        log.debug("%s: %s", src, e)
                        continue
                    shutil.copyfile(src, t)
                    break
            else:
                need_track.append(c)
        a = adir / f"{c.name}.TextGrid"
        if not a.is_file():
            for d in align_from:
                src = Path(d) / f"{c.name}.TextGrid"
                if src.is_file():
                    shutil.copyfile(src, a)
                    break
            else:
                need_align.append(c)
    if need_track:
        log.info("tracking %d clips of %s", len(need_track), corpus)
        cmd = [sys.executable, "-c", "import sys; from vsynth.cli import main; "
               "sys.exit(main(sys.argv[1:]))", "track", "-m", str(model_path), "-o", str(tdir),
               "-j", str(jobs)] + [str(c.video) for c in need_track]
        r = subprocess.run(cmd, cwd=ROOT)
        if r.returncode not in (0, 1):
            raise SystemExit(f"vsynth track failed ({r.returncode}); is the tracker merged?")
    if need_align:
        from vsynth.speech.batch import align_corpus, find_clips
        log.info("aligning %d clips of %s", len(need_align), corpus)
        want = {c.name for c in need_align}
        todo = [c for c in find_clips(corpus) if c.name in want]
        for res in align_corpus(todo, adir, jobs=jobs):
            if res.error:
                log.warning("%s: alignment failed: %s", res.name, res.error)
    return [c.name for c in clips]


def prepare_alternative(corpus: Path, work: Path, model_path: Path, model,
                        algorithm: str, jobs: int = 1) -> dict:
    """A second track of every clip of ``corpus`` with another fitting algorithm, in
    WORK/tracks_alt (made if missing): name -> image landmarks (n_frames, 68, 2), for the
    within-take bound."""
    from vsynth.corpus.layout import list_clips
    from vsynth.evaluate.protocol import _landmarks, read_params
    model_id = model.model_id
    adir = work / "tracks_alt"
    adir.mkdir(parents=True, exist_ok=True)
    clips = list_clips(corpus)
    need = [c for c in clips if not (adir / f"{c.name}.npz").is_file()]
    if need:
        log.info("tracking %d clips of %s with %s (within-take bound)", len(need), corpus,
                 algorithm)
        cmd = [sys.executable, "-c", "import sys; from vsynth.cli import main; "
               "sys.exit(main(sys.argv[1:]))", "track", "-m", str(Path(model_path).resolve()),
               "-o", str(adir.resolve()), "--algorithm", algorithm, "-j", str(jobs)] + [
            str(Path(c.video).resolve()) for c in need]  # it runs in the repository
        r = subprocess.run(cmd, cwd=ROOT)
        if r.returncode not in (0, 1):
            raise SystemExit(f"vsynth track --algorithm {algorithm} failed ({r.returncode})")
    out = {}
    for c in clips:
        try:
            out[c.name] = _landmarks(model, read_params(adir / f"{c.name}.npz", model_id))
        except Exception as e:  # a clip the other fitter lost: no bound for it
            log.warning("%s: no second track (%s)", c.name, e)
    return out


def prepare_dlib(corpus: Path, work: Path) -> dict:
    """dlib's 68 landmarks on every frame of every clip of ``corpus``, cached in
    WORK/dlib/NAME.npz (plain arrays; NaN where dlib found no face): name -> landmarks
    (n_frames, 68, 2), frames without a face interpolated, for the within-take bound.
    Empty (with a warning) where dlib is not installed."""
    import numpy as np

    from vsynth.calibrate.label import DlibLabeller
    from vsynth.corpus.layout import list_clips
    from vsynth.errors import ConfigError
    from vsynth.video import read_frames
    ddir = work / "dlib"
    ddir.mkdir(parents=True, exist_ok=True)
    try:
        labeller = None
        out = {}
        for c in list_clips(corpus):
            f = ddir / f"{c.name}.npz"
            if not f.is_file():
                labeller = labeller or DlibLabeller()
                pts = [labeller(fr) for fr in read_frames(c.video)]
                L = np.stack([np.full((68, 2), np.nan) if p is None else p for p in pts])
                np.savez(f, landmarks=L.astype(np.float32))
            with np.load(f, allow_pickle=False) as z:
                L = z["landmarks"].astype(np.float64)
            ok = np.isfinite(L).all((1, 2))
            if ok.sum() < 0.8 * len(L):
                log.warning("%s: dlib found the face in %d of %d frames; left out", c.name,
                            ok.sum(), len(L))
                continue
            idx = np.arange(len(L))
            for k in range(68):
                for d in range(2):
                    L[~ok, k, d] = np.interp(idx[~ok], idx[ok], L[ok, k, d])
            out[c.name] = L
        return out
    except ConfigError as e:
        log.warning("no dlib second track: %s", e)
        return {}


def held_out(names: list[str], seen: set[str]) -> tuple[list[str], list[str]]:
    """The test clips the tracking model never learned from, and the skipped others."""
    skipped = sorted(set(names) & seen)
    if skipped:
        log.warning("skipping %d test clips the tracking model learned from: %s",
                    len(skipped), " ".join(skipped))
    return [n for n in names if n not in seen], skipped


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--train", required=True, type=Path)
    p.add_argument("--test", required=True, type=Path)
    p.add_argument("--work", type=Path, default=Path("/tmp/vsynth-eval/bench"))
    p.add_argument("--model", type=Path, default=ROOT / "vsynth/data/default_model.npz")
    p.add_argument("--tracks", action="append", default=[],
                   help="folder of existing tracks to use (repeatable)")
    p.add_argument("--alignments", action="append", default=[],
                   help="folder of existing TextGrid alignments to use (repeatable)")
    p.add_argument("--n", default="1-10")
    p.add_argument("--modes", default="shape,separate,combined")
    p.add_argument("--contexts", default="0,1,2")
    p.add_argument("--context-n", default=None,
                   help="n values for C != 1 (default: all of --n); C = 1 gets every n")
    p.add_argument("--pixel-every", type=int, default=10)
    p.add_argument("--grid", choices=["full", "quick"], default="full",
                   help="learned settings searched on validation")
    p.add_argument("--no-test-sweep", action="store_true",
                   help="measure only the chosen settings, baselines and diagnostics on the "
                        "test, not the whole unit-selection sweep (the Fig. 3/4 plots)")
    p.add_argument("-j", "--jobs", type=int, default=1)
    p.add_argument("--alt-algorithm", default="project-out-ic",
                   help="the fitter of the test clips' second tracks (within-take bound); "
                        "'none' to skip")
    p.add_argument("--no-dlib", action="store_true",
                   help="no dlib landmarks as a second track of the test clips")
    p.add_argument("--no-audio", action="store_true",
                   help="skip the audio-driven models")
    p.add_argument("--report-only", action="store_true",
                   help="do not re-run: redraw and rewrite WORK/eval from its results.json")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, stream=sys.stderr,
                        format="%(levelname)s %(name)s: %(message)s")
    from vsynth.evaluate.learn import DEFAULT_GRID, QUICK_GRID
    from vsynth.evaluate.learn_audio import AUDIO_GRID, QUICK_AUDIO_GRID
    from vsynth.evaluate.protocol import Sweep, load_sentences, with_acoustics
    from vsynth.evaluate.run import ReportOptions, evaluate_corpus, rewrite_report
    from vsynth.model import load_model
    from vsynth.model.provenance import clips_seen
    if args.report_only:
        print(json.dumps(rewrite_report(args.work / "eval")))
        return 0
    model = load_model(args.model)
    args.work.mkdir(parents=True, exist_ok=True)
    tr = prepare(args.train, args.work, args.model, model.model_id, args.tracks,
                 args.alignments, args.jobs)
    te = prepare(args.test, args.work, args.model, model.model_id, args.tracks,
                 args.alignments, args.jobs)
    clash = set(tr) & set(te)
    if clash:
        raise SystemExit(f"train and test share sentences: {sorted(clash)[:5]}")
    learned_from = clips_seen(model)
    te, skipped = held_out(te, learned_from)
    if not te:
        raise SystemExit(f"{args.test}: every test clip is one the tracking model learned "
                         "from; nothing is held out")
    train = load_sentences(args.work / "tracks", args.work / "align", tr, model.model_id)
    test = load_sentences(args.work / "tracks", args.work / "align", te, model.model_id)
    log.info("train %d sentences, test %d", len(train), len(test))
    if not args.no_audio:
        train, test = with_acoustics(train), with_acoustics(test)
    alternative = {}
    if args.alt_algorithm != "none":
        alternative["other_fitter"] = prepare_alternative(args.test, args.work, args.model,
                                                          model, args.alt_algorithm, args.jobs)
    if not args.no_dlib:
        alternative["dlib"] = prepare_dlib(args.test, args.work)
    notes = (f"Train: {args.train} ({len(train)} sentences); test: {args.test} ({len(test)} "
             f"sentences, never in the codebook). Model {model.model_id} ({args.model}). "
             f"Tracks: cached in {args.work / 'tracks'} (sources: "
             f"{', '.join(map(str, args.tracks)) or 'vsynth track'}); phones: "
             f"{', '.join(map(str, args.alignments)) or 'pocketsphinx'}. Pixel errors on "
             f"every {args.pixel_every}-th frame. ") + NOTES
    sweep = Sweep(_ints(args.n), args.modes.split(","), _ints(args.contexts),
                  _ints(args.context_n) if args.context_n else None,
                  on_test=not args.no_test_sweep)
    line = evaluate_corpus(model, train, test, args.work / "eval", sweep,
                           QUICK_GRID if args.grid == "quick" else DEFAULT_GRID,
                           args.pixel_every, ReportOptions(notes=notes),
                           None if args.no_audio else
                           QUICK_AUDIO_GRID if args.grid == "quick" else AUDIO_GRID,
                           alternative)
    line["heldout_overlap"] = len(set(te) & learned_from)
    line["test_clips_skipped_seen"] = len(skipped)
    print(json.dumps(line))
    return 0


if __name__ == "__main__":
    sys.exit(main())
