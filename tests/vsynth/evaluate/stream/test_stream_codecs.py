"""Real video codecs on a tiny synthetic clip, and the stream coding round trip."""

from __future__ import annotations

import numpy as np
import pytest

from tools.harness.synthetic import smooth_trajectory
from vsynth.codec import StreamCoding
from vsynth.evaluate.stream.ratequality import Channel, code_track, lossy_playout, wire_bits
from vsynth.evaluate.stream.videocodec import SETTINGS, encode_clip, source_luma, stream_bytes

av = pytest.importorskip("av")


def _clip(n=12, h=48, w=64):
    yy, xx = np.mgrid[0:h, 0:w]
    fr = np.empty((n, h, w, 3), np.uint8)
    for t in range(n):
        v = 128 + 60 * np.sin(xx / 5.0 + t * 0.7) * np.cos(yy / 7.0)
        fr[t] = np.clip(v, 0, 255)[..., None].astype(np.uint8)
    return fr


@pytest.mark.parametrize("name", ["x264-veryfast", "svtav1-p10"])
def test_codec_psnr_increases_with_rate(name):
    fr = _clip()
    src = source_luma(fr)
    s = SETTINGS[name]
    out = []
    for q in (s.qualities[0], s.qualities[-1]):
        bits, y = encode_clip(fr, s, q)
        assert y.shape == src.shape
        out.append((bits, 10 * np.log10(255 ** 2 / np.mean((y - src) ** 2))))
    (b_lo, p_lo), (b_hi, p_hi) = out
    assert b_hi > b_lo and p_hi > p_lo


def test_sei_units_not_counted():
    sei = b"\x00\x00\x00\x01\x06" + b"x" * 50
    pic = b"\x00\x00\x00\x01\x65" + b"y" * 20
    assert stream_bytes([sei + pic], "h264") == len(pic)
    assert stream_bytes([b"abc"], "av1") == 3


def _coding():
    """A StreamCoding over a synthetic 'model' (no rendering needed)."""
    n = 12
    std = 3.0 * 0.8 ** np.arange(n)
    mix = np.linalg.qr(np.random.default_rng(1).normal(size=(n, n)))[0]
    F = mix * (1.0 / std)[:, None]
    build = {"bitrate": 600.0, "fps": 25.0, "keyframe_interval": 50}
    return StreamCoding._make("synthetic", np.zeros(n), F, np.full(n, 1.0), np.full(n, 0.3),
                              build), std


def test_stream_coding_round_trip_and_loss():
    c, std = _coding()
    x = smooth_trajectory(std, 120, rho=0.95, order=2, seed=3)
    np.testing.assert_allclose(c.inverse(c.forward(x)), x, atol=1e-4)
    assert c.table.model_id.startswith("synthetic:")
    dec, bits = code_track(c, x, bundle=4)
    assert dec.shape == x.shape and bits > 0
    assert wire_bits(c, x, bundle=1) > wire_bits(c, x, bundle=4) > bits
    shown, st = lossy_playout(c, x, Channel(), bundle=4)
    np.testing.assert_allclose(shown, dec, atol=1e-5)
    assert st["packets_dropped"] == 0
    shown2, st2 = lossy_playout(c, x, Channel(loss=0.3, seed=1), bundle=2)
    assert st2["packets_dropped"] > 0 and np.all(np.isfinite(shown2))


def test_channel_bursts_and_bit_errors():
    c, std = _coding()
    x = smooth_trajectory(std, 400, rho=0.95, order=2, seed=4)
    runs = []
    for burst in (1, 4):
        ch = Channel(loss=0.2, burst=burst, seed=2)
        lost = [ch.deliver(b"", _Sink()) == [] for _ in range(20000)]
        edges = np.flatnonzero(np.diff(np.r_[0, lost, 0]))
        runs.append((np.mean(lost), np.mean(edges[1::2] - edges[::2])))
    assert abs(runs[0][0] - 0.2) < 0.02 and abs(runs[1][0] - 0.2) < 0.03
    assert runs[0][1] < 1.5 and 3.0 < runs[1][1] < 5.0      # mean run length ~ burst
    shown, st = lossy_playout(c, x, Channel(ber=1e-3, seed=3), bundle=4)
    assert st["crc_errors"] > 0 and np.all(np.isfinite(shown))
    # most frames still decode (after a loss, from the recovered reference: not the
    # frames a lossless link would have decoded); the rest are concealed
    assert st["good"] > 0.5 * len(x)
    assert st["interpolated"] + st["held"] + st["decaying"] > 0


class _Sink:
    """A receiver stand-in that yields one event per datagram delivered."""

    def feed_datagram(self, data):
        return [data]


def test_extras_rebuild_same_table():
    c, _ = _coding()

    class _M:   # the two attributes from_model reads
        model_id = "synthetic"
        extras = c.to_extras()

    c2 = StreamCoding.from_model(_M())
    assert c2.table.hash == c.table.hash
    c3 = StreamCoding.from_model(_M(), bitrate=1200.0)
    assert c3.table.hash != c.table.hash


def test_calibrated_meets_the_rate():
    from vsynth.codec import measure_bits
    c, std = _coding()
    x = smooth_trajectory(std, 200, rho=0.95, order=2, seed=4)
    c2 = c.calibrated([x], 400.0, bundle=4)
    bps = measure_bits(c2.table, c2.forward(x), bundle=4) * 25.0
    assert 300.0 < bps <= 400.0
    assert c2.build["bitrate_requested"] == 400.0
    assert c2.with_build(bitrate=c2.build["bitrate"]).table.hash == c2.table.hash


def test_another_link_rate_follows_the_measured_rate_curve():
    """at_rate reads the rate-model target off the curve measured at calibration: a link
    asking for twice or half the calibrated rate gets about that, where scaling the
    Gaussian model's target would not."""
    from vsynth.codec import measure_bits
    c, std = _coding()
    train = [smooth_trajectory(std, 200, rho=0.95, order=2, seed=s) for s in (4, 5)]
    c2 = c.calibrated(train, 400.0, bundle=6)
    assert len(c2.build["rate_curve"]) >= 8
    x = smooth_trajectory(std, 400, rho=0.95, order=2, seed=9)      # unseen
    for want in (200.0, 800.0):
        r = c2.at_rate(want)
        bps = measure_bits(r.table, r.forward(x), bundle=6) * 25.0
        assert 0.75 * want < bps < 1.25 * want, (want, bps)
    # any other change drops the curve (it no longer describes the coding)
    assert "rate_curve" not in c2.with_build(offset=0.3).build
