"""Corrupt model files are refused with a ModelError that names the file."""

import io
import json
import pickle
import zipfile

import numpy as np
import pytest

from vsynth.errors import ModelError
from vsynth.model import build_face_model, load_model


@pytest.fixture(scope="module")
def small_model():
    rng = np.random.default_rng(0)
    base = np.array([[10, 10], [40, 10], [25, 25], [12, 40], [38, 40], [25, 45.0]])
    shapes = base + rng.normal(scale=1.0, size=(12, 6, 2)) + 5
    images = [rng.integers(0, 255, (60, 60, 3), dtype=np.uint8) for _ in shapes]
    return build_face_model(images, shapes, reference_pixels=None)   # tiny faces, own size


def test_round_trip(small_model, tmp_path):
    p = tmp_path / "m.npz"
    small_model.save(p)
    m = load_model(p)
    assert m.model_id == small_model.model_id
    params = small_model.mean_params()
    np.testing.assert_allclose(m.landmarks(params), small_model.landmarks(params))
    np.testing.assert_array_equal(m.render(params), small_model.render(params))


def test_float16_model_saved_again_in_float32_keeps_its_id(small_model, tmp_path):
    small_model.save(tmp_path / "h.npz", float16=True)
    half = load_model(tmp_path / "h.npz")
    half.save(tmp_path / "f.npz")  # float32 arrays holding float16 values
    again = load_model(tmp_path / "f.npz")
    assert again.model_id == half.model_id == small_model.model_id
    params = small_model.mean_params()
    np.testing.assert_array_equal(again.render(params), half.render(params))


def test_truncated(small_model, tmp_path):
    p = tmp_path / "m.npz"
    small_model.save(p)
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    with pytest.raises(ModelError, match="m.npz"):
        load_model(p)


def test_flipped_bytes(small_model, tmp_path):
    p = tmp_path / "m.npz"
    small_model.save(p)
    data = bytearray(p.read_bytes())
    for i in range(200, len(data) - 200, 997):
        data[i] ^= 0xFF
    p.write_bytes(bytes(data))
    with pytest.raises(ModelError, match="m.npz"):
        load_model(p)


def _rewrite(src, dst, edit):
    with np.load(src, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    edit(arrays)
    np.savez(dst, **arrays)


def test_wrong_version(small_model, tmp_path):
    p = tmp_path / "m.npz"
    small_model.save(p)

    def edit(a):
        h = json.loads(a["header"].tobytes())
        h["format_version"] = 99
        a["header"] = np.frombuffer(json.dumps(h).encode(), np.uint8)

    _rewrite(p, tmp_path / "v.npz", edit)
    with pytest.raises(ModelError, match="format_version 99"):
        load_model(tmp_path / "v.npz")


def test_altered_contents(small_model, tmp_path):
    p = tmp_path / "m.npz"
    small_model.save(p)
    _rewrite(p, tmp_path / "a.npz", lambda a: a.__setitem__("shape_mean", a["shape_mean"] + 1))
    with pytest.raises(ModelError, match="altered"):
        load_model(tmp_path / "a.npz")
    _rewrite(p, tmp_path / "s.npz", lambda a: a.__setitem__("app_mean", a["app_mean"][:-3]))
    with pytest.raises(ModelError, match="app_mean"):
        load_model(tmp_path / "s.npz")


def test_pickle_inside_is_refused(tmp_path):
    p = tmp_path / "evil.npz"
    buf = io.BytesIO()
    np.save(buf, np.array([{"x": 1}], dtype=object), allow_pickle=True)
    with zipfile.ZipFile(p, "w") as z:
        z.writestr("header.npy", buf.getvalue())
        z.writestr("payload.pkl", pickle.dumps({"a": 1}))
    with pytest.raises(ModelError, match="evil.npz"):
        load_model(p)


def test_not_a_model(tmp_path):
    (tmp_path / "x.npz").write_bytes(b"hello")
    with pytest.raises(ModelError, match="x.npz"):
        load_model(tmp_path / "x.npz")
    np.savez(tmp_path / "y.npz", a=np.zeros(3))
    with pytest.raises(ModelError, match="not a vsynth face model file"):
        load_model(tmp_path / "y.npz")
    with pytest.raises(ModelError, match="no such file"):
        load_model(tmp_path / "missing.npz")
