"""The capture box: camera frame -> parameters -> packets -> link (``vsynth-capture``).

=================  ====================================================================
``daemon``         the entry point: settings -> pipeline, run, finish
``settings``       the schema of ``capture.toml``
``camera_worker``  the camera thread and its drop-oldest frame queue
``tracking``       camera frame -> parameters (:class:`vsynth.fit.Tracker` at the
                   model's scale)
``pipeline``       the loop: track, packetise, send; STATUS, HELLO, watchdog
=================  ====================================================================

Importing this package loads nothing heavy: :func:`main` sets one BLAS thread before
numpy loads.
"""

from firmware_host.daemon import single_blas_thread

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    """``vsynth-capture`` (:func:`firmware_host.capture.daemon.main`) with one BLAS thread."""
    single_blas_thread()
    # imported here, after the BLAS setting: numpy loads with the daemon
    from firmware_host.capture.daemon import main as run

    return run(argv)
