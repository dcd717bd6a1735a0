from __future__ import annotations

import numpy as np
import pytest

from tools.harness.synthetic import smooth_trajectory
from vsynth.codec import CodecTable, TableSettings, fit_table, measure_bits
from vsynth.errors import CodecError


def test_build_is_deterministic_and_hash_round_trips(std, tmp_path):
    a = CodecTable.build("m", std, TableSettings(bitrate=1300))
    b = CodecTable.build("m", std.copy(), TableSettings(bitrate=1300))
    assert a.hash == b.hash and a == b
    header, arrays = a.to_entries()
    assert all(isinstance(v, np.ndarray) and v.dtype != object for v in arrays.values())
    import json
    json.dumps(header)
    c = CodecTable.from_entries(json.loads(json.dumps(header)), arrays)
    assert c.hash == a.hash
    a.save(tmp_path / "t.npz")
    assert CodecTable.load(tmp_path / "t.npz").hash == a.hash


def test_hash_changes_with_anything_that_matters(std):
    base = CodecTable.build("m", std, TableSettings(bitrate=1300))
    assert CodecTable.build("m2", std, TableSettings(bitrate=1300)).hash != base.hash
    assert CodecTable.build("m", std, TableSettings(bitrate=1000)).hash != base.hash
    assert CodecTable.build("m", std * 1.5, TableSettings(bitrate=1300)).hash != base.hash
    w = np.ones_like(std)
    w[0] = 3.0
    assert CodecTable.build("m", std, TableSettings(bitrate=1300), weights=w).hash != base.hash


def test_tampered_entries_refused(std):
    header, arrays = CodecTable.build("m", std).to_entries()
    arrays["codec_steps"] = arrays["codec_steps"] * 1.01
    with pytest.raises(CodecError, match="hash"):
        CodecTable.from_entries(header, arrays)
    with pytest.raises(CodecError, match="version"):
        CodecTable.from_entries({**header, "codec_version": 99}, arrays)
    with pytest.raises(CodecError, match="missing"):
        CodecTable.from_entries(header, {k: v for k, v in arrays.items() if "clip" not in k})


def test_bad_inputs_refused(std):
    for bad in (np.array([]), -std, np.r_[std[:-1], np.nan], np.zeros(3)):
        with pytest.raises(CodecError):
            CodecTable.build("m", bad)
    with pytest.raises(CodecError):
        CodecTable.build("m", std, weights=np.ones(3))
    with pytest.raises(CodecError):
        CodecTable.build("", std)


def test_constant_parameter_accepted(std):
    t = CodecTable.build("m", np.r_[std, 0.0])
    assert np.all(t.steps > 0) and np.all(t.clip > 0)


def test_steps_follow_weights(std):
    w = np.ones_like(std)
    w[3] = 4.0
    t = CodecTable.build("m", std, weights=w)
    s = t.steps
    assert s[3] == pytest.approx(s[2] / 4, rel=1e-5)
    t0 = CodecTable.build("m", std, weights=np.r_[0.0, np.ones(std.size - 1)])
    assert t0.steps[0] == pytest.approx(16 * std[0], rel=1e-5)  # invisible: never coded


def test_lower_bitrate_gives_coarser_steps(std):
    steps = [CodecTable.build("m", std, TableSettings(bitrate=b)).steps for b in (2600, 1300, 650)]
    assert np.all(steps[0] < steps[1]) and np.all(steps[1] < steps[2])


def test_training_track_meets_the_target(std):
    train = smooth_trajectory(std, 300, rho=0.9, order=2, seed=3)
    t = fit_table("m", std, train, TableSettings(bitrate=1300))
    bits = measure_bits(t, train, bundle=4)
    assert bits <= 52.0
    assert t.info["bits_per_frame_train"] == pytest.approx(bits, abs=1e-3)
    # one grid step finer would exceed it
    assert bits > 52.0 * 0.8
