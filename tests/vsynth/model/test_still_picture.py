"""A still as one AV1 intra frame: it round-trips, and bad or oversized bytes are refused
before they are decoded."""

import numpy as np
import pytest

from vsynth.errors import ModelError
from vsynth.model import load_model
from vsynth.model.still import MAX_STILL_PIXELS, decode_still_image, encode_still, still_of
from vsynth.paths import default_model_path


@pytest.fixture(scope="module")
def image():
    return still_of(load_model(default_model_path())).image


def test_an_av1_still_round_trips_in_fewer_bytes_than_webp(image):
    av1 = encode_still(image, "av1", 34)
    back = decode_still_image(av1, fmt="av1")
    assert back.shape == image.shape and back.dtype == np.uint8
    err = np.abs(back.astype(int) - image).mean()
    webp = encode_still(image, "webp", 30)
    err_webp = np.abs(decode_still_image(webp).astype(int) - image).mean()
    assert err < 1.2 * err_webp and av1.size < webp.size


@pytest.mark.parametrize("bad", [b"", b"\x12\x00" + bytes(range(200)), "truncated",
                                 "png"])
def test_bytes_that_are_not_an_av1_picture_are_refused(image, bad):
    if bad == "truncated":
        data = encode_still(image, "av1", 34).tobytes()
        bad = data[: len(data) // 3]
    elif bad == "png":
        bad = encode_still(image, "png").tobytes()
    with pytest.raises(ModelError, match="sender|still"):
        decode_still_image(bad, "the sender's still", fmt="av1")


def test_an_av1_picture_larger_than_a_still_may_be_is_refused():
    big = np.full((1200, 2000, 3), 120, np.uint8)
    assert big.shape[0] * big.shape[1] > MAX_STILL_PIXELS
    data = encode_still(big, "av1", 63)
    with pytest.raises(ModelError, match="at most"):
        decode_still_image(data, fmt="av1")
