"""Rolling statistics: all-time count and mean, percentiles over a fixed ring."""

from __future__ import annotations

import math

import numpy as np

from firmware_host.daemon.rolling import Rolling


def test_rolling_keeps_a_fixed_window():
    r = Rolling(window=100)
    assert not r and math.isnan(r.percentile(50)) and math.isnan(r.mean)
    ring = r._ring
    for v in range(1000):
        r.append(v)
    assert r._ring is ring and ring.size == 100           # no growth, ever
    assert len(r) == 1000 and r.mean == np.mean(np.arange(1000))
    assert r.percentile(0) == 900 and r.percentile(100) == 999   # the last 100 only
