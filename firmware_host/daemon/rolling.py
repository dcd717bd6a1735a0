"""Bounded statistics for services that run for months.

:class:`Rolling`: counts and means cover every value ever added; percentiles cover the
last ``window`` values, kept in a preallocated ring, so memory is constant from the first
value on.
"""

from __future__ import annotations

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
        self._ring = np.zeros(max(1, int(window)), np.float64)
        self.n = 0
        self.total = 0.0

    def append(self, value: float) -> None:
        self._ring[self.n % self._ring.size] = value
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
        """The ``q``-th percentile of the last ``window`` values (nan before the first)."""
        if not self.n:
            return float("nan")
        return float(np.percentile(self._ring[: min(self.n, self._ring.size)], q))
