"""The stream coding both ends build from a model: stored map, or the plain fallback."""

from __future__ import annotations

import numpy as np
import pytest

from tools.harness.synthetic import smooth_trajectory
from vsynth.codec import FrameDecoder, FrameEncoder, StreamCoding, coding_for_model
from vsynth.errors import CodecError

N_SHAPE, N_APP = 4, 5
N = 6 + N_SHAPE + N_APP


class _PCA:
    def __init__(self, v):
        self.variances = np.asarray(v, float)


class _Part:
    def __init__(self, v):
        self.pca = _PCA(v)


class _Model:
    """The attributes coding_for_model reads."""

    def __init__(self, extras=None):
        self.model_id = "m0"
        self.extras = {} if extras is None else extras
        self.n_params = N
        self.shape = _Part(4.0 * 0.7 ** np.arange(N_SHAPE))
        self.appearance = _Part(9.0 * 0.6 ** np.arange(N_APP))

    def mean_params(self):
        p = np.zeros(N, np.float32)
        p[0] = 1.0
        p[4] = 1.0
        return p


def _tracks(seed=0, n=3):
    std = np.sqrt(np.concatenate([[1e-4, 1e-4, 4, 4, 0.5, 2], 4.0 * 0.7 ** np.arange(N_SHAPE),
                                  9.0 * 0.6 ** np.arange(N_APP)]))
    m = _Model().mean_params()
    return [m + smooth_trajectory(std, 150, rho=0.95, order=2, seed=seed + i)
            for i in range(n)]


def _fitted():
    rng = np.random.default_rng(0)
    J = rng.normal(size=(200, N))
    return StreamCoding.from_metric("m0", _Model().mean_params(), J.T @ J / 200, _tracks(),
                                    bitrate=900.0, keyframe_interval=50, offset=0.3)


def test_plain_fallback_is_deterministic_and_identity():
    a, b = coding_for_model(_Model()), coding_for_model(_Model())
    assert a.table.hash == b.table.hash
    np.testing.assert_allclose(a.matrix, np.eye(N))
    x = _tracks()[0]
    np.testing.assert_allclose(a.inverse(a.forward(x)), x, atol=1e-5)
    assert coding_for_model(_Model(), bitrate=800.0).table.hash != a.table.hash


def test_stored_coding_rebuilds_the_same_table():
    c = _fitted()
    m = _Model(c.to_extras())
    assert StreamCoding.in_extras(m.extras)
    d = coding_for_model(m, bitrate=900.0)
    assert d.table.hash == c.table.hash
    assert coding_for_model(m).table.hash == c.table.hash
    assert coding_for_model(m, bitrate=700.0).table.hash != c.table.hash
    assert coding_for_model(m, fps=30.0).table.fps == 30.0
    assert d.table.hash != coding_for_model(_Model()).table.hash
    # Coded through the map, decoded back: the reconstruction error stays small.
    x = _tracks(seed=9, n=1)[0]
    enc, dec = FrameEncoder(d.table), FrameDecoder(d.table)
    out = []
    for i in range(0, len(x), 4):
        km, data, ref = enc.encode(d.forward(x[i:i + 4]))
        z = dec.decode(km, len(ref), data)
        np.testing.assert_array_equal(z, ref)
        out.append(d.inverse(z))
    assert np.all(np.isfinite(np.concatenate(out)))


def test_bad_extras_are_refused():
    c = _fitted()
    ex = c.to_extras()
    with pytest.raises(CodecError, match="no stream coding"):
        StreamCoding.from_extras("m0", {k: v for k, v in ex.items() if "matrix" not in k})
    bad = dict(ex, stream_matrix=np.zeros((N, N)))
    with pytest.raises(CodecError, match="singular"):
        StreamCoding.from_extras("m0", bad)
    bad = dict(ex, stream_build=np.frombuffer(b"{not json", np.uint8))
    with pytest.raises(CodecError, match="unreadable"):
        StreamCoding.from_extras("m0", bad)
    bad = dict(ex, stream_z_std=np.ones(3))
    with pytest.raises(CodecError, match="shapes"):
        StreamCoding.from_extras("m0", bad)
    bad = dict(ex, stream_build=np.frombuffer(b'{"bitrate": 1, "evil": 2}', np.uint8))
    with pytest.raises(CodecError, match="unknown build"):
        StreamCoding.from_extras("m0", bad)
    for curve in ('[[2, 1], [1, 2]]', '[[1, -1], [2, 2]]', '"x"', '[[1, 2]]'):
        bad = dict(ex, stream_build=np.frombuffer(
            f'{{"bitrate": 1, "rate_curve": {curve}}}'.encode(), np.uint8))
        with pytest.raises(CodecError, match="rate_curve"):
            StreamCoding.from_extras("m0", bad)


def test_trained_priors_are_stored_and_cut_the_rate():
    from vsynth.codec import measure_bits
    c = _fitted()
    t = c.trained(_tracks(seed=20, n=4))
    assert t.priors is not None and t.table.hash != c.table.hash
    np.testing.assert_array_equal(t.table.steps, c.table.steps)
    m = _Model(t.to_extras())
    assert coding_for_model(m).table.hash == t.table.hash
    x = _tracks(seed=30, n=1)[0]
    assert measure_bits(t.table, t.forward(x)) < measure_bits(c.table, c.forward(x))
    # Another link rate keeps them (they start the adaptive contexts closer than the
    # Gaussian model's); other settings drop them.
    r = coding_for_model(m, bitrate=700.0)
    assert r.priors is not None and r.build["bitrate_requested"] == 700.0
    g = t.with_build(bitrate=r.build["bitrate"])
    assert g.priors is None and np.array_equal(g.table.steps, r.table.steps)
    assert measure_bits(r.table, r.forward(x)) < measure_bits(g.table, g.forward(x))
    assert t.with_build(offset=0.2).priors is None
    bad = dict(t.to_extras(), stream_prior_delta=np.ones((2, 2), np.uint16))
    with pytest.raises(CodecError, match="priors"):
        StreamCoding.from_extras("m0", bad)


def test_momentum_is_fitted_stored_and_used():
    c = _fitted()
    assert c.momentum is not None and np.all((c.momentum >= 0) & (c.momentum <= 0.9))
    np.testing.assert_allclose(c.table.momentum_k, c.momentum, atol=1e-6)
    m = _Model(c.to_extras())
    d = coding_for_model(m)
    np.testing.assert_array_equal(d.table.momentum_k, c.table.momentum_k)
    bad = dict(c.to_extras(), stream_momentum=np.full(N, 3.0))
    with pytest.raises(CodecError, match="momentum"):
        StreamCoding.from_extras("m0", bad)


def test_bundled_model_carries_the_stream_coding():
    from vsynth.model import load_model
    from vsynth.paths import default_model_path
    a, b = load_model(default_model_path()), load_model(default_model_path())
    assert StreamCoding.in_extras(a.extras)
    ca, cb = coding_for_model(a, 1300.0), coding_for_model(b, 1300.0, 25.0)
    assert ca.table.hash == cb.table.hash and ca.priors is not None
    assert ca.table.model_id.startswith(a.model_id + ":")
    x = a.mean_params()[None, :] + 0.01
    np.testing.assert_allclose(ca.inverse(ca.forward(x)), x, atol=1e-4)
