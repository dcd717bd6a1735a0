"""What makes a pipeline a systemd service; both daemons share all of it.

============  ==========================================================================
``config``    settings dataclasses as the TOML schema; the one validator (exit 78)
``settings``  the sections both daemons have (``[link]``, ``[model]``, ``[record]``, ...)
``checks``    the checks of values that name something: files, paths written, device URLs
``service``   :func:`~firmware_host.daemon.service.run_daemon` and a daemon's
              description; signals, exit codes, the stats file
``notify``    ``sd_notify`` over ``$NOTIFY_SOCKET``
``keyfile``   the link key: read safely, created at first start (``vsynth-keygen``)
``rolling``   bounded statistics for months of running
============  ==========================================================================

This package's ``__init__`` imports nothing, so that an entry point can call
:func:`single_blas_thread` before numpy loads.
"""

import os

__all__ = ["single_blas_thread"]


def single_blas_thread() -> None:
    """One BLAS thread, unless the environment says otherwise: the pipelines are one thread
    of small matrix products, and idle OpenBLAS workers spinning cost ~3x the CPU of the
    work itself (measured in the sender: 21.6 -> 6.3 ms a frame). Effective only before
    numpy is imported, so the entry points call it first; the units set the same."""
    for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(name, "1")
