"""The hierarchical bundle coder (codec version 3): fitted predictors, slow coordinates,
the mode flag, and the table fields that carry them."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tools.harness.synthetic import smooth_trajectory
from vsynth.codec import CodecTable, FrameDecoder, FrameEncoder, TableSettings
from vsynth.codec.coder import train_priors
from vsynth.codec.predict import (
    MAX_FIT_BUNDLE,
    bundle_order,
    default_interp,
    fit_anchor,
    fit_interp,
)
from vsynth.errors import CodecError

SLOW = 12


@pytest.fixture(scope="module")
def fitted(std) -> CodecTable:
    """A table with everything version 3 has: fitted anchor predictors and
    interpolators, slow coordinates, trained priors, keyframes every 20 frames."""
    train = [smooth_trajectory(std, 300, rho=0.9, order=2, seed=s) for s in (5, 6, 7)]
    t = CodecTable.build("hier", std, TableSettings(keyframe_interval=20, slow_from=SLOW),
                         anchor=fit_anchor(train), interp=fit_interp(train))
    return train_priors(t, train, bundle=6)


def _same_state(a, b) -> bool:
    return (len(a.hist) == len(b.hist) and all(np.array_equal(x, y)
                                               for x, y in zip(a.hist, b.hist, strict=True))
            and a.prev_q == b.prev_q and a.P == b.P and a.prev_nz == b.prev_nz
            and a.mode == b.mode and a.valid == b.valid)


def test_bundle_order_is_the_bisection():
    assert [f for f, *_ in bundle_order(6)] == [5, 2, 0, 1, 3, 4]
    assert [lev for *_, lev in bundle_order(6)] == [0, 1, 2, 2, 2, 2]
    for m in range(1, 9):
        assert sorted(f for f, *_ in bundle_order(m)) == list(range(m))


@pytest.mark.parametrize("bundle", range(1, 9))
def test_every_bundle_length_round_trips_bit_exact(fitted, track, bundle):
    enc, dec = FrameEncoder(fitted), FrameDecoder(fitted)
    keys = 0
    for i in range(0, 160, bundle):
        km, data, ref = enc.encode(track[i:i + bundle])
        keys += km & 1
        y = dec.decode(km, len(ref), data, first_index=i, back=enc.last_back)
        assert np.array_equal(y, ref)
        assert _same_state(enc._st, dec._st)    # references and contexts alike
    assert keys >= 160 // 20 - 1                # periodic keyframes were in the stream


def test_slow_coordinates_interpolated_unless_the_mode_flag_says(fitted, std):
    x = smooth_trajectory(std, 120, rho=0.9, order=2, seed=9)
    x[63:, SLOW:] += 4 * std[SLOW:]             # a tracker jump in the slow tail
    enc, dec = FrameEncoder(fitted), FrameDecoder(fitted)
    modes, keys = [], []
    for i in range(0, len(x), 6):
        km, data, ref = enc.encode(x[i:i + 6])
        assert np.array_equal(dec.decode(km, len(ref), data), ref)
        modes.append(enc._st.mode)
        keys.append(km)
    assert modes[60 // 6] == 1 and not keys[60 // 6]  # the jump's bundle codes them all
    assert modes.count(0) > modes.count(1)      # most bundles interpolate them


def test_a_cut_at_a_bundle_start_is_coded_as_a_keyframe(fitted, std):
    a = smooth_trajectory(std, 60, rho=0.9, order=2, seed=11)
    b = smooth_trajectory(std, 60, rho=0.9, order=2, seed=12) + 2 * std
    x = np.concatenate([a, b])                  # another clip from frame 60
    enc, dec = FrameEncoder(fitted), FrameDecoder(fitted)
    keys = []
    for i in range(0, len(x), 6):
        km, data, ref = enc.encode(x[i:i + 6])
        assert np.array_equal(dec.decode(km, len(ref), data), ref)
        keys.append(i if km else None)
    assert 60 in keys and 66 not in keys
    # the periodic keyframes count from it (every 20 frames, at bundle starts)
    assert [k for k in keys if k is not None] == [0, 24, 48, 60, 84, 108]


def test_recovery_after_a_lost_packet(fitted, track):
    enc, dec = FrameEncoder(fitted), FrameDecoder(fitted)
    km, data, ref = enc.encode(track[0:6])
    dec.decode(km, 6, data, first_index=0)
    enc.encode(track[6:12])                     # lost
    km, data, _ = enc.encode(track[12:18])
    with pytest.raises(CodecError, match="predicted from frame 11"):
        dec.decode(km, 6, data, first_index=12, back=enc.last_back)
    assert enc.recover_from(dec.last_index)
    km, data, ref = enc.encode(track[18:24])
    assert km == 0 and enc.last_back == 12
    assert np.array_equal(dec.decode(km, 6, data, first_index=18, back=enc.last_back), ref)
    assert _same_state(enc._st, dec._st)
    km, data, ref = enc.encode(track[24:30])     # and the stream goes on from there
    assert np.array_equal(dec.decode(km, 6, data, first_index=24), ref)


def test_keyframe_bits_only_on_the_first_frame(fitted, track):
    dec = FrameDecoder(fitted)
    km, data, ref = FrameEncoder(fitted).encode(track[:4])
    assert km == 1
    with pytest.raises(CodecError, match="first frame"):
        dec.decode(0b11, 4, data)


def test_hash_changes_with_the_new_fields(fitted):
    base = fitted.hash
    n = fitted.n_params
    anchor = fitted.anchor.copy()
    anchor[0, 0, 0] += 1
    interp = fitted.interp.copy()
    interp[6, 0, 1] += 0.25
    pl = fitted.prior_last.copy()
    pl[0, 0, 0] += 1
    pf = fitted.prior_flags.copy()
    pf[-1] += 1
    changes = {"anchor": anchor, "interp": interp, "prior_last": pl, "prior_flags": pf,
               "level_steps": np.array([0.7, 1.0, 1.6]), "slow_from": n,
               "mode_switch": 0.5}
    for k, v in changes.items():
        assert dataclasses.replace(fitted, **{k: v}).hash != base, k
    # fewer horizons fitted is another table, even where the matrices agree
    assert dataclasses.replace(fitted, anchor=fitted.anchor[:3]).hash != base


def test_defaults_are_the_momentum_and_straight_lines(std):
    t = CodecTable.build("m", std)
    assert t.anchor.shape == (0, 2 * std.size, std.size) and t.slow_from == std.size
    np.testing.assert_array_equal(t.interp, default_interp())
    assert t.interp.shape == (MAX_FIT_BUNDLE + 1, MAX_FIT_BUNDLE, MAX_FIT_BUNDLE + 2)


def test_table_round_trips_with_its_fitted_fields(fitted, tmp_path):
    fitted.save(tmp_path / "t.npz")
    t = CodecTable.load(tmp_path / "t.npz")
    assert t.hash == fitted.hash and t.anchor.dtype == np.float16
    np.testing.assert_array_equal(t.anchor, fitted.anchor)


def test_corrupt_table_refused_with_a_clear_error(fitted):
    header, arrays = fitted.to_entries()
    bad = dict(arrays, codec_anchor=arrays["codec_anchor"] * np.float16(1.5))
    with pytest.raises(CodecError, match="hash .* corrupt"):
        CodecTable.from_entries(header, bad)
    nan = arrays["codec_anchor"].copy()
    nan[1, 2, 3] = np.nan
    with pytest.raises(CodecError, match="anchor weights not finite"):
        CodecTable.from_entries({k: v for k, v in header.items() if k != "hash"},
                                dict(arrays, codec_anchor=nan))
    with pytest.raises(CodecError, match="interp has the wrong shape"):
        CodecTable.from_entries(header, dict(arrays, codec_interp=np.zeros((2, 2))))
    with pytest.raises(CodecError, match="missing entry 'codec_interp'"):
        CodecTable.from_entries(header, {k: v for k, v in arrays.items()
                                         if k != "codec_interp"})
    with pytest.raises(CodecError, match="slow_from"):
        CodecTable.from_entries({**header, "slow_from": 0}, arrays)
    with pytest.raises(CodecError, match="version"):
        CodecTable.from_entries({**header, "codec_version": 2}, arrays)
