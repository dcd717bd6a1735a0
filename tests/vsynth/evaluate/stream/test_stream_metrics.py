"""Metrics of the stream / video-codec comparison on hand-made cases."""

from __future__ import annotations

import numpy as np
import pytest

from vsynth.evaluate.stream.compare import interpolate_rate, pool, summarise_setting
from vsynth.evaluate.stream.metrics import (
    FROZEN_BELOW,
    box_from_points,
    box_psnr,
    mask_psnr,
    motion_summary,
    mouth_box,
    mouth_motion,
    psnr,
)
from vsynth.evaluate.stream.ratequality import bauds_that_fit
from vsynth.render.sensitivity import luma


def _talking(n=30, h=40, w=50, seed=0):
    """A video whose 'mouth' region changes by several grey levels every frame."""
    rng = np.random.default_rng(seed)
    y = np.full((n, h, w), 100.0, np.float32)
    for t in range(n):
        y[t, 20:30, 15:35] = 100 + 40 * np.sin(t * 1.3) + rng.normal(0, 3, (10, 20))
    return y


BOX = (15, 20, 35, 30)


def test_identical_videos_ratio_one_frozen_zero():
    y = _talking()
    m = mouth_motion(y, BOX)
    s = motion_summary([m], [m])
    assert s["mouth_motion_ratio"] == pytest.approx(1.0)
    assert s["mouth_frozen_frac"] == 0.0
    assert s["moving_transitions"] == len(y) - 1
    assert box_psnr(y, y, BOX) == float("inf")


def test_frozen_video_frozen_share_one():
    y = _talking()
    frozen = np.repeat(y[:1], len(y), axis=0)
    s = motion_summary([mouth_motion(frozen, BOX)], [mouth_motion(y, BOX)])
    assert s["mouth_frozen_frac"] == 1.0
    assert s["mouth_motion_ratio"] == 0.0


def test_half_frozen_and_damped():
    y = _talking()
    d = y.copy()
    d[1::2] = d[0::2][: len(d[1::2])]          # every other frame repeats the previous one
    s = motion_summary([mouth_motion(d, BOX)], [mouth_motion(y, BOX)])
    assert 0.4 < s["mouth_frozen_frac"] < 0.6
    damped = y[:1] + 0.5 * (y - y[:1])
    s2 = motion_summary([mouth_motion(damped, BOX)], [mouth_motion(y, BOX)])
    assert s2["mouth_motion_ratio"] == pytest.approx(0.5, rel=1e-4)
    assert s2["mouth_frozen_frac"] == 0.0


def test_tiny_changes_count_as_frozen():
    y = _talking()
    d = np.repeat(y[:1], len(y), axis=0)
    d[:, 20:30, 15:35] += (np.arange(len(y)) % 2)[:, None, None] * (FROZEN_BELOW / 2)
    s = motion_summary([mouth_motion(d, BOX)], [mouth_motion(y, BOX)])
    assert s["mouth_frozen_frac"] == 1.0


def test_still_source_has_no_moving_transitions():
    y = np.full((10, 8, 8), 50.0, np.float32)
    s = motion_summary([mouth_motion(y, (0, 0, 8, 8))], [mouth_motion(y, (0, 0, 8, 8))])
    assert s["moving_transitions"] == 0 and s["mouth_frozen_frac"] == 0.0


def test_boxes_and_psnr():
    pts = np.zeros((3, 68, 2))
    pts[..., 0] = 100
    pts[..., 1] = 50
    pts[:, 48:68, 0] = np.linspace(90, 110, 20)
    pts[:, 48:68, 1] = np.linspace(60, 70, 20)
    x0, y0, x1, y1 = mouth_box(pts, (288, 360))
    assert x0 < 90 and x1 > 110 and y0 < 60 and y1 > 70
    assert box_from_points(np.array([[-5.0, -5.0], [400.0, 400.0]]), (288, 360)) == \
        (0, 0, 360, 288)
    assert psnr(255.0 ** 2) == pytest.approx(0.0)
    a = np.zeros((2, 4, 4), np.float32)
    b = a + 1.0
    m = np.zeros((2, 4, 4), bool)
    m[:, :2] = True
    assert mask_psnr(a, b, m) == pytest.approx(20 * np.log10(255.0))


def test_luma_weights():
    bgr = np.zeros((1, 1, 3), np.uint8)
    bgr[..., 2] = 255                 # pure red
    assert luma(bgr)[0, 0] == pytest.approx(0.299 * 255, rel=1e-5)
    assert luma(np.full((2, 2, 3), 77, np.uint8)) == pytest.approx(77.0)


def test_interpolate_rate_and_summary():
    pts = [{"bps": 1000.0, "f": 0.9, "p": 20.0}, {"bps": 4000.0, "f": 0.3, "p": 28.0},
           {"bps": 16000.0, "f": 0.0, "p": 36.0}]
    r = interpolate_rate(pts, "f", 0.05, above=False)
    assert 4000 < r < 16000
    assert interpolate_rate(pts, "p", 28.0, above=True) == pytest.approx(4000.0)
    assert interpolate_rate(pts, "p", 40.0, above=True) is None
    assert interpolate_rate(pts, "p", 10.0, above=True) == 1000.0
    rows = [{"bits": 300, "frames": 75, "psnr_face_db": 30.0, "psnr_mouth_db": 28.0,
             "motion": [3.0, 0.1], "source_motion": [3.0, 3.0]}]
    p = pool(rows)
    assert p["bps"] == pytest.approx(100.0)
    assert p["mouth_frozen_frac"] == 0.5
    s = summarise_setting([dict(p, quality=51)], dict(p, bps=50.0), 27.0)
    assert s["floor_bps"] == 50.0 and s["floor_mode"] == "abr"


def test_bauds():
    assert bauds_that_fit(7000) == [9600, 19200, 38400, 57600, 115200]
    assert bauds_that_fit(900)[0] == 1200
