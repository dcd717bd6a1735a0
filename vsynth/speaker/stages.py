"""The stages of a speaker build, in data-flow order (see :mod:`vsynth.speaker.pipeline`).

Each stage is a ``plan`` (the jobs, with the content-hash key of each) and a ``finish``
(its summary for the manifest, read from the jobs' records). To add a stage, write the two
functions and a worker function in :mod:`vsynth.speaker.tasks`, and put a :class:`Stage`
into :data:`STAGES` after the stages it needs. A key must change whenever the output
would: hash the inputs' contents, the upstream ids, the settings, and the stage's version
string (bump it when the stage's code changes what it makes).
"""

from __future__ import annotations

import functools
import logging
from pathlib import Path

from vsynth.pipelines.codebook import (
    MIN_LEARN_SENTENCES,
    hears,
    learned_models,
    search_names,
    searched_by,
    tail_names,
)
from vsynth.pipelines.model import refine_selection
from vsynth.speaker import tasks
from vsynth.speaker.hashing import file_sha256, job_key
from vsynth.speaker.pipeline import Build, Job, Stage
from vsynth.speech.batch import find_clips

__all__ = ["STAGES"]

log = logging.getLogger("vsynth.speaker")


def _info(b: Build, stage: str, item: str | None = None) -> dict:
    return b.done(stage).get(item or stage, {}).get("info", {})


def _detector(b: Build):
    d = b.options.detector
    return (d, b.sha(d)) if d else (None, None)


# ---- calibrate: frames + proposed landmarks + review montage -------------------------
def plan_calibrate(b: Build) -> list[Job]:
    o = b.options
    videos = [c.video for c in b.clips[:: o.every]]
    key = job_key("calibrate/1", o.frames, o.stride, o.seed, [b.sha(v) for v in videos])
    labelled = sorted(b.calibration.glob("*.pts"))
    rec = b.records.get("calibrate", {}).get("calibration")
    if labelled and not o.recalibrate:
        if rec is None:
            log.info("%s: %d labelled frames not made by this build: the model uses them",
                     b.calibration, len(labelled))
        elif rec.get("key") != key:
            log.warning("the calibration clips or settings changed since %s was labelled: "
                        "its labels are kept (--recalibrate relabels; edited .pts stay)",
                        b.calibration)
        return []
    edited = {}  # hand-corrected frames (name -> hash of what dlib had proposed): kept
    if labelled:  # --recalibrate: drop the unedited proposals
        proposed = (rec or {}).get("info", {}).get("proposals", {})
        for pts in labelled:
            if proposed.get(pts.stem) == file_sha256(pts):
                for f in b.calibration.glob(f"{pts.stem}.*"):
                    f.unlink()
            elif pts.stem in proposed:
                edited[pts.stem] = proposed[pts.stem]
    return [Job("calibration", key, tasks.calibrate,
                ([str(v) for v in videos], str(b.calibration), o.frames, o.stride, o.seed,
                 edited), (b.calibration / "montage.png",), force=o.recalibrate)]


def finish_calibrate(b: Build) -> dict:
    proposed = _info(b, "calibrate", "calibration").get("proposals", {})
    labelled = sorted(b.calibration.glob("*.pts"))
    edited = [p.stem for p in labelled if p.stem in proposed and
              proposed[p.stem] != file_sha256(p)]
    return {"frames": len(labelled), "edited": edited,
            "not_proposed": sum(p.stem not in proposed for p in labelled),
            "montage": b.rel(b.calibration / "montage.png")}


# ---- model: shape, appearance and combined models + tracking calibration -------------
def plan_model(b: Build) -> list[Job]:
    labels = [(f.name, b.sha(f)) for f in sorted(b.calibration.iterdir())
              if f.is_file() and f.name != "montage.png" and not f.name.startswith(".")]
    det, det_sha = _detector(b)
    key = job_key("model/1", labels, det_sha, b.options.model)
    return [Job("model", key, tasks.build_model,
                (str(b.calibration), str(b.base_model), det, b.options.model),
                (b.base_model,))]


def finish_model(b: Build) -> dict:
    return {"model_id": _info(b, "model")["model_id"]}


# ---- per clip: track (needs the model) and align (does not) ---------------------------
def _drop_orphans(folder: Path, suffix: str, names: set[str]) -> None:
    for f in sorted(folder.glob(f"*{suffix}")):
        if f.stem not in names:
            log.warning("%s: not a clip of the corpus any more: removed", f)
            f.unlink()


