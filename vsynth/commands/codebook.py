"""``vsynth codebook build|add|learn|info|similarity``."""

from __future__ import annotations

import json
import logging
import sys
from pathlib import Path

from vsynth.commands.options import (
    fraction,
    input_dir,
    input_file,
    output_file,
    positive_float,
)
from vsynth.errors import VsynthError

log = logging.getLogger(__name__)


def register(sub) -> None:
    p = sub.add_parser("codebook", help="build, extend or inspect a synthesis codebook",
                       description="The codebook holds each training sentence's parameter "
                                   "trajectory (tracks), its phone segmentation (alignments) "
                                   "and the phoneme similarity matrices.")
    s = p.add_subparsers(dest="codebook_command", metavar="ACTION", required=True)
    for name, help_ in (("build", "build a codebook from tracks and phone alignments"),
                        ("add", "add newly tracked and aligned sentences to a codebook")):
        b = s.add_parser(name, help=help_, description=help_ + ". Tracks (NAME.npz from "
                         "'vsynth track') pair with alignments (NAME.TextGrid from "
                         "'vsynth align') by name.")
        if name == "add":
            b.add_argument("codebook", type=input_file, help="codebook to extend")
        b.add_argument("--tracks", type=input_dir, required=True, help="folder of track files")
        b.add_argument("--alignments", type=input_dir, required=True,
                       help="folder of TextGrid files")
        b.add_argument("-m", "--model", type=input_file, required=True,
                       help="the model the tracks used")
        b.add_argument("-o", "--out", type=output_file(".npz"), required=(name == "build"),
                       help="codebook file to write" + (" (default: in place)"
                                                        if name == "add" else ""))
        b.add_argument("--max-lost", type=fraction, default=0.2,
                       help="skip sentences with more than this share of lost frames "
                            "(default 0.2); shorter losses are interpolated")
        b.add_argument("--float16", action="store_true", help="store trajectories as float16")
        if name == "build":
            b.add_argument("--nu", type=positive_float,
                           help="similarity spread ν (default: the median phone distance "
                                "maps to 0.5)")
        b.set_defaults(func=run_build if name == "build" else run_add)
    n = s.add_parser(
        "learn", help="train the learned synthesis model and store it in the codebook",
        description="Train the learned mode (a sliding-window regression from phones to "
                    "speech parameters) on the codebook's own sentences. Every setting is "
                    "chosen on validation sentences split from them (every 5th by name): "
                    "the learned model's features, windows, regulariser and epochs, its "
                    "output gain and lip closure, the paper's unit-selection mode, n and C, "
                    "and the default mode of 'vsynth say' (learned when it beats unit "
                    "selection there). The chosen model is then trained on every sentence and "
                    "stored in the codebook (atomically; a summary is printed as JSON). "
                    "Deterministic: the same codebook gives the same model.")
    n.add_argument("codebook", type=input_file, help="codebook to train from and write to")
    n.add_argument("-m", "--model", type=input_file, required=True,
                   help="the codebook's face model")
    n.add_argument("-o", "--out", type=output_file(".npz"),
                   help="codebook file to write (default: in place)")
    n.add_argument("--float16", action="store_true", help="store trajectories as float16 "
                   "(as the bundled speaker's codebook is)")
    n.add_argument("--grid", choices=["full", "quick"], default="full",
                   help="settings searched on validation: full (the default, minutes of "
                        "CPU) or quick (two small models, for trying things out)")
    n.set_defaults(func=run_learn)
    i = s.add_parser("info", help="summarise a codebook")
    i.add_argument("codebook", nargs="?", type=input_file,
                   help="default: the bundled speaker's")
    i.set_defaults(func=run_info)
    m = s.add_parser("similarity", help="print or draw a phoneme similarity matrix")
    m.add_argument("codebook", nargs="?", type=input_file,
                   help="default: the bundled speaker's")
    m.add_argument("--mode", default="separate", choices=["shape", "separate", "combined"])
    m.add_argument("--png", type=output_file(".png"),
                   help="draw the matrix as a heat map with phone labels")
    m.set_defaults(func=run_similarity)


