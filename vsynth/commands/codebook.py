"""``vsynth codebook build|add|info|similarity``."""

from __future__ import annotations

import json
import logging
import sys
from pathlib import Path

import numpy as np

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
            b.add_argument("codebook", help="codebook to extend")
        b.add_argument("--tracks", required=True, help="folder of track files")
        b.add_argument("--alignments", required=True, help="folder of TextGrid files")
        b.add_argument("-m", "--model", required=True, help="the model the tracks used")
        b.add_argument("-o", "--out", required=(name == "build"),
                       help="codebook file to write" + (" (default: in place)"
                                                        if name == "add" else ""))
        b.add_argument("--max-lost", type=float, default=0.2,
                       help="skip sentences with more than this share of lost frames "
                            "(default 0.2); shorter losses are interpolated")
        b.add_argument("--float16", action="store_true", help="store trajectories as float16")
        if name == "build":
            b.add_argument("--nu", type=float, help="similarity spread ν (default: the median "
                                                    "phone distance maps to 0.5)")
        b.set_defaults(func=run_build if name == "build" else run_add)
    i = s.add_parser("info", help="summarise a codebook")
    i.add_argument("codebook", nargs="?", help="default: the bundled speaker's")
    i.set_defaults(func=run_info)
    m = s.add_parser("similarity", help="print or draw a phoneme similarity matrix")
    m.add_argument("codebook", nargs="?", help="default: the bundled speaker's")
    m.add_argument("--mode", default="separate", choices=["shape", "separate", "combined"])
    m.add_argument("--png", help="draw the matrix as a heat map with phone labels")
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


def _interpolate_lost(params: np.ndarray, lost: np.ndarray) -> np.ndarray:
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


def run_build(args) -> int:
    from vsynth.codebook import build_codebook
    from vsynth.model import load_model

    model = load_model(args.model)
    sentences, fps, sources, skipped = load_sentences(args.tracks, args.alignments,
                                                      model.model_id, args.max_lost)
    bg, bgp = _background(sentences, sources)
    cb = build_codebook(model, sentences, fps, args.nu, bg, bgp)
    cb.save(args.out, float16=args.float16)
    log.info("wrote %s: %d sentences, %d units", args.out, cb.n_sentences, cb.n_units)
    return 1 if skipped else 0


def run_add(args) -> int:
    from vsynth.codebook import add_sentences, load_codebook
    from vsynth.model import load_model

    model = load_model(args.model)
    cb = load_codebook(args.codebook, model.model_id)
    sentences, fps, _, skipped = load_sentences(args.tracks, args.alignments, model.model_id,
                                                args.max_lost)
    if abs(fps - cb.fps) > 1e-6:
        raise VsynthError(f"tracks are {fps} fps, the codebook {cb.fps}")
    out = add_sentences(cb, model, sentences)
    out.save(args.out or args.codebook, float16=args.float16)
    log.info("codebook now %d sentences (%+d)", out.n_sentences,
             out.n_sentences - cb.n_sentences)
    return 1 if skipped else 0


def _load(path):
    from vsynth.codebook import load_codebook
    from vsynth.speaker import default_codebook_path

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
