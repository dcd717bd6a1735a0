"""The capture box and the receiver: camera and link drivers, sender and receiver pipelines.

======================  ==================================================================
``camera/``             ``open_camera(url)``: V4L2 (OpenCV, locked controls), files, the
                        mock camera with faults; pyusb discovery and resets (``usb``)
``link/``               ``open_link(url)``: serial, UDP, loop, file transports
``tracking``            camera frames -> parameters (:class:`vsynth.fit.Tracker`, frames
                        downscaled to the model's size)
``sender``              camera thread, drop-oldest queue, tracker, codec, link, STATUS
                        (both ends code through :func:`vsynth.codec.coding_for_model`)
``receiver``            link, decoder, playout concealment, renderer, output
``linkkeeper``          a link that reopens itself
``record``              parameter-stream and raw-frame recordings
``outputs``             receiver outputs: ``file:``, ``stdout:``, ``null:``
``config``              the TOML schemas (unknown keys refused, exit 78)
``notify``              ``sd_notify`` over ``$NOTIFY_SOCKET``
``service``             logging, signals, exit codes shared by the daemons
``capture``/``receive`` the ``vsynth-capture`` and ``vsynth-receive`` entry points
======================  ==================================================================
"""

import os as _os

# One BLAS thread for the daemons: the pipelines are one thread of small matrix products,
# and idle OpenBLAS workers spinning cost ~3x the CPU of the work itself (measured in the
# sender: 21.6 -> 6.3 ms a frame). Effective when numpy is not imported yet, as in
# ``vsynth-capture`` / ``vsynth-receive``; the units set the same in their environment.
for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_v, "1")
