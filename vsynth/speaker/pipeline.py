"""The speaker build: a list of stages, each a set of jobs keyed by content hashes.

A :class:`Stage` plans :class:`Job` objects (one per clip, or one for the stage); each job
names the worker function that makes it (:mod:`vsynth.speaker.tasks`), its outputs, and a
key: the hash of everything the outputs depend on (input file contents, upstream ids,
settings, the stage's version). A job whose key matches the one recorded in the manifest
and whose outputs still hash to what was recorded is skipped; any other job runs, on the
execution backend (:mod:`vsynth.parallel`). Stages whose inputs are ready run at the same
time (alignment needs no model, so it runs beside calibration and model building).

The manifest ``speaker.json`` is rewritten atomically as jobs finish (at most every few
seconds) and at the end, so an interrupted build resumes where it stopped.
"""

from __future__ import annotations

import datetime
import fcntl
import json
import logging
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import vsynth
from vsynth.corpus import list_clips
from vsynth.errors import VsynthError
from vsynth.npzfile import atomic_write_bytes, is_temporary
from vsynth.parallel import Task
from vsynth.paths import MANIFEST
from vsynth.pipelines.coding import CodingOptions
from vsynth.progress import progress
from vsynth.speaker.hashing import file_sha256

__all__ = ["BuildOptions", "Build", "Job", "Stage", "run_build", "memory_report",
           "coding_defaults", "FORMAT_VERSION"]

log = logging.getLogger("vsynth.speaker")

KIND, FORMAT_VERSION = "vsynth.speaker", 1
CHECKPOINT_S = 5.0


def coding_defaults() -> dict:
    """The stream coding settings a build fits with unless told otherwise: the
    :class:`~vsynth.pipelines.coding.CodingOptions` defaults, but its frame rate (the
    build's tracks give it)."""
    return {k: v for k, v in asdict(CodingOptions()).items() if k != "fps"}


@dataclass
class BuildOptions:
    """Every setting of a speaker build (recorded in the manifest)."""

    frames: int = 100              # calibration frames to label
    every: int = 8                 # calibrate on every K-th clip
    stride: int = 3                # every S-th frame of a clip is a candidate
    seed: int = 0
    recalibrate: bool = False      # relabel even though calibration/ has labels
    detector: str | None = None    # YuNet .onnx (model calibration and tracking)
    model: dict = field(default_factory=lambda: {"shape_variance": 0.98,
                                                 "appearance_variance": 0.98,
                                                 "combined_variance": 0.98})
    refine: bool = True            # refine the model on tracked frames (vsynth model refine)
    refine_options: dict = field(default_factory=lambda: {"frames": 2000, "components": None,
                                                          "exemplars": 1000})
    refine_exclude: list[str] = field(default_factory=list)  # clips kept out of refining
    algorithm: str | None = None   # fitting algorithm (None: the tracker's default)
    min_frames: int = 1
    constrain: bool = False        # align phones inside the .align word spans
    max_lost: float = 0.2
    nu: float | None = None
    coding: dict = field(default_factory=coding_defaults)
    coding_exclude: list[str] = field(default_factory=list)  # clips kept out of the fit
    learn: bool = True             # train the learned synthesis model (vsynth codebook learn)
    learn_grid: str = "full"       # its settings searched on validation: full or quick
    float16: bool = False          # store model and codebook at half size (as bundled)


@dataclass(frozen=True)
class Job:
    """One unit of a stage: ``fn(*args)`` on a worker, writing ``outputs``.

    ``item`` is the clip name (or the stage's own name for a whole-stage job); ``key`` the
    hash of everything the outputs depend on.
    """

    item: str
    key: str
    fn: Callable
    args: tuple
    outputs: tuple[Path, ...]
    force: bool = False  # run even if current (the user asked, e.g. --recalibrate)


