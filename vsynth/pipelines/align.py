"""``vsynth align``: force-align every clip of a corpus folder to phones (TextGrid files)."""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path

from vsynth.npzfile import atomic_write_bytes
from vsynth.speech.batch import align_corpus, boundary_summary, find_clips

__all__ = ["align_folder"]

log = logging.getLogger(__name__)


def align_folder(corpus: str | os.PathLike, out: str | os.PathLike, jobs: int | None = None,
                 constrain: bool = False, limit: int | None = None,
                 report: str | os.PathLike | None = None) -> tuple[dict, dict[str, str], int]:
    """Align the clips of ``corpus`` (the first ``limit``) in parallel into
    ``out/NAME.TextGrid``; with ``constrain``, inside the word spans of the ``.align``
    files. ``report`` gets a JSON of the summary and the failures.

    Returns
    -------
    summary : dict
        :func:`vsynth.speech.batch.boundary_summary` of the results.
    failures : dict of str to str
        Clip name -> why it failed.
    n_clips : int
    """
    clips = find_clips(Path(corpus))
    if limit:
        clips = clips[:limit]
    if not clips:
        raise FileNotFoundError(f"{corpus}: no media files found")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    results = align_corpus(clips, out, jobs=jobs, constrain=constrain)
    summary = boundary_summary(results)
    failures = {r.name: r.error for r in results if r.error}
    if report:
        atomic_write_bytes(report, json.dumps(
            {"summary": summary, "failures": failures}, indent=1).encode())
    log.info("%d of %d clips aligned; TextGrids in %s", len(results) - len(failures),
             len(results), out)
    return summary, failures, len(results)
