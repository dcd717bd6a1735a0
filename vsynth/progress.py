"""Progress bars on stderr (tqdm): shown on a terminal, hidden off one and under ``-q``."""

from __future__ import annotations

import logging
import sys

from tqdm import tqdm

__all__ = ["progress"]


def progress(iterable=None, total=None, desc: str = "", unit: str = "it", disable=None,
             **kwargs):
    """Wrap ``iterable`` in a tqdm bar on stderr.

    ``disable=None`` hides the bar when stderr is not a terminal or when logging is set to
    errors only (``vsynth -q``). Further keyword arguments (``initial``, ``position``,
    ``leave``) go to tqdm.
    """
    if disable is None:
        disable = (not sys.stderr.isatty()
                   or logging.getLogger("vsynth").getEffectiveLevel() > logging.WARNING)
    return tqdm(iterable, total=total, desc=desc, unit=unit, file=sys.stderr,
                disable=disable, dynamic_ncols=True, **kwargs)
