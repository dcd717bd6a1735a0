"""A Dask cluster of separate processes on this machine: ``dask scheduler`` and ``dask
worker`` started as a user would start them on a cluster's hosts (not a LocalCluster inside
the build), for the tests and the scale bench.

    with external_cluster(workers=2) as c:
        build(... "--scheduler", c.address)
        c.worker_pids()           # the worker processes (to kill one)

Every process gets this checkout on ``PYTHONPATH`` (the workers must run the same vsynth
as the build: :meth:`vsynth.parallel.DaskBackend.check_workers`), BLAS on one thread, and
the Dask settings of :data:`vsynth.parallel.LOCAL_CLUSTER_CONFIG` through a config file
(``DASK_CONFIG``), as docs/speaker.md tells a cluster's operator to set them.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from tools.harness.ports import free_port  # noqa: E402

__all__ = ["ExternalCluster", "external_cluster", "dask_config_yaml", "executing"]


def executing(dask_worker) -> tuple[int, list[str]]:
    """``client.run(executing)``: each worker's process id and the keys of the tasks it is
    running (defined here, not in a test module, so that workers can import it)."""
    return os.getpid(), [str(ts.key) for ts in dask_worker.state.executing]


def dask_config_yaml() -> str:
    """The Dask settings of a cluster for speaker builds, as a Dask YAML config file."""
    import yaml

    from vsynth.parallel import LOCAL_CLUSTER_CONFIG

    tree: dict = {}
    for dotted, value in LOCAL_CLUSTER_CONFIG.items():
        *path, last = dotted.split(".")
        node = tree
        for p in path:
            node = node.setdefault(p, {})
        node[last] = value
    return yaml.safe_dump(tree, sort_keys=True)


@dataclass
class ExternalCluster:
    """A running scheduler and its worker processes (see :func:`external_cluster`)."""

    address: str
    scheduler: subprocess.Popen
    workers: list[subprocess.Popen] = field(default_factory=list)

    def worker_pids(self) -> dict[str, int]:
        """Worker address -> the process id running its tasks."""
        from distributed import Client

        with Client(self.address, timeout="10s") as c:
            return c.run(os.getpid)


def _environment(config_dir: str) -> dict:
    env = dict(os.environ, DASK_CONFIG=config_dir, OPENBLAS_NUM_THREADS="1",
               OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), *filter(None, [env.get("PYTHONPATH")])])
    return env


def _wait_for_workers(address: str, n: int, procs, timeout: float) -> None:
    from distributed import Client

    deadline = time.monotonic() + timeout
    with Client(address, timeout=f"{timeout}s") as c:
        while len(c.nthreads()) < n:
            dead = [p.args for p in procs if p.poll() is not None]
            if dead or time.monotonic() > deadline:
                raise RuntimeError(f"the Dask cluster did not start ({len(c.nthreads())} of "
                                   f"{n} workers; exited: {dead})")
            time.sleep(0.2)


def _stop(procs) -> None:
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    for p in procs:
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


@contextlib.contextmanager
def external_cluster(workers: int = 2, nanny: bool = True, timeout: float = 60.0):
    """Start ``dask scheduler`` and ``workers`` ``dask worker`` processes (one thread
    each) on 127.0.0.1; yields an :class:`ExternalCluster`; stops them on exit.

    With ``nanny`` (Dask's default) a killed worker process is restarted by its nanny.
    """
    port = free_port(socket.SOCK_STREAM)
    address = f"tcp://127.0.0.1:{port}"
    with tempfile.TemporaryDirectory(prefix="vsynth-dask-") as cfg:
        Path(cfg, "vsynth.yaml").write_text(dask_config_yaml())
        env = _environment(cfg)
        quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL, "env": env,
                 "cwd": cfg}
        sched = subprocess.Popen([sys.executable, "-m", "dask", "scheduler", "--host",
                                  "127.0.0.1", "--port", str(port), "--no-dashboard"],
                                 **quiet)
        cluster = ExternalCluster(address, sched)
        try:
            for i in range(workers):
                cluster.workers.append(subprocess.Popen(
                    [sys.executable, "-m", "dask", "worker", address, "--nthreads", "1",
                     "--name", f"w{i}", "--no-dashboard",
                     "--nanny" if nanny else "--no-nanny"], **quiet))
            _wait_for_workers(address, workers, [sched, *cluster.workers], timeout)
            yield cluster
        finally:
            _stop([*cluster.workers, sched])
