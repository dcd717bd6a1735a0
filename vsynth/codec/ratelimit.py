"""Rate limits by cause: per key (e.g. a packet's source) in a small table, and in total.

What a remote peer can trigger -- a log line, a CHALLENGE, an HTTP slot -- is limited per
source, so a flood from one address cannot use up what another one needs, and in total,
so a flood from many addresses is bounded too.  :class:`RateLimiter` is a token bucket per
key (at most ``keys`` keys are remembered, the least recently seen forgotten first) and
one over all keys.
"""

from __future__ import annotations

import time
from collections import OrderedDict
from collections.abc import Callable, Hashable

__all__ = ["RateLimiter"]


class _Bucket:
    __slots__ = ("tokens", "at")

    def __init__(self, tokens: float, at: float) -> None:
        self.tokens, self.at = tokens, at

    def take(self, now: float, rate: float, burst: float) -> bool:
        if not 0 <= now - self.at:          # a clock that went back: start over
            self.at = now
        self.tokens = min(burst, self.tokens + (now - self.at) * rate)
        self.at = now
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return True
        return False


class RateLimiter:
    """At most ``burst`` events at once and ``rate`` a second after that, per key and (with
    ``total_rate``) over all keys.

    Parameters
    ----------
    rate : float
        Events a second a key earns (e.g. ``1 / 30``: one every 30 s).
    burst : float
        Events a key may spend at once.
    keys : int
        Keys remembered (least recently seen forgotten first; a forgotten key starts
        with a full bucket, which the total bucket still bounds).
    total_rate, total_burst : float, optional
        The same over all keys (None: no total limit).
    clock : callable
        Seconds, monotonic.

    Attributes
    ----------
    suppressed : int
        Events refused since the last one allowed (any key).
    """

    def __init__(self, rate: float, burst: float = 1.0, keys: int = 16,
                 total_rate: float | None = None, total_burst: float | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.rate, self.burst, self.keys = rate, burst, keys
        self.total_rate = total_rate
        self.total_burst = total_burst if total_burst is not None else burst
        self.clock = clock
        self._buckets: OrderedDict[Hashable, _Bucket] = OrderedDict()
        self._total = _Bucket(self.total_burst, clock())
        self.suppressed = 0

    def allow(self, key: Hashable = None) -> bool:
        """Whether an event of ``key`` may happen now (spending a token if so)."""
        return self.take(key) is not None

    def take(self, key: Hashable = None) -> int | None:
        """None if an event of ``key`` is refused now; else the number refused since the
        last one allowed (for "N similar suppressed")."""
        now = self.clock()
        b = self._buckets.get(key)
        if b is None:
            b = self._buckets[key] = _Bucket(self.burst, now)
            while len(self._buckets) > self.keys:
                self._buckets.popitem(last=False)
        else:
            self._buckets.move_to_end(key)
        ok = b.take(now, self.rate, self.burst)
        if ok and self.total_rate is not None:
            ok = self._total.take(now, self.total_rate, self.total_burst)
            if not ok:
                b.tokens += 1.0              # not spent: the total refused it
        if not ok:
            self.suppressed += 1
            return None
        n, self.suppressed = self.suppressed, 0
        return n
