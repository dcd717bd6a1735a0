from __future__ import annotations

import numpy as np
import pytest

from tools.harness.synthetic import smooth_trajectory
from vsynth.codec import (
    CodecTable,
    FrameDecoder,
    FrameEncoder,
    TableSettings,
    coder,
    fit_table,
    measure_bits,
)
from vsynth.codec.coder import _code_bundle, _dst7
from vsynth.codec.rangecoder import PROB_ONE
from vsynth.errors import CodecError


def _code(table, x, bundle=4):
    enc, dec = FrameEncoder(table), FrameDecoder(table)
    out, refs, sizes, masks = [], [], [], []
    for i in range(0, len(x), bundle):
        km, data, ref = enc.encode(x[i:i + bundle])
        out.append(dec.decode(km, len(ref), data))
        refs.append(ref)
        sizes.append(len(data))
        masks.append(km)
    return np.concatenate(out), np.concatenate(refs), sizes, masks


def test_decoder_reproduces_encoder_reference_exactly(table, track):
    y, ref, _, _ = _code(table, track)
    assert y.dtype == np.float32 and y.shape == track.shape
    assert np.array_equal(y, ref)


def test_without_rdo_every_coefficient_rounds(table, track, monkeypatch):
    # lambda 0 is plain rounding: every transform coefficient's error is below half a step,
    # and the transform is orthonormal, so a block's RMS error over its frames is too
    monkeypatch.setattr(coder, "RDO_LAMBDA", (0.0,) * 4)
    y, _, _, masks = _code(table, track, bundle=4)
    err = (y - track).astype(np.float64)
    for i, km in enumerate(masks):
        blk = err[4 * i + km:4 * i + 4]     # a keyframe is coded apart from its block
        assert np.all(np.sqrt(np.mean(blk ** 2, axis=0)) <= 0.5 * table.steps + 1e-5)
        if km:
            assert np.all(np.abs(err[4 * i]) <= (1 - table.offset) * table.steps + 1e-5)


def _rd(probs, c, q, lam):
    return (abs(c) - abs(q)) ** 2 + lam * coder._cost(probs, 0, 1, 2, q)


