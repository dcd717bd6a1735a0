import numpy as np
import pytest

from tests.vsynth.synth_fixtures import sentence, small_model
from vsynth.codebook import Trajectory, add_sentences, frame_times, load_codebook
from vsynth.errors import CodebookError


def test_hermite_passes_through_samples():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(30, 4))
    tr = Trajectory(x, 25.0)
    np.testing.assert_allclose(tr(frame_times(30, 25.0)), x, atol=1e-9)
    mid = tr(frame_times(30, 25.0)[:-1] + 0.02)  # between samples: finite, bounded
    assert np.all(np.abs(mid) <= 2 * np.abs(x).max())


def test_units_contexts_and_stand_ins(codebook):
    cb = codebook
    assert cb.n_sentences == 10
    left, right = cb.contexts(2)
    sil = cb.phone_id("sil")
    first = np.flatnonzero(cb.unit_sentence == 0)
    assert left[first[0], 0] == sil and left[first[1], 0] == sil  # edge, then sil itself
    assert right[first[1], 0] == cb.phone_id("IH")
    # 'sp' counts as silence in contexts
    sp_unit = np.flatnonzero(cb.unit_phone == cb.phone_id("sp"))[0]
    assert left[sp_unit + 1, 0] == sil
    # absent phones borrow a present phone of their viseme class
    info = cb.info()
    assert "SH" in info["phones_absent"]
    assert cb.phone_set[cb.phone_map[cb.phone_id("M")]] in ("B", "P")
    for S in cb.similarity.values():
        assert np.all(np.isfinite(S)) and np.allclose(np.diag(S), 1)
        assert np.allclose(S, S.T) and S.min() >= 0 and S.max() <= 1


def test_similarity_reflects_the_data(codebook):
    # Phones with the same target pattern in every occurrence are identical to themselves
    # and distinct from others; B and P (different targets) are not maximally similar.
    S = codebook.similarity["separate"]
    i, j = codebook.phone_id("B"), codebook.phone_id("P")
    assert S[i, j] < 0.99


def test_eq4_map_is_least_squares(model, codebook):
    cb = codebook
    L = model.layout
    bs, ba = cb.params[:, L["shape"]], cb.params[:, L["appearance"]]
    A = cb.shape_to_appearance
    pred = bs @ A[:, :-1].T + A[:, -1]
    resid = ba - pred
    # residual orthogonal to the regressors
    np.testing.assert_allclose(bs.T @ resid, 0, atol=1e-2 * np.abs(bs.T @ ba).max())


def test_save_load_add(model, codebook, tmp_path):
    p = tmp_path / "cb.npz"
    codebook.save(p)
    cb = load_codebook(p, model.model_id)
    assert cb.names == codebook.names
    np.testing.assert_allclose(cb.similarity["shape"], codebook.similarity["shape"])
    params, phones = sentence(model, ["sil", "K", "AA", "T", "sil"], seed=99)
    bigger = add_sentences(cb, model, [("new", params, phones)])
    assert bigger.n_sentences == cb.n_sentences + 1
    assert "K" in {bigger.phone_set[u] for u in bigger.unit_phone}
    again = add_sentences(bigger, model, [("new", params, phones)])  # replaces, not duplicates
    assert again.n_sentences == bigger.n_sentences


def test_bad_codebooks(model, codebook, tmp_path):
    p = tmp_path / "cb.npz"
    codebook.save(p)
    with pytest.raises(CodebookError, match="not for model"):
        load_codebook(p, "0123456789abcdef")
    data = p.read_bytes()
    (tmp_path / "t.npz").write_bytes(data[: len(data) // 3])
    with pytest.raises(CodebookError, match="t.npz"):
        load_codebook(tmp_path / "t.npz")
    other = small_model(seed=5)
    with pytest.raises(CodebookError, match="model"):
        add_sentences(codebook, other, [])
    params, phones = sentence(model, ["sil", "B", "sil"])
    with pytest.raises(CodebookError, match="outside"):
        add_sentences(codebook, model, [("x", params[:3], phones)])
    with pytest.raises(CodebookError, match="unknown phone"):
        add_sentences(codebook, model, [("x", params, [("XX", 0, 0.1)])])
