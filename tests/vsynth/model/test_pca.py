import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vsynth.model import fit_pca


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000), st.integers(5, 40), st.integers(3, 60))
def test_reconstruction_error_decreases_with_components(seed, n, d):
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n, d)) @ rng.normal(size=(d, d))
    pca = fit_pca(X, variance=None)
    errs = [np.sum((pca.truncated(k).reconstruct(pca.truncated(k).project(X)) - X) ** 2)
            for k in range(pca.n_components + 1)]
    assert all(b <= a * (1 + 1e-9) + 1e-9 for a, b in zip(errs, errs[1:], strict=False))
    assert errs[-1] <= 1e-8 * max(errs[0], 1)
    # Each component's residual drop is its eigenvalue times (n - 1).
    drops = -np.diff(errs)
    np.testing.assert_allclose(drops, pca.variances * (n - 1), rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("shape", [(10, 200), (200, 10)])
def test_variance_choice_and_orthonormality(shape):
    rng = np.random.default_rng(1)
    X = rng.normal(size=shape) * np.linspace(10, 0.1, shape[1])
    pca = fit_pca(X, variance=0.9)
    assert pca.variance_retained >= 0.9
    assert pca.truncated(pca.n_components - 1).variance_retained < 0.9
    np.testing.assert_allclose(pca.components @ pca.components.T, np.eye(pca.n_components),
                               atol=1e-8)
    assert fit_pca(X, n_components=3).n_components == 3


def test_the_blocked_fit_of_some_rows_matches_the_plain_fit():
    from vsynth.model.pca import fit_pca_rows

    rng = np.random.default_rng(3)
    X = (rng.normal(size=(300, 900)) * np.linspace(4, 0.1, 900)).astype(np.float32)
    rows = np.arange(0, 300, 3)
    a = fit_pca(X[rows], variance=0.9, dtype=np.float32)
    b = fit_pca_rows(X, rows, variance=0.9, dtype=np.float32, block=32)  # 4 blocks, uneven
    assert b.n_components == a.n_components
    np.testing.assert_allclose(b.mean, a.mean, atol=1e-6)
    np.testing.assert_allclose(b.variances, a.variances, rtol=1e-5)
    np.testing.assert_allclose(np.abs((a.components * b.components).sum(1)), 1, atol=1e-5)
    assert abs(b.total_variance - a.total_variance) < 1e-9 * a.total_variance