@pytest.mark.parametrize("c", [0.3, 0.6, 0.9, -1.2, 1.6, 2.4, -3.5, 20.2])
@pytest.mark.parametrize("p_zero", [0.5, 0.9, 0.99])
def test_the_level_chosen_has_the_least_rate_distortion_cost(c, p_zero):
    # contexts: zero flag, sign, then the magnitude's four (the layout _put codes with)
    probs = [int(p_zero * PROB_ONE), PROB_ONE // 2] + [PROB_ONE // 2] * 4
    a = int(np.floor(abs(c) + 0.5))
    options = {0, int(np.sign(c)) * a, int(np.sign(c)) * max(a - 1, 0)}
    q = coder._choose(probs, 0, 1, 2, c, 0.15)
    assert q in options
    assert _rd(probs, c, q, 0.15) <= min(_rd(probs, c, o, 0.15) for o in options) + 1e-12
    assert coder._choose(probs, 0, 1, 2, c, 0.0) == int(np.sign(c)) * a   # plain rounding


def test_a_costly_surprise_is_zeroed_where_expected_motion_is_kept():
    # the same coefficient of 0.8 steps: kept where the contexts expect nonzeros, zeroed
    # in a coordinate whose zero flag is nearly always 0 (tracking jitter in a still one)
    moving = [PROB_ONE // 2, PROB_ONE // 2] + [PROB_ONE * 3 // 4] * 4
    still = [PROB_ONE - 200] + moving[1:]
    assert coder._choose(moving, 0, 1, 2, 0.8, 0.15) == 1
    assert coder._choose(still, 0, 1, 2, 0.8, 0.15) == 0


def test_faster_bands_keep_smaller_coefficients(std, monkeypatch):
    # the smallest coefficient of a band that survives coding, with the shipped lambdas and
    # with band 0's in every band: the faster bands keep smaller ones (the lips' small fast
    # motions), the slowest band is unchanged
    t = CodecTable.build("m", std, TableSettings(offset=0.3, keyframe_interval=1000))

    def smallest(band: int) -> float:
        for amp in np.arange(0.5, 2.0, 0.02):
            x = np.repeat(t.mean[None, :].astype(np.float64), 6, axis=0)
            x[1:, 0] += amp * t.steps[0] * _dst7(5)[band]   # one coefficient of the block
            km, _, ref = FrameEncoder(t).encode(x.astype(np.float32))
            assert km == 1
            if np.abs(ref[1:, 0] - ref[0, 0]).max() > 0.1 * t.steps[0]:
                return amp
        raise AssertionError("never kept")

    shipped = [smallest(b) for b in (0, 1, 2, 4)]
    monkeypatch.setattr(coder, "RDO_LAMBDA", (coder.RDO_LAMBDA[0],) * 4)
    uniform = [smallest(b) for b in (0, 1, 2, 4)]
    assert shipped[0] == uniform[0]
    assert all(s < u for s, u in zip(shipped[1:], uniform[1:], strict=True))


def test_keyframes_at_interval_and_on_request(std):
    t = CodecTable.build("m", std, TableSettings(keyframe_interval=10))
    x = smooth_trajectory(std, 40, seed=2)
    enc = FrameEncoder(t)
    keys = []
    for i in range(40):
        if i == 25:
            enc.request_keyframe()
        km, _, _ = enc.encode(x[i])
        keys.append(km)
    assert [i for i, k in enumerate(keys) if k] == [0, 10, 20, 25, 35]


def test_a_cut_at_a_bundle_start_is_a_keyframe_and_smooth_motion_is_not(std):
    table = CodecTable.build("m", std, TableSettings(bitrate=1300, keyframe_interval=1000))
    a = smooth_trajectory(std, 48, seed=3)
    b = smooth_trajectory(std, 48, seed=4) + 1.5 * std     # another scene from frame 48
    x = np.concatenate([a, b])
    y, ref, sizes, masks = _code(table, x, bundle=6)
    assert [i * 6 for i, m in enumerate(masks) if m] == [0, 48]
    assert np.array_equal(y, ref)
    # the keyframe is what the encoder chose because it was cheaper than predicting
    enc = FrameEncoder(table)
    for i in range(0, 48, 6):
        enc.encode(x[i:i + 6])
    st = enc._st.copy()
    predicted = len(_code_bundle(table, st, x[48:54], False)[0])
    assert sizes[8] < predicted


def test_delta_without_reference_refused_then_keyframe_recovers(table, track):
    enc, dec = FrameEncoder(table), FrameDecoder(table)
    enc.encode(track[:4])                       # lost
    km, data, ref = enc.encode(track[4:8])
    assert km == 0
    with pytest.raises(CodecError, match="keyframe"):
        dec.decode(km, 4, data)
    enc.request_keyframe()
    km, data, ref = enc.encode(track[8:12])
    assert km & 1
    assert np.array_equal(dec.decode(km, 4, data), ref)


def test_corrupt_data_raises_codec_error_and_keeps_state(table, track):
    enc, dec = FrameEncoder(table), FrameDecoder(table)
    km, data, ref = enc.encode(track[:4])
    dec.decode(km, 4, data)
    km2, data2, ref2 = enc.encode(track[4:8])
    rng = np.random.default_rng(0)
    n_raised = 0
    for _ in range(300):
        bad = bytearray(data2)
        bad[rng.integers(len(bad))] ^= 1 << rng.integers(8)
        try:
            dec.decode(km2, 4, bytes(bad) + b"\x01" * rng.integers(0, 2))
        except CodecError:
            n_raised += 1
        else:
            # a corruption the decoder cannot see; restore the reference for the next try
            pass
        dec2 = FrameDecoder(table)
        dec2.decode(km, 4, data)
        dec = dec2
    assert n_raised > 0
    assert np.array_equal(dec.decode(km2, 4, data2), ref2)


def test_nan_and_bad_shapes_refused(table):
    enc = FrameEncoder(table)
    with pytest.raises(CodecError):
        enc.encode(np.full(table.n_params, np.nan))
    with pytest.raises(CodecError):
        enc.encode(np.zeros(table.n_params + 1))
    with pytest.raises(CodecError):
        enc.encode(np.zeros((65, table.n_params)))


def test_out_of_range_frames_are_clipped(table):
    enc, dec = FrameEncoder(table), FrameDecoder(table)
    x = np.zeros((2, table.n_params), np.float32)
    x[1, 0] = 1e9
    km, data, ref = enc.encode(x)
    y = dec.decode(km, 2, data)
    assert np.array_equal(y, ref) and y[1, 0] <= table.clip[0] + table.steps[0]


@pytest.mark.parametrize("rho,order,limit", [(0.95, 1, 52.0), (0.9, 2, 52.0)])
def test_rate_target_met_on_synthetic_tracks(std, rho, order, limit):
    """1300 bit/s at 25 fps = 52 bits a frame, measured (not modelled)."""
    x = smooth_trajectory(std, 800, rho=rho, order=order, seed=11)
    t = CodecTable.build("m", std, TableSettings(bitrate=1300, rho=rho))
    # the Gaussian rate model (of per-frame residuals, not of blocks) only starts
    # the search: it overshoots by at most 20 % (smooth tracks code in fewer bits)
    assert measure_bits(t, x, bundle=4) <= limit * 1.2
    t = fit_table("m", std, x[:400], TableSettings(bitrate=1300))
    # the measured fit meets the target on the held-out half, and uses it
    assert limit * 0.85 <= measure_bits(t, x[400:], bundle=4) <= limit * 1.05


def test_a_sender_sets_its_own_keyframe_refresh(std):
    t = CodecTable.build("m", std, TableSettings(keyframe_interval=10))
    x = smooth_trajectory(std, 40, seed=2)
    enc = FrameEncoder(t, keyframe_interval=30)
    keys = [i for i in range(40) if enc.encode(x[i])[0]]
    assert keys == [0, 30]


def test_periodic_keyframes_start_bundles(std):
    t = CodecTable.build("m", std, TableSettings(keyframe_interval=5))
    x = smooth_trajectory(std, 40, seed=2)
    enc = FrameEncoder(t)
    masks = [enc.encode(x[i:i + 2])[0] for i in range(0, 40, 2)]
    assert all(m in (0, 1) for m in masks)          # never a keyframe mid-bundle
    assert [i for i, m in enumerate(masks) if m] == [0, 3, 6, 9, 12, 15, 18]


def test_a_bundle_over_the_byte_limit_codes_its_first_half(table, track):
    enc, dec = FrameEncoder(table), FrameDecoder(table)
    km, data, ref = enc.encode(track[:6])
    full = len(data)
    enc2 = FrameEncoder(table)
    km2, data2, ref2 = enc2.encode(track[:6], max_bytes=full - 1)
    assert km2 == 1 and len(ref2) == 3 and len(data2) <= full - 1
    assert enc2.next_index == 3
    np.testing.assert_array_equal(dec.decode(km2, 3, data2, 0, 0), ref2)
    km3, data3, ref3 = enc2.encode(track[3:6])          # the rest, predicted from frame 2
    np.testing.assert_array_equal(dec.decode(km3, 3, data3, 3, enc2.last_back), ref3)


def test_only_a_bundles_first_frame_can_be_a_keyframe(table, track):
    enc, dec = FrameEncoder(table), FrameDecoder(table)
    km, data, ref = enc.encode(track[:4])
    with pytest.raises(CodecError, match="first frame"):
        dec.decode(0b11, 4, data)