@dataclass(frozen=True)
class Stage:
    """A step of the build.

    ``plan(build)`` lists its jobs (it may read earlier stages' results from
    ``build.results``); ``finish(build)`` returns the stage's summary (ids, counts) once its
    jobs are done, stored in ``build.results[name]`` and the manifest. ``after`` names the
    stages whose results ``plan`` needs; ``priority`` orders jobs waiting for a worker.
    """

    name: str
    plan: Callable
    finish: Callable
    after: tuple[str, ...] = ()
    priority: int = 0
    per_clip: bool = False


class Build:
    """The state of one build: corpus, folders, options, the records of every job."""

    def __init__(self, corpus, out, options: BuildOptions):
        self.corpus = Path(corpus).resolve()
        self.out = Path(out).resolve()
        self.options = options
        self.clips = list_clips(self.corpus)
        dupes = sorted(n for n, k in Counter(c.name for c in self.clips).items() if k > 1)
        if dupes:  # e.g. NAME.mpg beside NAME.mp4: one track file each would collide
            raise VsynthError(f"{self.corpus}: clip names are not unique: {dupes[:5]}")
        self.calibration = self.out / "calibration"
        self.tracks = self.out / "tracks"
        self.alignments = self.out / "alignments"
        self.base_model = self.out / "build" / "model.npz"    # built from the labels
        self.drafts = self.out / "build" / "draft-tracks"      # its tracks, to refine it
        self.refined = self.out / "build" / "refined.npz"     # refined on those
        self.model = self.out / "model.npz"                  # + stream coding: load this
        self.base_codebook = self.out / "build" / "codebook.npz"  # unit selection only
        self.codebook = self.out / "codebook.npz"            # + learned model: load this
        self.records: dict[str, dict[str, dict]] = {}
        self.results: dict[str, dict] = {}
        self.manifest: dict = {}
        self._sha: dict[Path, str] = {}
        self._read_manifest()

    def sha(self, path) -> str:
        """SHA-256 of a file, hashed once per build."""
        path = Path(path)
        if path not in self._sha:
            self._sha[path] = file_sha256(path)
        return self._sha[path]

    def rel(self, path: Path) -> str:
        return str(Path(path).relative_to(self.out))

    def done(self, stage: str) -> dict[str, dict]:
        """The jobs of ``stage`` that made their outputs (item -> record)."""
        return {k: r for k, r in self.records.get(stage, {}).items() if "outputs" in r}

    def _read_manifest(self) -> None:
        p = self.out / MANIFEST
        if not p.is_file():
            return
        try:
            m = json.loads(p.read_text())
            ok = m.get("kind") == KIND and m.get("format_version") == FORMAT_VERSION
        except (OSError, ValueError, AttributeError) as e:
            raise VsynthError(f"{p}: unreadable manifest ({e}); move it away to rebuild "
                              "from scratch") from None
        if not ok:
            raise VsynthError(f"{p}: not a version-{FORMAT_VERSION} speaker manifest")
        self.manifest = m
        self.records = {s: dict(items) for s, items in m.get("items", {}).items()}

    def current(self, stage: str, job: Job) -> bool:
        """Whether a job's recorded key matches and its outputs hash as recorded (or it
        failed on these very inputs for a reason in the data, which a re-run would repeat)."""
        r = self.records.get(stage, {}).get(job.item)
        if not r or r.get("key") != job.key:
            return False
        if "outputs" not in r:
            return bool(r.get("error")) and not r.get("retry")
        try:
            return all(r["outputs"].get(self.rel(p)) == file_sha256(p) for p in job.outputs)
        except OSError:  # an output was deleted
            return False