def load_sentences(tracks: Path, alignments: Path, model_id: str, max_lost: float):
    """Pair track files with TextGrids; returns (sentences, fps, sources, skipped)."""
    from vsynth.fit import load_track
    from vsynth.speech import phones_from_textgrid

    files = sorted(Path(tracks).glob("*.npz"))
    if not files:
        raise VsynthError(f"{tracks}: no track files")
    sentences, sources, skipped, fps = [], [], {}, None
    for f in files:
        tg = Path(alignments) / f"{f.stem}.TextGrid"
        if not tg.is_file():
            skipped[f.stem] = "no alignment"
            continue
        t = load_track(f, model_id)
        lost = ~t.converged
        if lost.mean() > max_lost:
            skipped[f.stem] = f"{lost.sum()} of {t.n_frames} frames lost"
            continue
        params = _interpolate_lost(t.params, lost)
        phones = [tuple(p) for p in phones_from_textgrid(tg)]
        if fps is not None and abs(t.fps - fps) > 1e-6:
            raise VsynthError(f"{f}: {t.fps} fps, the other tracks are {fps}")
        fps = t.fps
        sentences.append((f.stem, params, phones))
        sources.append(t.source)
    for name, why in skipped.items():
        log.warning("skipped %s: %s", name, why)
    if not sentences:
        raise VsynthError("no usable sentences")
    return sentences, fps, sources, skipped


def _interpolate_lost(params, lost):
    import numpy as np

    if not lost.any():
        return params
    good = np.flatnonzero(~lost)
    out = params.copy()
    for k in range(params.shape[1]):
        out[lost, k] = np.interp(np.flatnonzero(lost), good, params[good, k])
    return out


def _background(sentences, sources):
    """The first frame of the first sentence (GRID opens in silence, mouth at rest)."""
    from vsynth.video import iter_frames

    for (name, params, _), src in zip(sentences, sources, strict=True):
        if src and Path(src).is_file():
            return next(iter(iter_frames(src))), params[0]
        log.warning("no source video for %s; trying the next sentence", name)
    log.warning("no background frame found: faces will be drawn on black")
    return None, None


def build_file(tracks, alignments, model, out, max_lost: float = 0.2, nu=None,
               float16: bool = False):
    """Build and save a codebook from track and TextGrid folders; ``(codebook, skipped)``."""
    from vsynth.codebook import build_codebook
    from vsynth.model import load_model

    model = load_model(model)
    sentences, fps, sources, skipped = load_sentences(tracks, alignments, model.model_id,
                                                      max_lost)
    bg, bgp = _background(sentences, sources)
    cb = build_codebook(model, sentences, fps, nu, bg, bgp)
    cb.settings.update(_provenance(sources, skipped))
    cb.save(out, float16=float16)
    log.info("wrote %s: %d sentences, %d units", out, cb.n_sentences, cb.n_units)
    return cb, skipped


def run_build(args) -> int:
    _, skipped = build_file(args.tracks, args.alignments, args.model, args.out, args.max_lost,
                            args.nu, args.float16)
    return 1 if skipped else 0


def run_add(args) -> int:
    from vsynth.codebook import add_sentences, load_codebook
    from vsynth.model import load_model

    model = load_model(args.model)
    cb = load_codebook(args.codebook, model.model_id)
    sentences, fps, sources, skipped = load_sentences(args.tracks, args.alignments,
                                                      model.model_id, args.max_lost)
    if abs(fps - cb.fps) > 1e-6:
        raise VsynthError(f"tracks are {fps} fps, the codebook {cb.fps}")
    out = add_sentences(cb, model, sentences)
    old = out.settings.get("corpora", [])
    out.settings.update(_provenance(sources, skipped))
    out.settings["corpora"] = sorted(set(old) | set(out.settings["corpora"]))
    if cb.learned is not None:
        log.warning("the codebook's learned model was trained without the new sentences and "
                    "is dropped: run 'vsynth codebook learn' on the result")
    out.save(args.out or args.codebook, float16=args.float16)
    log.info("codebook now %d sentences (%+d)", out.n_sentences,
             out.n_sentences - cb.n_sentences)
    return 1 if skipped else 0


