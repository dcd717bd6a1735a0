"""``vsynth speaker build`` on a small real corpus: local pool vs Dask, resume, faults."""

from __future__ import annotations

import os
import signal
import threading
import time

import numpy as np
import pytest

from tests.vsynth.speaker.conftest import CLIPS, CORRUPT, build
from vsynth.speaker.stages import STAGES

pytest.importorskip("distributed", reason="the Dask backend needs the dask extra")


def _files(folder, pattern):
    return {p.name: p.read_bytes() for p in sorted(folder.glob(pattern))}


def test_local_build_makes_a_speaker_and_lists_the_corrupt_clip(local_speaker):
    from vsynth.codebook import load_codebook
    from vsynth.fit import load_track
    from vsynth.model import load_model
    from vsynth.paths import speaker_files

    out, rc, m = local_speaker
    assert rc == 1  # finished, one clip failed
    assert [(f["stage"], f["clip"]) for f in m["failures"]
            if f["stage"] == "track"] == [("track", CORRUPT)]
    reason = next(f["reason"] for f in m["failures"] if f["stage"] == "track")
    assert "truncated" in reason and CORRUPT in reason
    model_file, codebook_file = speaker_files(out)
    model = load_model(model_file)
    cb = load_codebook(codebook_file, model.model_id)
    assert model.model_id == m["model_id"] == load_model(out / "build/refined.npz").model_id
    assert m["stages"]["model"]["model_id"] != model.model_id  # refined on draft tracks
    assert m["stages"]["refine"]["clips"] == len(CLIPS)
    assert model.extras.keys() >= load_model(out / "build/refined.npz").extras.keys()
    assert sorted(cb.names) == CLIPS
    assert m["stages"]["calibrate"]["frames"] == 20
    assert (out / "calibration" / "montage.png").stat().st_size > 0
    assert m["coding_table"] and "stream_matrix" in model.extras
    for n in CLIPS:
        t = load_track(out / "tracks" / f"{n}.npz", model.model_id)
        assert t.n_frames == 75 and t.converged.mean() > 0.9
        rec = m["items"]["track"][n]
        assert rec["outputs"] and rec["worker"] and rec["seconds"] > 0
    assert not (out / "tracks" / f"{CORRUPT}.npz").exists()
    assert m["stages"]["track"]["failed"] == 1 and m["stages"]["track"]["tracked"] == 4
    # every stage that ran reports its workers' peak memory, and the build the highest
    peaks = m["memory"]["peak_rss_mb_per_stage"]
    ran = {s for s, v in m["stages"].items() if v["ran"]}
    assert ran >= {"calibrate", "model", "draft", "textures", "refine", "track", "codebook"}
    assert set(peaks) == ran and all(50 < v < 4096 for v in peaks.values()), peaks
    assert m["memory"]["peak_rss_mb_max"] == max(peaks.values())
    assert peaks["refine"] == max(r["peak_rss_mb"] for r in m["items"]["refine"].values())
    assert not m["complete"] and m["timings"]["finished"]


def test_say_renders_from_the_speaker_folder(local_speaker, tmp_path):
    from vsynth.cli import main

    out = local_speaker[0]
    assert main(["say", "-s", str(out), "bin blue at f two now", "--params",
                 str(tmp_path / "p.npz")]) == 0
    with np.load(tmp_path / "p.npz") as z:
        assert z["params"].shape[0] > 25


def test_dask_local_cluster_gives_identical_outputs(local_speaker, small_corpus, tmp_path):
    local, _, ml = local_speaker
    rc, md = build(small_corpus, tmp_path / "dask", "--dask", "local:2")
    assert rc == 1 and md["backend"]["kind"] == "dask" and md["backend"]["workers"] == 2
    for k in ("model_id", "codebook_id", "coding_table"):
        assert md[k] == ml[k], k
    assert _files(tmp_path / "dask" / "tracks", "*.npz") == _files(local / "tracks", "*.npz")
    assert (_files(tmp_path / "dask" / "alignments", "*.TextGrid")
            == _files(local / "alignments", "*.TextGrid"))
    assert md["failures"] == ml["failures"]


def test_deleting_tracks_redoes_only_those(speaker_copy, small_corpus):
    gone = CLIPS[1:3]
    before = _files(speaker_copy / "tracks", "*.npz")
    for n in gone:
        (speaker_copy / "tracks" / f"{n}.npz").unlink()
    stale = speaker_copy / "tracks" / f".{gone[0]}.npz.k1ll3d_x.tmp.npz"   # a dead writer's
    stale.write_bytes(b"PK\x03\x04 torn")
    rc, m = build(small_corpus, speaker_copy, "-j", "2")
    assert not stale.exists()
    assert rc == 1  # the corrupt clip's failure stands (its input is unchanged)
    ran = {s: v["ran"] for s, v in m["stages"].items()}
    assert set(ran) == {s.name for s in STAGES}
    assert {s: n for s, n in ran.items() if n} == {"track": 2}
    assert m["stages"]["track"]["ran_items"] == gone
    assert _files(speaker_copy / "tracks", "*.npz") == before  # byte-identical again
    assert [f["clip"] for f in m["failures"] if f["stage"] == "track"] == [CORRUPT]


