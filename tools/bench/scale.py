#!/usr/bin/env python3
"""How ``vsynth speaker build`` scales: one local worker vs a Dask cluster, and resuming.

    python tools/bench/scale.py --corpus DIR --workers 2 [--out /tmp/vsynth-scale]
        [--external] [-- BUILD OPTION ...]

Builds a speaker from DIR three times, each as a user would run it (a fresh
``python -m vsynth.cli speaker build`` process, so start-up, cluster start, hashing and
every stage count): with the local backend and one worker; on a Dask LocalCluster of
``--workers`` single-threaded workers (``--external``: on separate ``dask worker``
processes, started before the timing, as on a cluster); then again on the cluster after
deleting a quarter of the cluster build's tracks (every 4th clip). Options after ``--``
go to every build.

Prints one JSON object as its last line: ``clips``, ``local_1_s``, ``dask_s``, ``speedup``
(local_1_s / dask_s), ``speedup_scheduled`` (the one-worker build's measured task CPU times
list-scheduled on the workers: what the pipeline allows on an idle machine, since wall
clock on a shared one swings with other people's load), ``identical`` (model id, codebook
id, coding table and every track file's bytes agree), ``resume_s``, ``resume_redone``
(clips re-tracked; the target is exactly the deleted ones, ``resume_exact``), the CPU
seconds of each build (children's user + system time), per-stage wall times, the load
average before and after, and memory: ``peak_rss_mb_per_stage`` (each stage's highest
worker peak RSS in MiB, imports included, over both builds) and ``peak_rss_mb_max``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))  # this checkout's vsynth, as the builds' PYTHONPATH says


def _log(*a) -> None:
    print(*a, file=sys.stderr, flush=True)


def build(corpus: Path, out: Path, backend: list[str], extra: list[str]) -> dict:
    """One ``vsynth speaker build`` in a fresh process: wall and CPU seconds, manifest."""
    argv = [sys.executable, "-m", "vsynth.cli", "-q", "speaker", "build", str(corpus),
            "-o", str(out), *backend, *extra]
    _log("+", " ".join(argv[1:]))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(REPO), *filter(None, [os.environ.get("PYTHONPATH")])]))
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    rc = subprocess.call(argv, env=env, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if rc not in (0, 1):
        raise SystemExit(f"speaker build failed with exit code {rc}")
    m = json.loads((out / "speaker.json").read_text())
    return {"wall": wall, "cpu": (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime),
            "manifest": m, "rc": rc}


def same_outputs(a: Path, ma: dict, b: Path, mb: dict) -> bool:
    if any(ma[k] != mb[k] for k in ("model_id", "codebook_id", "coding_table")):
        return False
    ta, tb = sorted((a / "tracks").glob("*.npz")), sorted((b / "tracks").glob("*.npz"))
    return ([p.name for p in ta] == [p.name for p in tb]
            and all(x.read_bytes() == y.read_bytes() for x, y in zip(ta, tb, strict=True)))


def scheduled_speedup(m: dict, workers: int) -> float:
    """Speedup an idle machine would give: the build's tasks, each taking the CPU seconds
    it took in ``m`` (the one-worker build), list-scheduled on ``workers`` workers in the
    pipeline's order (a stage's jobs wait for the stages it needs; priority first).

    The machine is shared, so wall-clock speedups swing with other people's load; this
    replays measured task costs and shows what the schedule itself allows.
    """
    from vsynth.speaker.stages import STAGES

    cost = {s.name: [r["cpu_s"] for _, r in sorted(m["items"].get(s.name, {}).items())]
            for s in STAGES}
    total = sum(map(sum, cost.values()))
    free = [0.0] * workers           # when each worker is next free
    done_at: dict[str, float] = {}   # stage -> when its last job ended
    ready: list = []                 # (priority, order, start_not_before, cost, stage)
    left = {s.name: len(cost[s.name]) for s in STAGES}
    started: set = set()
    end: dict[str, float] = {}
    order = 0
    while len(done_at) < len(STAGES):
        for s in STAGES:
            if s.name not in started and all(a in done_at for a in s.after):
                started.add(s.name)
                t0 = max([done_at[a] for a in s.after], default=0.0)
                if not cost[s.name]:
                    done_at[s.name] = t0
                for c in cost[s.name]:
                    ready.append((-s.priority, order, t0, c, s.name))
                    order += 1
        if not ready:
            continue
        w = min(range(workers), key=free.__getitem__)
        now = free[w]
        avail = [r for r in ready if r[2] <= now] or [min(ready, key=lambda r: r[2])]
        job = min(avail)
        ready.remove(job)
        free[w] = max(now, job[2]) + job[3]
        end[job[4]] = max(end.get(job[4], 0.0), free[w])
        left[job[4]] -= 1
        if not left[job[4]]:
            done_at[job[4]] = end[job[4]]
    return total / max(done_at.values())


def stage_peaks(*manifests: dict) -> dict:
    """Each stage's highest worker peak RSS (MiB) over the builds' manifests."""
    out: dict = {}
    for m in manifests:
        for s, v in m.get("memory", {}).get("peak_rss_mb_per_stage", {}).items():
            out[s] = max(out.get(s, 0.0), v)
    return out


def stage_walls(m: dict) -> dict:
    return {s: v["wall_s"] for s, v in m["stages"].items()}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--corpus", required=True, type=Path)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("/tmp/vsynth-scale"))
    ap.add_argument("--external", action="store_true",
                    help="run the Dask builds on separate `dask scheduler` and `dask worker` "
                         "processes (tools/harness/dask_cluster.py, started before the "
                         "timing) instead of a LocalCluster started by each build")
    ap.add_argument("extra", nargs=argparse.REMAINDER, help="-- then speaker build options")
    a = ap.parse_args()
    extra = a.extra[1:] if a.extra[:1] == ["--"] else a.extra
    local, dask = a.out / "local-1", a.out / f"dask-{a.workers}"
    for d in (local, dask):
        shutil.rmtree(d, ignore_errors=True)
    load0 = os.getloadavg()
    r_local = build(a.corpus, local, ["-j", "1"], extra)
    with contextlib.ExitStack() as stack:
        if a.external:
            from tools.harness.dask_cluster import external_cluster

            cluster = stack.enter_context(external_cluster(a.workers))
            backend = ["--scheduler", cluster.address]
        else:
            backend = ["--dask", f"local:{a.workers}"]
        r_dask = build(a.corpus, dask, backend, extra)
        md = r_dask["manifest"]
        tracked = sorted(md["stages"]["track"]["ran_items"])
        deleted = tracked[::4]
        for n in deleted:
            (dask / "tracks" / f"{n}.npz").unlink()
        r_resume = build(a.corpus, dask, backend, extra)
    ml = r_local["manifest"]
    mr = r_resume["manifest"]
    redone = mr["stages"]["track"]["ran_items"]
    peaks = stage_peaks(ml, md)
    out = {
        "clips": ml["clips"],
        "workers": a.workers,
        "dask_backend": "external dask worker processes" if a.external else "LocalCluster",
        "local_1_s": round(r_local["wall"], 2),
        "dask_s": round(r_dask["wall"], 2),
        "speedup": round(r_local["wall"] / r_dask["wall"], 3),
        "speedup_scheduled": round(scheduled_speedup(ml, a.workers), 3),
        "identical": same_outputs(local, ml, dask, mr),
        "resume_s": round(r_resume["wall"], 2),
        "resume_redone": len(redone),
        "resume_deleted": len(deleted),
        "resume_exact": sorted(redone) == deleted,
        "resume_ran": {s: v["ran"] for s, v in mr["stages"].items()},
        "local_1_cpu_s": round(r_local["cpu"], 2),
        "dask_cpu_s": round(r_dask["cpu"], 2),
        "peak_rss_mb_per_stage": peaks,
        "peak_rss_mb_max": max(peaks.values()) if peaks else None,
        "failures": len(ml["failures"]),
        "model_id": ml["model_id"],
        "codebook_id": ml["codebook_id"],
        "stages_local_1_s": stage_walls(ml),
        "stages_dask_s": stage_walls(md),
        "load_before": [round(x, 2) for x in load0],
        "load_after": [round(x, 2) for x in os.getloadavg()],
    }
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