def _track_jobs(b: Build, clips, folder: Path, model: Path, model_id: str) -> list[Job]:
    o = b.options
    det, det_sha = _detector(b)
    folder.mkdir(parents=True, exist_ok=True)
    _drop_orphans(folder, ".npz", {c.name for c in clips})
    jobs = []
    for c in clips:
        out = folder / f"{c.name}.npz"
        key = job_key("track/1", b.sha(c.video), model_id, det_sha, o.algorithm, o.min_frames)
        jobs.append(Job(c.name, key, tasks.track, (str(c.video), str(out), str(model),
                        model_id, det, o.algorithm, o.min_frames), (out,)))
    return jobs


def tracking_model(b: Build) -> tuple[Path, str]:
    """The model the final tracks, the codebook and the coding use: refined, or as built."""
    if b.options.refine:
        return b.refined, b.results["refine"]["model_id"]
    return b.base_model, b.results["model"]["model_id"]


# ---- refine: the appearance re-fitted on tracked frames + the mouth detail bank -------
def plan_draft(b: Build) -> list[Job]:
    """Tracks of the built model, on the clips the refinement learns from."""
    if not b.options.refine:
        return []
    clips = [c for c in b.clips if c.name not in set(b.options.refine_exclude)]
    return _track_jobs(b, clips, b.drafts, b.base_model, b.results["model"]["model_id"])


def plan_textures(b: Build) -> list[Job]:
    """One job a drafted clip: the textures of its share of the refinement's frames
    (every ``stride``-th converged frame counted over the clips in corpus order)."""
    if not b.options.refine:
        return []
    done = b.done("draft")
    drafted = [c for c in b.clips if c.name in done]
    counts = [(c.name, done[c.name]["info"]["frames"] - done[c.name]["info"]["lost"])
              for c in drafted]
    stride, offsets = refine_selection(counts, b.options.refine_options["frames"])
    model_id = b.results["model"]["model_id"]
    folder = b.out / "build" / "textures"
    folder.mkdir(parents=True, exist_ok=True)
    _drop_orphans(folder, ".npz", {c.name for c in drafted})
    jobs = []
    for c in drafted:
        out, track = folder / f"{c.name}.npz", b.drafts / f"{c.name}.npz"
        key = job_key("textures/1", model_id, sorted(done[c.name]["outputs"].values()),
                      b.sha(c.video), stride, offsets[c.name])
        jobs.append(Job(c.name, key, tasks.sample_textures,
                        (str(b.base_model), str(c.video), str(track), str(out), stride,
                         offsets[c.name]), (out,)))
    return jobs


def finish_textures(b: Build) -> dict:
    return {"clips": len(b.done("textures")),
            "frames": sum(r["info"]["frames"] for r in b.done("textures").values())}


def plan_refine(b: Build) -> list[Job]:
    o = b.options
    if not o.refine:
        return []
    det, det_sha = _detector(b)
    done = b.done("textures")
    files = [(c.name, str(b.out / "build" / "textures" / f"{c.name}.npz"))
             for c in b.clips if c.name in done]
    key = job_key("refine/2", b.results["model"]["model_id"], _hashes(b, "textures"),
                  det_sha, o.refine_options)
    return [Job("refine", key, tasks.refine_model,
                (str(b.base_model), files, str(b.calibration), str(b.refined), det,
                 o.refine_options), (b.refined,))]


def finish_refine(b: Build) -> dict:
    if not b.options.refine:
        return {"refined": False}
    return {"refined": True, "model_id": _info(b, "refine")["model_id"],
            "clips": len(b.done("textures"))}


def plan_track(b: Build) -> list[Job]:
    return _track_jobs(b, b.clips, b.tracks, *tracking_model(b))


def finish_track(b: Build, stage: str = "track") -> dict:
    ok = [r["info"] for r in b.done(stage).values()]
    fps = sorted({i["fps"] for i in ok})
    if len(fps) > 1:
        log.warning("the clips' frame rates differ (%s): the codebook will refuse them", fps)
    return {"tracked": len(ok), "frames": sum(i["frames"] for i in ok),
            "lost_frames": sum(i["lost"] for i in ok), "fps": fps[0] if fps else None}


def plan_align(b: Build) -> list[Job]:
    words = {c.name: c.align for c in find_clips(b.corpus)}
    b.alignments.mkdir(parents=True, exist_ok=True)
    _drop_orphans(b.alignments, ".TextGrid", {c.name for c in b.clips})
    jobs = []
    for c in b.clips:
        out = b.alignments / f"{c.name}.TextGrid"
        txt = words.get(c.name) or c.video.with_suffix(".txt")
        transcript = b.sha(txt) if txt.is_file() else None  # else the GRID name spells it
        key = job_key("align/1", c.name, b.sha(c.video), transcript, b.options.constrain)
        jobs.append(Job(c.name, key, tasks.align,
                        (c.name, str(c.video), str(words[c.name]) if words.get(c.name)
                         else None, str(b.alignments), b.options.constrain), (out,)))
    return jobs