def _write_manifest(build: Build, stages, backend, t0: float, final: bool) -> None:
    failures, requeued = [], []
    for st in stages:
        for item, r in sorted(build.records.get(st.name, {}).items()):
            if r.get("error"):
                failures.append({"stage": st.name, "clip": item, "reason": r["error"]})
            if r.get("lost_workers"):
                requeued.append({"stage": st.name, "clip": item,
                                 "lost_workers": r["lost_workers"], "worker": r.get("worker")})
        for item, why in sorted(build.results.get(st.name, {}).get("skipped", {}).items()):
            failures.append({"stage": st.name, "clip": item, "reason": why})
    res = build.results
    files = {"calibration": build.rel(build.calibration), "tracks": build.rel(build.tracks),
             "alignments": build.rel(build.alignments)}
    if "coding" in res and "learn" in res:
        files.update(model=build.rel(build.model), codebook=build.rel(build.codebook))
    m = {"kind": KIND, "format_version": FORMAT_VERSION, "vsynth": vsynth.__version__,
         "complete": final and not failures and all(s.name in res for s in stages),
         "corpus": str(build.corpus), "clips": len(build.clips), "files": files,
         "model_id": res.get("coding", {}).get("model_id"),  # of model.npz
         "codebook_id": res.get("learn", {}).get("codebook_id"),   # of codebook.npz
         "coding_table": res.get("coding", {}).get("table_hash"),
         "settings": asdict(build.options),
         "backend": {"kind": backend.kind, "workers": backend.workers,
                     "address": backend.address},
         "stages": res, "memory": memory_report(res), "failures": failures,
         "requeued": requeued,
         "timings": {"build_s": round(time.perf_counter() - t0, 3),
                     "finished": datetime.datetime.now(datetime.UTC).isoformat(
                         timespec="seconds") if final else None},
         "items": build.records}
    build.manifest = m
    atomic_write_bytes(build.out / MANIFEST, json.dumps(m, indent=1).encode())


class _StageRun:
    def __init__(self, stage: Stage, jobs: dict[str, Job], reused: int, position: int):
        self.stage, self.jobs, self.reused = stage, jobs, reused
        self.left = len(jobs)
        self.t0 = time.perf_counter()
        self.cpu = 0.0
        self.bar = progress(total=len(jobs) + reused, desc=f"{stage.name:<10}",
                            unit="clip" if stage.per_clip else "job", initial=reused,
                            position=position, leave=True)


def run_build(build: Build, stages: list[Stage], backend) -> dict:
    """Run every stage on ``backend``; returns the manifest (also in ``speaker.json``).

    Raises
    ------
    VsynthError
        When a whole-stage job failed (the stages after it could not run); the manifest
        says which and why. Failed clips do not raise: they are listed in the manifest.
    """
    build.out.mkdir(parents=True, exist_ok=True)
    with open(build.out / ".build.lock", "w") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise VsynthError(f"{build.out}: another speaker build is running on this "
                              "folder") from None
        _sweep_temporaries(build.out)     # a crashed build's
        try:
            return _run(build, stages, backend)
        finally:
            _sweep_temporaries(build.out)  # workers killed mid-write (their jobs re-ran)


def _sweep_temporaries(folder: Path) -> None:
    """Remove the temporary files of atomic writes that never finished. Safe under the
    build lock: no other build writes here, and a job is only done once renamed."""
    stale = [p for p in folder.rglob(".*") if p.is_file() and is_temporary(p.name)]
    for p in stale:
        p.unlink(missing_ok=True)
    if stale:
        log.info("removed %d unfinished temporary files (writers that died)", len(stale))


def _run(build: Build, stages: list[Stage], backend) -> dict:
    t0 = time.perf_counter()
    backend.check_workers([build.corpus, build.out])
    waiting = list(stages)
    running: dict[str, _StageRun] = {}
    blocked: dict[str, str] = {}
    last_save = time.perf_counter()
    try:
        while waiting or running:
            ready = [s for s in waiting if all(a in build.results or a in blocked
                                               for a in s.after)]
            if not ready and not running:
                raise RuntimeError(f"stages {[s.name for s in waiting]} wait for stages "
                                   "that are not in the build")
            for st in ready:
                waiting.remove(st)
                why = next((f"{a} failed" for a in st.after if a in blocked), None)
                if why:
                    blocked[st.name] = why
                    continue
                run = _start(build, st, backend, stages.index(st))
                if run.left:
                    running[st.name] = run
                else:
                    _finish(build, run, blocked)
            if not running:
                continue
            done = backend.wait()
            stage, _, item = done.id.partition(":")
            run = running[stage]
            _record(build, run, run.jobs[item], done)
            run.bar.update()
            run.left -= 1
            if not run.left:
                _finish(build, running.pop(stage), blocked)
            if time.perf_counter() - last_save > CHECKPOINT_S:
                _write_manifest(build, stages, backend, t0, final=False)
                last_save = time.perf_counter()
    finally:
        for run in running.values():
            run.bar.close()
        _write_manifest(build, stages, backend, t0, final=not (waiting or running))
    if blocked:
        first = next(iter(blocked))
        raise VsynthError(f"the speaker build stopped: stage {first!r}: {blocked[first]} "
                          f"(see {build.out / MANIFEST})")
    return build.manifest


