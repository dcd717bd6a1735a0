"""Execution backends for corpus-wide jobs: a local process pool, or a Dask cluster.

Both run :class:`Task` objects (a module-level function and its arguments) on
single-threaded worker processes and hand back one :class:`Done` per task, in the order the
tasks finish::

    backend = open_backend(jobs=2)               # or dask="local:2", scheduler="tcp://h:8786"
    backend.submit(Task("track-bbaf2n", track, (video, out, ...)))
    while backend.pending:
        done = backend.wait()

A task that raises is run again (``retries`` times); a task whose worker process dies is run
again on another worker (up to ``allowed_failures`` deaths, Dask's own rule), and
:attr:`Done.lost_workers` says how often that happened. Expected failures (a corrupt clip)
should be returned as values by the task, not raised, so they are not retried.

Workers are started by *spawn*, not fork: forking a process whose OpenCV, dlib or BLAS
threads are running can leave the child waiting forever on a lock held by a thread that was
not copied. Each worker runs BLAS and OpenCV single-threaded: the pool already uses every
core, oversubscribed BLAS threads spin rather than work, and a fixed thread count keeps
float summation order, and so every result, the same on every backend.

Dask workers must see the task's paths (a shared filesystem) and run the same vsynth;
:meth:`DaskBackend.check_workers` verifies both before any work is sent.
"""

from __future__ import annotations

import hashlib
import heapq
import itertools
import logging
import multiprocessing
import os
import socket
import time
import traceback
from collections import deque
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor
from concurrent.futures import wait as wait_futures
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import vsynth

__all__ = ["process_pool", "Task", "Done", "LocalBackend", "DaskBackend", "open_backend",
           "BackendError"]

_ONE_THREAD = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
ALLOWED_FAILURES = 3  # worker deaths a task may cause before it counts as failed (Dask's)

#: Dask settings of the LocalCluster (set them in a real cluster's Dask config too).
LOCAL_CLUSTER_CONFIG = {
    # One task a worker at a time: the queue stays on the scheduler, so a dying worker
    # takes only its running task with it, and the count of deaths is exact.
    "distributed.scheduler.worker-saturation": 1.0,
    # Dask's nanny sets MALLOC_TRIM_THRESHOLD_, which also turns off glibc's adaptive mmap
    # threshold: every large numpy temporary is then mmapped and page-faulted anew, and
    # tracking a clip costs 30% more CPU (measured, 0.26 s vs 0.20 s). None unsets it.
    "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
    # The statistical profiler samples every task's stack every 10 ms.
    "distributed.worker.profile.enabled": False,
}


class BackendError(RuntimeError):
    """The execution backend cannot be used (Dask missing, scheduler unreachable, workers
    that cannot see the data)."""


def process_pool(jobs: int, initializer=None, initargs=()) -> ProcessPoolExecutor:
    """A spawn-started pool of ``jobs`` single-threaded worker processes."""
    _child_environment()
    return ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_init, initargs=(initializer, initargs))


def _init(initializer, initargs) -> None:
    import cv2

    cv2.setNumThreads(1)
    if initializer is not None:
        initializer(*initargs)


def _child_environment() -> None:
    # Spawned children inherit the environment, and their numpy reads these on import.
    for k, v in _ONE_THREAD.items():
        os.environ.setdefault(k, v)


# ---- tasks ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Task:
    """One unit of work: ``fn(*args)`` on a worker.

    ``fn`` must be a module-level function (workers import it by name); ``args`` plain,
    picklable values (paths, numbers, small lists). Higher ``priority`` runs first.
    """

    id: str
    fn: Callable
    args: tuple = ()
    priority: int = 0


@dataclass
class Done:
    """A finished task: its return ``value``, or ``error`` (it raised on every try, or its
    workers kept dying); ``worker`` (host:pid) and ``seconds`` / ``cpu`` of the last run;
    ``lost_workers``: worker deaths while it was assigned (each caused a re-run)."""

    id: str
    value: Any = None
    error: str | None = None
    worker: str = ""
    seconds: float = 0.0
    cpu: float = 0.0
    lost_workers: int = 0
    tries: int = 1
    peak_rss_mb: float | None = None


