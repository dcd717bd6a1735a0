"""Progress bars on stderr (tqdm), silent when stderr is not a terminal unless forced."""

from __future__ import annotations

import sys

from tqdm import tqdm

__all__ = ["progress"]


def progress(iterable=None, total=None, desc: str = "", unit: str = "it", disable=None):
    """Wrap ``iterable`` in a tqdm bar on stderr; ``disable=None`` hides it off a terminal."""
    if disable is None:
        disable = not sys.stderr.isatty()
    return tqdm(iterable, total=total, desc=desc, unit=unit, file=sys.stderr,
                disable=disable, dynamic_ncols=True)
