"""The capture box and the receiver: the appliance, one package a step of the flow.

=============  ======================================================================
``capture/``   ``vsynth-capture``: camera thread, tracking, packetising, the link
``receive/``   ``vsynth-receive``: depacketising, concealment, rendering, the outputs
               (file, stdout, live page, v4l2loopback)
``camera/``    ``open_camera(url)``: V4L2 (OpenCV, locked controls), files, the mock
               camera with faults; pyusb discovery and resets (``usb``)
``link/``      ``open_link(url)``: serial, UDP, loop, file transports; ``LinkKeeper``
``recording/`` crash-safe recordings: stamped names, recovery, retention, segmented
               video, parameter logs, the recorders
``daemon/``    what makes a pipeline a service: settings and their validation (exit
               78), checks, ``run_daemon``, ``sd_notify``, the link key, rolling stats
``urls``       device URLs and typed values (the options' and the settings' specs)
=============  ======================================================================

Layers (``tests/test_layers.py``): ``urls`` < ``camera``, ``link``; ``recording``;
``daemon`` (urls, camera, link) < ``capture``, ``receive``. Both ends code through
:func:`vsynth.codec.coding_for_model`.
"""