def reset_peak_rss() -> bool:
    """Start a new peak-RSS window for this process (Linux: ``/proc/self/clear_refs``);
    ``False`` where that is not possible (the peak is then the process's lifetime peak)."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


def peak_rss_mb() -> float:
    """This process's peak resident memory (MiB) since :func:`reset_peak_rss`, or since it
    started where the window cannot be reset."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def run_task(fn, args):
    """Run one task single-threaded on a worker.

    Returns
    -------
    tuple
        ``(value, worker, wall_s, cpu_s, peak_rss_mb)``: the peak is the worker process's
        resident memory at its highest while the task ran (what a box must have free).
    """
    import cv2

    cv2.setNumThreads(1)
    reset_peak_rss()
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # the local pool sets the environment before numpy is imported
        value = fn(*args)
    else:
        with threadpool_limits(1):
            value = fn(*args)
    wall, cpu, peak = time.perf_counter() - t0, time.process_time() - c0, peak_rss_mb()
    release_memory()
    return (value, f"{socket.gethostname()}:{os.getpid()}", wall, cpu, round(peak, 1))


def release_memory() -> None:
    """Hand the heap a finished task freed back to the system (glibc keeps it otherwise),
    so that one task's peak is not carried into the next task's on the same worker."""
    import ctypes
    import gc

    gc.collect()
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):  # not glibc
        pass


def _error_text(e: BaseException) -> str:
    last = traceback.extract_tb(e.__traceback__)[-1:] if e.__traceback__ else []
    where = f" (at {last[0].filename}:{last[0].lineno})" if last else ""
    return f"{type(e).__name__}: {e}{where}"


# ---- the local process pool ----------------------------------------------------------
@dataclass(order=True)
class _Queued:
    rank: tuple
    task: Task = field(compare=False)
    tries: int = field(default=0, compare=False)
    lost: int = field(default=0, compare=False)


class LocalBackend:
    """``workers`` spawned single-threaded processes on this machine (the default).

    At most one task per worker is in flight, so when a worker dies exactly the tasks that
    were running are re-run (the pool is rebuilt: Python's pool breaks as a whole).
    """

    kind = "local"

    def __init__(self, workers: int | None = None, retries: int = 2):
        self.workers = max(1, workers or _cores())
        self.retries = retries
        self.address = f"{self.workers} local processes"
        self._queue: list[_Queued] = []
        self._running: dict = {}  # future -> _Queued
        self._done: deque[Done] = deque()
        self._order = itertools.count()
        self._pool = process_pool(self.workers)

    def check_workers(self, paths) -> None:
        """Local workers see what this process sees; nothing to check."""

    @property
    def pending(self) -> int:
        return len(self._queue) + len(self._running) + len(self._done)

    def submit(self, task: Task) -> None:
        heapq.heappush(self._queue, _Queued((-task.priority, next(self._order)), task))
        self._fill()

    def _fill(self) -> None:
        while self._queue and len(self._running) < self.workers:
            q = heapq.heappop(self._queue)
            q.tries += 1
            self._running[self._pool.submit(run_task, q.task.fn, q.task.args)] = q

    def wait(self) -> Done:
        """Block until a task finishes and return it (tasks to re-run are re-run first)."""
        while not self._done:
            finished, _ = wait_futures(list(self._running), return_when=FIRST_COMPLETED)
            for fut in finished:
                if fut in self._running:
                    self._collect(fut, self._running.pop(fut))
            self._fill()
        return self._done.popleft()

    def _collect(self, fut, q: _Queued) -> None:
        try:
            value, worker, wall, cpu, rss = fut.result()
        except BrokenProcessPool:
            self._restart([q])
        except Exception as e:
            if q.tries <= self.retries:
                heapq.heappush(self._queue, q)
            else:
                self._done.append(Done(q.task.id, error=_error_text(e), lost_workers=q.lost,
                                       tries=q.tries))
        else:
            self._done.append(Done(q.task.id, value, None, worker, wall, cpu, q.lost, q.tries,
                                   rss))

    def _restart(self, lost: list[_Queued]) -> None:
        """A worker died and took the pool with it: run every task that was running again."""
        lost += list(self._running.values())
        self._running.clear()
        self._pool.shutdown(wait=False, cancel_futures=True)
        self._pool = process_pool(self.workers)
        for q in lost:
            q.lost += 1
            if q.lost > ALLOWED_FAILURES:
                self._done.append(Done(q.task.id, error=f"its worker process died {q.lost} "
                                       "times", lost_workers=q.lost, tries=q.tries))
            else:
                heapq.heappush(self._queue, q)

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


# ---- Dask distributed ----------------------------------------------------------------
def _task_deaths(dask_scheduler, key):
    ts = dask_scheduler.tasks.get(key)
    return 0 if ts is None else int(ts.suspicious)


def code_id() -> str:
    """A hash of the vsynth source this process runs (workers must run the same code)."""
    root = Path(vsynth.__file__).parent
    h = hashlib.sha256()
    for p in sorted(root.rglob("*.py")):
        h.update(str(p.relative_to(root)).encode() + b"\0" + p.read_bytes())
    return h.hexdigest()[:16]


def _probe(paths):
    return {"code": code_id(), "host": socket.gethostname(),
            "missing": [p for p in paths if not os.path.exists(p)]}


