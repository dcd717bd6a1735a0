"""Bounded statistics for services that run for months: :class:`Rolling`.

Counts and means cover every value ever added; percentiles cover the last ``window``
values (a ring buffer), so memory stays constant however long the service runs.
"""

from __future__ import annotations

import collections

import numpy as np

__all__ = ["Rolling"]


class Rolling:
    """A running count and mean, and a ring of the last ``window`` values.

    Parameters
    ----------
    window : int
        Values kept for percentiles (10000: 400 s at 25 fps).
    """

    def __init__(self, window: int = 10000) -> None:
        self._ring: collections.deque[float] = collections.deque(maxlen=max(1, window))
        self.n = 0
        self.total = 0.0

    def append(self, value: float) -> None:
        self._ring.append(float(value))
        self.n += 1
        self.total += float(value)

    def __len__(self) -> int:
        return self.n

    def __bool__(self) -> bool:
        return self.n > 0

    @property
    def mean(self) -> float:
        """Mean of every value added (nan before the first)."""
        return self.total / self.n if self.n else float("nan")

    def percentile(self, q: float) -> float:
        """The ``q``-th percentile of the last ``window`` values."""
        return float(np.percentile(np.fromiter(self._ring, float), q)) if self._ring \
            else float("nan")