def finish_align(b: Build) -> dict:
    return {"aligned": len(b.done("align"))}


# ---- codebook: trajectories + phone units + similarity --------------------------------
def _hashes(b: Build, stage: str) -> list:
    return sorted((k, sorted(r["outputs"].values())) for k, r in b.done(stage).items())


def plan_codebook(b: Build) -> list[Job]:
    o = b.options
    model, model_id = tracking_model(b)
    key = job_key("codebook/1", model_id, _hashes(b, "track"), _hashes(b, "align"),
                  o.max_lost, o.nu, o.float16)
    return [Job("codebook", key, tasks.build_codebook,
                (str(b.tracks), str(b.alignments), str(model), str(b.base_codebook),
                 o.max_lost, o.nu, o.float16), (b.base_codebook,))]


def finish_codebook(b: Build) -> dict:
    i = _info(b, "codebook")
    return {k: i[k] for k in ("codebook_id", "sentences", "units", "fps", "skipped")}


# ---- learn: the learned synthesis models, chosen on validation sentences -------------
def _learning(b: Build) -> bool:
    """Whether the build trains the learned models (asked, and sentences enough)."""
    return b.options.learn and b.results["codebook"]["sentences"] >= MIN_LEARN_SENTENCES


def plan_acoustics(b: Build) -> list[Job]:
    """One job a clip: its recording's acoustic frames (for the audio models). They need
    nothing else, so they run beside calibration; none for a corpus too small to learn."""
    if not b.options.learn or len(b.clips) < MIN_LEARN_SENTENCES:
        return []
    folder = b.out / "build" / "acoustics"
    folder.mkdir(parents=True, exist_ok=True)
    _drop_orphans(folder, ".npz", {c.name for c in b.clips})
    return [Job(c.name, job_key("acoustics/1", b.sha(c.video)), tasks.acoustics,
                (str(c.video), str(folder / f"{c.name}.npz")), (folder / f"{c.name}.npz",))
            for c in b.clips]


def finish_acoustics(b: Build) -> dict:
    return {"clips": len(b.done("acoustics"))}


def _acoustics(b: Build) -> tuple[dict, list]:
    """The codebook's sentences' acoustic files (name -> path) and their hashes."""
    names = set(_info(b, "codebook").get("names", []))
    done = {n: r for n, r in b.done("acoustics").items() if n in names}
    files = {n: str(b.out / "build" / "acoustics" / f"{n}.npz") for n in sorted(done)}
    return files, sorted((n, sorted(r["outputs"].values())) for n, r in done.items())


def _part_file(b: Build, name: str) -> Path:
    return b.out / "build" / "learn" / f"{name}.npz"


def _outputs(b: Build, stage: str, item: str) -> list:
    return sorted(b.done(stage).get(item, {}).get("outputs", {}).values())


def _part_jobs(b: Build, model: str, stage: str, names, searched: dict) -> list[Job]:
    """The jobs of the search parts or the tails ``names`` of one model (``units`` or a
    learned model); ``searched``: each tail's search parts (of stage search-MODEL)."""
    if not _learning(b):
        return []
    o = b.options
    m, model_id = tracking_model(b)
    files, hashes = _acoustics(b) if hears(model) else (None, None)
    (b.out / "build" / "learn").mkdir(parents=True, exist_ok=True)
    jobs = []
    for name in names:
        before = searched.get(name, [])
        key = job_key(f"{stage}/1", name, model_id, b.results["codebook"]["codebook_id"],
                      o.learn_grid, hashes,
                      [(n, _outputs(b, f"search-{model}", n)) for n in before])
        jobs.append(Job(name, key, tasks.learn_part,
                        (str(b.base_codebook), str(m), name, str(_part_file(b, name)),
                         o.learn_grid, files, [str(_part_file(b, n)) for n in before]),
                        (_part_file(b, name),)))
    return jobs


def _model_search(model: str, b: Build) -> list[str]:
    return searched_by(model, search_names(b.options.learn_grid))


def plan_search(b: Build, model: str) -> list[Job]:
    """One job a part of a model's validation search: a quarter of the unit-selection
    sweep, or one configuration of a learned model's grid."""
    return _part_jobs(b, model, f"search-{model}", _model_search(model, b), {})


def plan_tails(b: Build, model: str) -> list[Job]:
    """Unit selection: the sweep's best and its smoothing. A learned model: its best
    configuration's closure, take mean and gain on validation, and beside that the
    configuration trained on every sentence."""
    names = ["units"] if model == "units" else [f"post.{model}", f"final.{model}"]
    grid = _model_search(model, b)
    return _part_jobs(b, model, f"tail-{model}", names, {n: grid for n in names})