class DaskBackend:
    """Tasks on a Dask cluster: a scheduler at ``address`` (``tcp://HOST:8786``), or a
    ``LocalCluster`` of ``local_workers`` single-threaded worker processes.

    Dask re-runs a task whose worker died (up to ``distributed.scheduler.allowed-failures``
    deaths) and a task that raised (``retries`` times).
    """

    kind = "dask"

    def __init__(self, address: str | None = None, local_workers: int | None = None,
                 retries: int = 2):
        try:
            import dask
            from distributed import Client, LocalCluster, as_completed
        except ImportError as e:
            raise BackendError("the Dask backend needs: pip install 'vsynth[dask]' "
                               f"({e})") from e
        self.retries = retries
        self._cluster = None
        if not logging.getLogger().isEnabledFor(logging.DEBUG):  # Dask's INFO is chatty
            logging.getLogger("distributed").setLevel(logging.WARNING)
        _child_environment()  # inherited by LocalCluster workers (remote ones: the nanny's)
        if address is None:
            n = max(1, local_workers or _cores())
            with dask.config.set(LOCAL_CLUSTER_CONFIG):
                self._cluster = LocalCluster(n_workers=n, threads_per_worker=1,
                                             processes=True, dashboard_address=None)
            self.client = Client(self._cluster)
            self.address = f"LocalCluster of {n} workers ({self._cluster.scheduler_address})"
        else:
            try:
                self.client = Client(address, timeout="20s")
            except OSError as e:
                raise BackendError(f"cannot reach the Dask scheduler at {address}: {e}") from e
            self.address = address
        self.workers = sum(self.client.nthreads().values())
        self._ac = as_completed()
        self._ids: dict = {}
        self._n = 0

    def check_workers(self, paths) -> None:
        """Refuse workers that run other vsynth code, run more than one thread (tasks keep
        per-process state and set BLAS to one thread), or cannot see ``paths``."""
        nthreads = self.client.nthreads()
        if not nthreads:
            raise BackendError(f"{self.address}: the cluster has no workers")
        bad = [f"{w} runs {n} threads (start workers with --nthreads 1; use --nworkers "
               "for more cores)" for w, n in nthreads.items() if n != 1]
        mine = code_id()
        for w, r in self.client.run(_probe, [str(p) for p in paths]).items():
            if r["code"] != mine:
                bad.append(f"{w} ({r['host']}) runs other vsynth code ({r['code']}, this "
                           f"is {mine})")
            if r["missing"]:
                bad.append(f"{w} ({r['host']}) cannot see {', '.join(r['missing'])}")
        if bad:
            raise BackendError("Dask workers unusable (every worker must see the corpus and "
                               "the speaker folder at the same paths): " + "; ".join(bad))

    @property
    def pending(self) -> int:
        return self._n

    def submit(self, task: Task) -> None:
        fut = self.client.submit(run_task, task.fn, task.args, pure=False,
                                 key=f"{task.id}-{os.urandom(4).hex()}",  # unique a run
                                 retries=self.retries, priority=task.priority)
        self._ids[fut.key] = task.id
        self._ac.add(fut)
        self._n += 1

    def wait(self) -> Done:
        fut = next(self._ac)
        self._n -= 1
        tid = self._ids.pop(fut.key)
        deaths = self.client.run_on_scheduler(_task_deaths, key=fut.key)
        try:
            value, worker, wall, cpu, rss = fut.result()
        except Exception as e:
            return Done(tid, error=_error_text(e), lost_workers=deaths)
        finally:
            fut.release()
        return Done(tid, value, None, worker, wall, cpu, deaths, peak_rss_mb=rss)

    def close(self) -> None:
        self.client.close()
        if self._cluster is not None:
            self._cluster.close()


def open_backend(jobs: int | None = None, dask: str | None = None,
                 scheduler: str | None = None):
    """The backend the command line asks for.

    Parameters
    ----------
    jobs : int, optional
        Local worker processes (default: the available cores).
    dask : str, optional
        ``"local:N"``: a Dask LocalCluster of N single-threaded workers.
    scheduler : str, optional
        Address of a running Dask scheduler, ``tcp://HOST:8786``.
    """
    if dask and scheduler:
        raise BackendError("give --dask or --scheduler, not both")
    if scheduler:
        return DaskBackend(address=scheduler)
    if dask:
        kind, _, n = dask.partition(":")
        if kind != "local" or (n and not n.isdigit()):
            raise BackendError(f"--dask {dask!r}: expected local or local:N")
        return DaskBackend(local_workers=int(n) if n else jobs)
    return LocalBackend(jobs)


def _cores() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") \
        else os.cpu_count() or 1