#: Fewest codebook sentences ``codebook learn`` trains on (some are held out to validate).
MIN_LEARN_SENTENCES = 10


def learn_file(codebook, model_path, out, grid: str = "full", float16: bool = False) -> dict:
    """Train the learned model on a codebook file's sentences and write the codebook with
    it (the body of ``vsynth codebook learn``; also a stage of ``vsynth speaker build``).

    Returns the codebook's ``learned`` summary."""
    from vsynth.codebook import load_codebook
    from vsynth.evaluate.learn import DEFAULT_GRID, QUICK_GRID, learn
    from vsynth.evaluate.protocol import EvalSentence
    from vsynth.model import load_model

    model = load_model(model_path)
    cb = load_codebook(codebook, model.model_id).bind(model)
    sentences = [EvalSentence(cb.names[s], cb.params[cb.offsets[s]:cb.offsets[s + 1]],
                              cb.sentence_phones(s)) for s in range(cb.n_sentences)]
    if len(sentences) < MIN_LEARN_SENTENCES:
        raise VsynthError(f"{codebook}: {len(sentences)} sentences are too few to train on "
                          f"and validate (need at least {MIN_LEARN_SENTENCES})")
    lm, choice = learn(model, sentences, cb.phone_map,
                       QUICK_GRID if grid == "quick" else DEFAULT_GRID, fps=cb.fps)
    header, arrays = lm.to_record()
    cb.learned = {"header": header, "arrays": arrays}
    cb.save(out, float16=float16)
    log.info("wrote %s: learned model on %d sentences; default mode %s", out,
             len(sentences), choice.default_mode)
    return cb.info()["learned"]


def run_learn(args) -> int:
    summary = learn_file(args.codebook, args.model, args.out or args.codebook, args.grid,
                         args.float16)
    json.dump(summary, sys.stdout, indent=2)
    print()
    return 0


def _provenance(sources, skipped) -> dict:
    """Portable provenance for the codebook's settings: the corpora the tracked videos
    came from (folder names: .../grid_s1/video/x.mpg -> grid_s1) and the counts."""
    corpora = set()
    for src in sources:
        if src:
            folder = Path(src).parent
            corpora.add((folder.parent if folder.name == "video" else folder).name)
    return {"corpora": sorted(corpora), "n_tracks": len(sources), "n_skipped": len(skipped)}


def _load(path):
    from vsynth.codebook import load_codebook
    from vsynth.paths import default_codebook_path

    return load_codebook(path or default_codebook_path())


def run_info(args) -> int:
    json.dump(_load(args.codebook).info(), sys.stdout, indent=2)
    print()
    return 0


def run_similarity(args) -> int:
    cb = _load(args.codebook)
    S = cb.similarity[args.mode]
    present = sorted({int(p) for p in cb.unit_phone})
    labels = [cb.phone_set[i] for i in present]
    if not args.png:
        print("\t" + "\t".join(labels))
        for i, lab in zip(present, labels, strict=True):
            print(lab + "\t" + "\t".join(f"{S[i, j]:.2f}" for j in present))
        return 0
    import matplotlib
    import numpy as np

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from vsynth.npzfile import atomic_path

    fig, ax = plt.subplots(figsize=(9, 8))
    im = ax.imshow(S[np.ix_(present, present)], cmap="viridis", vmin=0, vmax=1)
    ax.set_xticks(range(len(labels)), labels, rotation=90, fontsize=8)
    ax.set_yticks(range(len(labels)), labels, fontsize=8)
    ax.set_title(f"phoneme similarity S (mode {args.mode}, ν = "
                 f"{cb.sim_info[args.mode]['nu']:.3g})")
    fig.colorbar(im, ax=ax, shrink=0.8)
    fig.tight_layout()
    tmp, final = atomic_path(args.png, ".png")
    fig.savefig(tmp, dpi=100)
    tmp.replace(final)
    log.info("wrote %s", final)
    return 0