def _start(build: Build, st: Stage, backend, position: int) -> _StageRun:
    jobs = {j.item: j for j in st.plan(build)}
    todo = {k: j for k, j in jobs.items() if j.force or not build.current(st.name, j)}
    records = build.records.setdefault(st.name, {})
    for k in [k for k in records if st.per_clip and k not in jobs]:
        del records[k]  # clips no longer in the corpus
    run = _StageRun(st, todo, len(jobs) - len(todo), position)
    for j in todo.values():
        for p in j.outputs:  # stale: made from other inputs
            p.unlink(missing_ok=True)
        backend.submit(Task(f"{st.name}:{j.item}", j.fn, j.args, st.priority))
    if run.reused:
        log.info("%s: %d of %d jobs unchanged, reused", st.name, run.reused, len(jobs))
    return run


def _record(build: Build, run: _StageRun, job: Job, done) -> None:
    value = done.value if isinstance(done.value, dict) else {}
    error = done.error or value.get("error")
    r = {"key": job.key, "seconds": round(done.seconds, 3), "cpu_s": round(done.cpu, 3),
         "worker": done.worker}
    if done.peak_rss_mb is not None:
        r["peak_rss_mb"] = done.peak_rss_mb
    if done.lost_workers:
        r["lost_workers"] = done.lost_workers
        log.warning("%s: re-run after %d worker(s) died", done.id, done.lost_workers)
    if error:
        r["error"] = error
        if done.error:  # raised or lost its workers, not refused by the data: retry next run
            r["retry"] = True
        log.error("%s %s: %s", run.stage.name, job.item, error)
        for p in job.outputs:
            p.unlink(missing_ok=True)
    else:
        try:
            r["outputs"] = {build.rel(p): file_sha256(p) for p in job.outputs}
        except OSError as e:
            r.update(error=f"output missing after the job ({e})", retry=True)
        r["info"] = {k: v for k, v in value.items() if k != "error"}
    run.cpu += done.cpu
    build.records[run.stage.name][job.item] = r


def _stage_peak(records: dict[str, dict]) -> float | None:
    """The highest worker peak RSS (MiB) of a stage's jobs, as recorded when they ran."""
    peaks = [r["peak_rss_mb"] for r in records.values() if "peak_rss_mb" in r]
    return max(peaks) if peaks else None


def memory_report(results: dict[str, dict]) -> dict:
    """Each finished stage's peak worker RSS (MiB) and the highest of them."""
    per_stage = {s: r["peak_rss_mb"] for s, r in results.items()
                 if r.get("peak_rss_mb") is not None}
    return {"peak_rss_mb_per_stage": per_stage,
            "peak_rss_mb_max": max(per_stage.values()) if per_stage else None}


def _finish(build: Build, run: _StageRun, blocked: dict) -> None:
    run.bar.close()
    st = run.stage
    records = build.records.get(st.name, {})
    failed = sum(1 for r in records.values() if r.get("error"))
    if not st.per_clip and failed:
        blocked[st.name] = next(r["error"] for r in records.values() if r.get("error"))
        return
    summary = st.finish(build)
    summary.update(jobs=len(records), ran=len(run.jobs), reused=run.reused, failed=failed,
                   wall_s=round(time.perf_counter() - run.t0, 3), cpu_s=round(run.cpu, 3),
                   peak_rss_mb=_stage_peak(records))
    if st.per_clip:
        summary["ran_items"] = sorted(run.jobs)
    build.results[st.name] = summary
