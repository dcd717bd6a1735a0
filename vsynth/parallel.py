"""Process pools for corpus-wide jobs (tracking, alignment).

Workers are started by *spawn*, not fork: forking a process whose OpenCV, dlib or BLAS
threads are running can leave the child waiting forever on a lock held by a thread that was
not copied. Each worker runs its BLAS and OpenCV single-threaded: the pool already uses
every core, and oversubscribed BLAS threads spin rather than work.
"""

from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor

__all__ = ["process_pool"]

_ONE_THREAD = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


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
