"""Loss and corruption: nothing corrupted is ever shown as good; nothing raises."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_host.link import loop_pair
from tools.harness.soak import run_soak
from tools.harness.synthetic import smooth_trajectory
from vsynth.codec import CodecTable, TableSettings

STD = 3.0 * 0.85 ** np.arange(25)
TABLE = CodecTable.build("soak-model", STD, TableSettings(bitrate=1300, keyframe_interval=25))
TRACK = smooth_trajectory(STD, 600, rho=0.9, order=2, seed=7)
KEY = bytes(range(32))


def _check(res, loss_expected=True, min_good=0.5):
    assert res["wrong_frames"] == 0, res
    assert res["receiver"]["internal_errors"] == 0, res
    if loss_expected:
        assert res["decoded"] < res["frames"]
    shown = res["playout"]
    assert shown["good"] + shown["interpolated"] > min_good * res["frames"]
    # every decoded frame shown once (a few at the very end may wait for a refill)
    assert res["decoded"] - 4 <= shown["good"] <= res["decoded"]
    assert shown["late"] == 0 and shown["dropped"] == 0


def test_lossless_loop_is_identical():
    a, b = loop_pair("loop://?stream=1")
    res = run_soak(TABLE, TRACK, a, b, bundle=4)
    assert res["identical"] and res["receiver"]["lost_frames"] == 0


@pytest.mark.parametrize("loss", [0.05, 0.10, 0.20])
@pytest.mark.parametrize("burst", [1.0, 4.0])
@pytest.mark.parametrize("key", [None, KEY], ids=["plain", "hmac"])
def test_packet_loss(loss, burst, key):
    a, b = loop_pair(f"loop://?loss={loss}&burst={burst}&seed={int(loss * 100 + burst)}")
    res = run_soak(TABLE, TRACK, a, b, bundle=2, key=key)
    _check(res, min_good=0.55 if loss < 0.2 else 0.4)
    assert res["receiver"]["lost_frames"] > 0


@pytest.mark.parametrize("ber", [1e-4, 1e-3])
@pytest.mark.parametrize("key", [None, KEY], ids=["crc", "crc+hmac"])
def test_serial_bit_errors(ber, key):
    a, b = loop_pair(f"loop://?stream=1&ber={ber}&seed=3")
    res = run_soak(TABLE, TRACK, a, b, bundle=1, key=key)
    _check(res, loss_expected=ber >= 1e-3, min_good=0.35 if ber >= 1e-3 else 0.9)
    d = b.deframer.stats
    if ber >= 1e-3:
        assert d["crc_errors"] + d["cobs_errors"] + d["short"] > 20


@pytest.mark.parametrize("url,bundle", [("loop://?stream=1&ber=1e-3&repeat=2", 1),
                                        ("loop://?loss=0.2&repeat=2", 2)])
def test_repeat_turns_heavy_loss_into_light_loss(url, bundle):
    a, b = loop_pair(url + "&seed=4")
    res = run_soak(TABLE, TRACK, a, b, bundle=bundle)
    _check(res, min_good=0.8)
    assert res["decoded"] > 0.85 * res["frames"]
