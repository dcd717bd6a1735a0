"""What a recording's files are called: stamped names beside a base, and what a crash left.

A recording is configured by a *base* path (``/var/lib/vsynth/received.mp4``); the files
are named after it with the UTC time they were started, ``received.20261222T015100Z.mp4``
(``-1``, ``-2`` ... appended when that name is taken), so a restart never overwrites an
earlier recording. While a file is being written it has a temporary name next to it: a
video the :func:`vsynth.npzfile.atomic_path` name ``.received.STAMP.mp4.XXXX.tmp.mp4``, a
parameter log ``received-params.STAMP.npz.log`` (:data:`LOG_SUFFIX`); :func:`leftovers`
finds those a crash left.
"""

from __future__ import annotations

import os
import re
import time
from pathlib import Path

__all__ = ["stamped_path", "recordings", "leftovers", "glob_escape", "name_pattern",
           "LOG_SUFFIX"]

#: The suffix of a parameter log being written (``NAME.npz.log`` becomes ``NAME.npz``).
LOG_SUFFIX = ".log"
#: Largest msgpack record accepted from a parameter log (a row is a few hundred bytes).
_STAMP = "%Y%m%dT%H%M%SZ"


def _split(base: Path) -> tuple[str, str]:
    return base.stem, base.suffix


def stamped_path(base: str | os.PathLike, now: float | None = None) -> Path:
    """A new file name for a recording of ``base``: ``STEM.STAMP[-N]SUFFIX``, never taken
    (neither the file nor its parameter log exists)."""
    base = Path(base)
    stem, suffix = _split(base)
    stamp = time.strftime(_STAMP, time.gmtime(time.time() if now is None else now))
    for k in range(10000):
        name = f"{stem}.{stamp}{f'-{k}' if k else ''}{suffix}"
        p = base.with_name(name)
        taken = p.exists() or p.with_name(name + LOG_SUFFIX).exists() or any(
            base.parent.glob(f".{glob_escape(name)}.*.tmp{suffix}"))
        if not taken:
            return p
    raise OSError(f"{base}: no free recording name for {stamp}")


def glob_escape(s: str) -> str:
    """``s`` with glob metacharacters escaped."""
    return re.sub(r"([*?\[])", r"[\1]", s)


def name_pattern(base: Path) -> re.Pattern:
    """The finished file names of ``base``'s recordings (groups: stamp, number)."""
    stem, suffix = _split(base)
    return re.compile(rf"^{re.escape(stem)}\.(\d{{8}}T\d{{6}}Z)(?:-(\d+))?{re.escape(suffix)}$")


def recordings(base: str | os.PathLike) -> list[Path]:
    """The finished files recorded for ``base``, oldest first."""
    base = Path(base)
    pat = name_pattern(base)
    found = []
    if base.parent.is_dir():
        for p in base.parent.iterdir():
            m = pat.match(p.name)
            if m:
                found.append(((m.group(1), int(m.group(2) or 0)), p))
    return [p for _, p in sorted(found)]


def leftovers(base: str | os.PathLike) -> list[Path]:
    """Files a crash left for ``base``: temporary videos, parameter logs, and the
    ``PATH.partial`` / ``.PATH.*.tmp.*`` of earlier versions."""
    base = Path(base)
    stem, suffix = _split(base)
    d = base.parent
    if not d.is_dir():
        return []
    s = glob_escape(stem)
    out = set(d.glob(f".{s}.*{suffix}.*.tmp{suffix}"))           # temporary videos
    out |= set(d.glob(f"{s}.*{suffix}{LOG_SUFFIX}"))              # parameter logs
    out |= {p for p in (base.with_name(base.name + ".partial"),) if p.exists()}
    return sorted(out)
