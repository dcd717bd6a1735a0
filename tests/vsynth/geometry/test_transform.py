import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from vsynth.geometry import (
    apply_similarity,
    compose_similarity,
    fit_similarity,
    generalised_procrustes,
    invert_similarity,
)

rng = np.random.default_rng(0)
SHAPES = rng.normal(size=(12, 20, 2)) * 0.1 + rng.normal(size=(1, 20, 2))


def _sim(scale, angle, tx, ty):
    return np.array([scale * np.cos(angle), scale * np.sin(angle), tx, ty])


similarities = st.builds(_sim, st.floats(0.2, 5), st.floats(-3.1, 3.1), st.floats(-100, 100),
                         st.floats(-100, 100))


@given(similarities)
def test_fit_recovers_a_similarity(q):
    src = SHAPES[0]
    np.testing.assert_allclose(fit_similarity(src, apply_similarity(q, src)), q, atol=1e-8)


@given(similarities, similarities)
def test_compose_and_invert(q1, q2):
    p = SHAPES[1]
    np.testing.assert_allclose(apply_similarity(compose_similarity(q2, q1), p),
                               apply_similarity(q2, apply_similarity(q1, p)), atol=1e-6)
    np.testing.assert_allclose(apply_similarity(invert_similarity(q1),
                                                apply_similarity(q1, p)), p, atol=1e-6)


@settings(max_examples=25, deadline=None)
@given(st.lists(similarities, min_size=12, max_size=12))
def test_procrustes_is_invariant_to_similarities(qs):
    a0, m0 = generalised_procrustes(SHAPES)
    moved = np.stack([apply_similarity(q, s) for q, s in zip(qs, SHAPES, strict=True)])
    a1, m1 = generalised_procrustes(moved)
    # The result is defined up to one global similarity (the frame); remove it.
    g = fit_similarity(m1, m0)
    np.testing.assert_allclose(apply_similarity(g, a1), a0, atol=1e-6)
    assert np.isclose(np.sqrt((m0 ** 2).sum(1).mean()), 1.0)
    np.testing.assert_allclose(m0.mean(0), 0, atol=1e-9)
