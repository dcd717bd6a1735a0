"""``vsynth speaker build|info``: the whole build on a backend, and a folder's manifest."""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path

from vsynth.errors import ConfigError, VsynthError
from vsynth.parallel import BackendError, open_backend
from vsynth.paths import MANIFEST
from vsynth.speaker.pipeline import Build, BuildOptions, run_build
from vsynth.speaker.stages import STAGES

__all__ = ["BuildOptions", "build_speaker", "speaker_info"]

log = logging.getLogger("vsynth.speaker")


def build_speaker(corpus: str | os.PathLike, out: str | os.PathLike, options: BuildOptions,
                  jobs: int | None = None, dask: str | None = None,
                  scheduler: str | None = None) -> dict:
    """Build (or resume) the speaker folder ``out`` from ``corpus`` on local worker
    processes (``jobs``), a Dask LocalCluster (``dask="local:N"``) or a Dask scheduler;
    returns the manifest.

    Raises
    ------
    ConfigError
        When the backend cannot be used (Dask missing, scheduler unreachable, ...).
    """
    if not Path(corpus).is_dir():
        raise FileNotFoundError(f"{corpus}: no such corpus folder")
    if options.detector and not Path(options.detector).is_file():
        raise FileNotFoundError(f"{options.detector}: no such face detector model")
    build = Build(corpus, out, options)
    try:
        backend = open_backend(jobs, dask, scheduler)
        try:
            log.info("building speaker %s from %d clips on %s", build.out, len(build.clips),
                     backend.address)
            return run_build(build, STAGES, backend)
        finally:
            backend.close()
    except BackendError as e:
        raise ConfigError(str(e)) from None


def speaker_info(folder: str | os.PathLike) -> dict:
    """A speaker folder's manifest, without its per-item records."""
    p = Path(folder) / MANIFEST
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no such manifest (not a speaker folder)")
    try:
        m = json.loads(p.read_text())
    except ValueError as e:
        raise VsynthError(f"{p}: unreadable manifest ({e})") from None
    m.pop("items", None)
    return m
