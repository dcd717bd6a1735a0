"""The receiver: link -> packets -> parameters -> rendered face -> outputs (``vsynth-receive``).

============  ========================================================================
``daemon``    the entry point: settings -> pipeline, run, finish
``settings``  the schema of ``receive.toml``
``pipeline``  the loop: depacketise, conceal (playout buffer), render, output; STATUS,
              watchdog, latency
``sink``      :class:`~firmware_host.receive.sink.FrameSink`, what every output is
``outputs``   the output registry: ``file:``, ``stdout:``, ``null:``, and
``liveview``  ``http://HOST:PORT/``, a live page of the face and the link state
``v4l2out``   ``v4l2:///dev/videoN``, the face as a webcam (v4l2loopback)
``sessions``  the record of accepted sender sessions (one-way links)
============  ========================================================================

Importing this package loads nothing heavy: :func:`main` sets one BLAS thread before
numpy loads.
"""

from firmware_host.daemon import single_blas_thread

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    """``vsynth-receive`` (:func:`firmware_host.receive.daemon.main`) with one BLAS thread."""
    single_blas_thread()
    # imported here, after the BLAS setting: numpy loads with the daemon
    from firmware_host.receive.daemon import main as run

    return run(argv)
