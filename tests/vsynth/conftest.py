"""Fixtures shared by the synthesis-side tests: a tiny synthetic face model and codebook."""

import pytest

from tests.vsynth.synth_fixtures import small_codebook, small_model


@pytest.fixture(scope="session")
def model():
    """A small face model built from random images (see synth_fixtures.small_model)."""
    return small_model()


@pytest.fixture(scope="session")
def codebook(model):
    """A codebook of synthetic sentences whose phones drive known parameter patterns."""
    return small_codebook(model)