def finish_parts(b: Build, stage: str) -> dict:
    return {"parts": len(b.done(stage)),
            "scores": {n: r["info"].get("score") for n, r in sorted(b.done(stage).items())}}


def _learn_stages() -> list[Stage]:
    """A search stage and a tail stage for unit selection and for each learned model, so
    that each model's tail starts once its own grid is done."""
    out = []
    for model in ["units", *learned_models()]:
        audio = hears(model)
        out += [Stage(f"search-{model}", functools.partial(plan_search, model=model),
                      functools.partial(finish_parts, stage=f"search-{model}"),
                      after=("refine", "codebook") + (("acoustics",) if audio else ()),
                      priority=10),
                Stage(f"tail-{model}", functools.partial(plan_tails, model=model),
                      functools.partial(finish_parts, stage=f"tail-{model}"),
                      after=(f"search-{model}",), priority=10)]
    return out


_TAILS = tuple(f"tail-{m}" for m in ["units", *learned_models()])
_PARTS = tuple(f"{k}-{m}" for m in ["units", *learned_models()] for k in ("search", "tail"))


def plan_learn(b: Build) -> list[Job]:
    o = b.options
    model, model_id = tracking_model(b)
    parts = {}
    if _learning(b):
        parts = {n: str(_part_file(b, n)) for n in search_names(o.learn_grid) + tail_names()}
    elif o.learn:
        log.warning("%d sentences are too few to train the learned synthesis model on (%d "
                    "needed): the codebook has unit selection only",
                    b.results["codebook"]["sentences"], MIN_LEARN_SENTENCES)
    key = job_key("learn/5", model_id, b.results["codebook"]["codebook_id"], o.learn,
                  o.learn_grid, o.float16, sorted(h for st in _PARTS for h in _hashes(b, st)))
    return [Job("learn", key, tasks.learn_codebook,
                (str(b.base_codebook), str(model), str(b.codebook), o.float16, parts or None),
                (b.codebook,))]


def finish_learn(b: Build) -> dict:
    i = _info(b, "learn")
    learned = i.get("learned") or {}
    return {"codebook_id": i["codebook_id"], "learned": bool(learned),
            "default_mode": learned.get("default_mode")}


# ---- stream coding: the link's decorrelating transform, fitted on the tracks ----------
def _coding_tracks(b: Build) -> dict[str, dict]:
    """The tracks the codebook may use (no more than max_lost lost), less the excluded.

    They do not wait for the alignments, so the fit runs beside the last alignments."""
    o = b.options
    return {n: r for n, r in sorted(b.done("track").items())
            if r["info"]["lost"] <= o.max_lost * r["info"]["frames"]
            and n not in set(o.coding_exclude)}


def plan_coding(b: Build) -> list[Job]:
    o = b.options
    chosen = _coding_tracks(b)
    tracks = [b.tracks / f"{n}.npz" for n in chosen]
    options = {**o.coding, "fps": b.results["track"]["fps"], "float16": o.float16}
    model, model_id = tracking_model(b)
    key = job_key("coding/1", model_id,
                  [(n, sorted(r["outputs"].values())) for n, r in chosen.items()], options)
    return [Job("coding", key, tasks.fit_coding,
                (str(model), [str(t) for t in tracks], str(b.model), options),
                (b.model,))]


def finish_coding(b: Build) -> dict:
    i = _info(b, "coding")
    return {"model_id": i["model_id"], "table_hash": i["table_hash"], "build": i["build"],
            "tracks": len(_coding_tracks(b))}


STAGES = [
    Stage("calibrate", plan_calibrate, finish_calibrate, priority=10),
    Stage("model", plan_model, finish_model, after=("calibrate",), priority=10),
    Stage("align", plan_align, finish_align, per_clip=True),
    Stage("draft", plan_draft, functools.partial(finish_track, stage="draft"),
          after=("model",), priority=1, per_clip=True),
    Stage("textures", plan_textures, finish_textures, after=("model", "draft"), priority=1,
          per_clip=True),
    Stage("refine", plan_refine, finish_refine, after=("model", "textures"), priority=10),
    Stage("track", plan_track, finish_track, after=("refine",), priority=1, per_clip=True),
    Stage("codebook", plan_codebook, finish_codebook, after=("refine", "track", "align"),
          priority=10),
    Stage("acoustics", plan_acoustics, finish_acoustics, per_clip=True),
    *_learn_stages(),
    Stage("learn", plan_learn, finish_learn, after=("refine", "codebook", *_TAILS),
          priority=10),
    Stage("coding", plan_coding, finish_coding, after=("refine", "track"), priority=10),
]
