"""Recordings that survive a crash: unique names, segments, recovery and retention.

=============  ===================================================================
``names``      stamped file names beside a base; what a crash left (:func:`leftovers`)
``retention``  :class:`Retention`: age, size and free-space limits, oldest deleted first
``paramlog``   the parameter log (flushed msgpack rows) and the ``.npz`` it becomes;
               :func:`load_stream` reads a recording back
``recovery``   :func:`recover` turns a crash's leftovers into finished files;
               :class:`Pause` after a write failure (the service goes on)
``video``      :class:`SegmentedVideo`: fragmented MP4 segments
``recorders``  :class:`StreamRecorder` (parameter rows), :class:`FrameRecorder` (camera
               frames, from its own thread)
``memory``     :func:`release_memory` after each finished file
=============  ===================================================================
"""

from firmware_host.recording.names import leftovers, recordings, stamped_path
from firmware_host.recording.paramlog import STREAM_KIND, load_stream, read_log
from firmware_host.recording.recorders import FrameRecorder, StreamRecorder
from firmware_host.recording.recovery import Pause, paused_note, recover
from firmware_host.recording.retention import Retention, free_mb, prune
from firmware_host.recording.video import SegmentedVideo

__all__ = ["stamped_path", "recordings", "leftovers", "load_stream", "read_log", "STREAM_KIND",
           "StreamRecorder", "FrameRecorder", "recover", "Pause", "paused_note", "Retention",
           "prune", "free_mb", "SegmentedVideo"]
