"""Execution backends: retries of a raising task, re-runs after a worker dies, one thread."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from vsynth.parallel import LocalBackend, Task, open_backend


def square(x):
    return x * x


def fail_once(marker: str):
    """Raise the first time (no marker yet), succeed the second."""
    if not os.path.exists(marker):
        Path(marker).touch()
        raise OSError("transient")
    return "ok"


def die_once(marker: str):
    """Kill the worker process the first time, succeed the second."""
    if not os.path.exists(marker):
        Path(marker).touch()
        os._exit(9)
    return os.getpid()


def blas_threads():
    from threadpoolctl import threadpool_info

    return sorted({i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"})


def _run_all(backend, tasks):
    for t in tasks:
        backend.submit(t)
    out = {}
    while backend.pending:
        d = backend.wait()
        out[d.id] = d
    return out


@pytest.fixture(params=["local", "dask"])
def backend(request):
    if request.param == "dask":
        pytest.importorskip("distributed", reason="the Dask backend needs the dask extra")
        b = open_backend(dask="local:2")
    else:
        b = LocalBackend(2)
    yield b
    b.close()


def test_results_retries_and_one_blas_thread(backend, tmp_path):
    pytest.importorskip("threadpoolctl")
    tasks = [Task(f"sq:{i}", square, (i,)) for i in range(6)]
    tasks += [Task("flaky", fail_once, (str(tmp_path / "m"),)), Task("blas", blas_threads)]
    out = _run_all(backend, tasks)
    assert {k: d.value for k, d in out.items() if k.startswith("sq:")} == \
        {f"sq:{i}": i * i for i in range(6)}
    assert out["flaky"].value == "ok" and out["flaky"].error is None
    assert out["blas"].value == [1]
    assert all(d.worker and d.seconds >= 0 for d in out.values())


def test_a_dying_worker_is_replaced_and_its_task_rerun(backend, tmp_path):
    out = _run_all(backend, [Task("die", die_once, (str(tmp_path / "m"),))]
                   + [Task(f"sq:{i}", square, (i,)) for i in range(4)])
    assert out["die"].error is None and out["die"].lost_workers == 1
    assert out["die"].value != os.getpid()
    assert all(out[f"sq:{i}"].value == i * i for i in range(4))


def test_a_task_that_always_raises_is_reported(tmp_path):
    b = LocalBackend(1, retries=1)
    try:
        out = _run_all(b, [Task("bad", square, ("x",))])
    finally:
        b.close()
    assert "TypeError" in out["bad"].error and out["bad"].tries == 2


def test_backend_choice_is_checked():
    from vsynth.parallel import BackendError

    with pytest.raises(BackendError):
        open_backend(dask="remote:3")
    with pytest.raises(BackendError):
        open_backend(dask="local:2", scheduler="tcp://127.0.0.1:1")


def test_dask_workers_that_cannot_do_the_work_are_refused(tmp_path):
    pytest.importorskip("distributed", reason="the Dask backend needs the dask extra")
    from distributed import LocalCluster

    from vsynth.parallel import BackendError, DaskBackend

    with LocalCluster(n_workers=1, threads_per_worker=2, processes=True,
                      dashboard_address=None) as cluster:
        b = DaskBackend(address=cluster.scheduler_address)
        try:
            with pytest.raises(BackendError, match="2 threads") as e:
                b.check_workers([tmp_path, tmp_path / "not-shared"])
            assert "cannot see" in str(e.value) and "not-shared" in str(e.value)
        finally:
            b.close()


def hold(mb: int) -> int:
    """Touch ``mb`` MiB for a moment, then free it."""
    import numpy as np

    a = np.ones(mb * 2**20 // 8)
    return int(a[-1])


def test_each_task_reports_its_own_peak_memory(backend):
    # a big task, then small ones on the same workers: each peak is the task's own
    out = _run_all(backend, [Task("big", hold, (400,))])
    small = _run_all(backend, [Task(f"small{i}", hold, (1,)) for i in range(2)])
    big = out["big"].peak_rss_mb
    assert big is not None and big > 400
    assert all(d.peak_rss_mb < big - 300 for d in small.values()), \
        (big, [d.peak_rss_mb for d in small.values()])