def test_an_edited_pts_is_kept_and_rebuilds_the_model(speaker_copy, small_corpus,
                                                      local_speaker):
    from vsynth.geometry import read_pts, write_pts

    pts = sorted((speaker_copy / "calibration").glob("*.pts"))[0]
    p = read_pts(pts)
    p[48] += (1.5, -1.0)  # a hand correction of the mouth corner
    write_pts(pts, p)
    edited = pts.read_bytes()
    rc, m = build(small_corpus, speaker_copy, "-j", "2")
    assert rc == 1
    assert pts.read_bytes() == edited
    assert m["stages"]["calibrate"]["edited"] == [pts.stem]
    assert m["stages"]["calibrate"]["ran"] == 0 and m["stages"]["model"]["ran"] == 1
    assert m["model_id"] != local_speaker[2]["model_id"]
    assert m["stages"]["refine"]["ran"] == 1
    assert m["stages"]["track"]["ran"] == len(CLIPS) + 1  # new model: every clip again


def test_recalibrate_relabels_but_keeps_the_edited_pts(speaker_copy, small_corpus):
    from vsynth.geometry import read_pts, write_pts

    labelled = sorted((speaker_copy / "calibration").glob("*.pts"))
    before = {p.name: p.read_bytes() for p in labelled}
    p = read_pts(labelled[0])
    p[30] += (0.0, 2.0)
    write_pts(labelled[0], p)
    edited = labelled[0].read_bytes()
    rc, m = build(small_corpus, speaker_copy, "-j", "2", "--recalibrate")
    assert rc == 1 and m["stages"]["calibrate"]["ran"] == 1
    assert labelled[0].read_bytes() == edited
    assert m["stages"]["calibrate"]["edited"] == [labelled[0].stem]
    after = {p.name: p.read_bytes() for p in (speaker_copy / "calibration").glob("*.pts")}
    assert {k: v for k, v in after.items() if k != labelled[0].name} == \
        {k: v for k, v in before.items() if k != labelled[0].name}  # proposed again alike


def test_external_dask_workers_build_the_same_speaker_through_a_kill_in_refinement(
        local_speaker, small_corpus, tmp_path):
    """`dask worker` processes started apart from the build (as on a cluster): the same
    model, codebook, coding and tracks as the local pool, though a worker is killed while
    it samples a clip's textures or fits the refined model (its nanny restarts it)."""
    from distributed import Client

    from tools.harness.dask_cluster import executing, external_cluster

    local, _, ml = local_speaker
    out = tmp_path / "cluster"
    result = {}
    with external_cluster(workers=2) as cluster, Client(cluster.address) as client:
        def run():
            result["rc"], result["m"] = build(small_corpus, out, "--scheduler",
                                              cluster.address)

        t = threading.Thread(target=run)
        t.start()
        killed = _kill_one(client, ("textures:", "refine:"), t, executing)
        t.join(300)
    assert killed, "no refinement task was seen running"
    m = result["m"]
    assert result["rc"] == 1 and m["backend"]["address"] == cluster.address
    for k in ("model_id", "codebook_id", "coding_table"):
        assert m[k] == ml[k], k
    assert _files(out / "tracks", "*.npz") == _files(local / "tracks", "*.npz")
    assert m["failures"] == ml["failures"]
    stage, _, rest = killed.partition(":")
    requeued = {(r["stage"], r["clip"]): r["lost_workers"] for r in m["requeued"]}
    assert requeued.get((stage, rest.rsplit("-", 1)[0]), 0) >= 1, (killed, m["requeued"])


def _kill_one(client, prefixes, thread, executing, timeout=120.0):
    """Kill the first worker seen running a task whose key starts with one of
    ``prefixes`` (``executing``: what ``client.run`` asks each worker); returns that
    task's key (None if none was seen)."""
    deadline = time.monotonic() + timeout
    while thread.is_alive() and time.monotonic() < deadline:
        for pid, keys in client.run(executing).values():
            hit = next((k for k in keys if k.startswith(prefixes)), None)
            if hit:
                os.kill(pid, signal.SIGKILL)
                return hit
        time.sleep(0.02)
    return None


def _executing(dask_worker):
    return os.getpid(), [str(ts.key) for ts in dask_worker.state.executing]


def test_a_killed_worker_does_not_fail_the_build(speaker_copy, small_corpus, local_speaker):
    from distributed import Client, LocalCluster

    for f in (speaker_copy / "tracks").glob("*.npz"):
        f.unlink()
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        result = {}

        def run():
            result["rc"], result["m"] = build(small_corpus, speaker_copy, "--scheduler",
                                              cluster.scheduler_address)

        t = threading.Thread(target=run)
        t.start()
        killed, deadline = None, time.monotonic() + 120
        while killed is None and t.is_alive() and time.monotonic() < deadline:
            for pid, keys in client.run(_executing).values():
                if any(k.startswith("track:") for k in keys):
                    os.kill(pid, signal.SIGKILL)
                    killed = next(k for k in keys if k.startswith("track:"))
                    break
            time.sleep(0.02)
        t.join(300)
    assert killed, "no track task was seen running"
    clip = killed.split(":", 1)[1].rsplit("-", 1)[0]
    m = result["m"]
    assert result["rc"] == 1  # only the corrupt clip failed
    assert [f["clip"] for f in m["failures"] if f["stage"] == "track"] == [CORRUPT]
    requeued = {r["clip"]: r["lost_workers"] for r in m["requeued"]}
    assert requeued.get(clip, 0) >= 1, (clip, m["requeued"])
    assert (_files(speaker_copy / "tracks", "*.npz")
            == _files(local_speaker[0] / "tracks", "*.npz"))
