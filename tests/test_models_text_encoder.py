"""The frozen MiniLM text encoder: offline load, 384-d unit vectors, cache, meaning, bad input."""
import numpy as np
import pytest

from lcb_ros.text_encoder import EMBEDDING_DIM, TextEncoder, TextEncoderConfig


@pytest.fixture(scope="module")
def encoder():
    return TextEncoder.load()


def test_shape_norm_and_cache(encoder):
    texts = ["push the red moon to the blue cube", "move the green star to the top left corner"]
    v = encoder.encode(texts)
    assert v.shape == (2, EMBEDDING_DIM) and v.dtype == np.float32
    assert np.allclose(np.linalg.norm(v, axis=1), 1.0, atol=1e-5)
    n = encoder.cache_len
    again = encoder.encode(texts[::-1] + texts)
    assert encoder.cache_len == n  # served from the cache
    assert np.array_equal(again[0], v[1]) and np.array_equal(again[2], v[0])
    # cache values equal a fresh uncached forward
    assert np.allclose(encoder.embed_uncached(texts[:1]).numpy()[0], v[0], atol=1e-6)


def test_similar_instructions_are_closer(encoder):
    a, b, c = encoder.encode(["push the red moon to the blue cube",
                              "slide the red moon towards the blue cube",
                              "what is the capital of France?"])
    assert a @ b > a @ c + 0.2


def test_bad_input_names_the_value(encoder):
    with pytest.raises(ValueError, match="''"):
        encoder.encode(["ok", ""])
    with pytest.raises(ValueError, match="the string .push the red moon"):
        encoder.encode("push the red moon")
    with pytest.raises(ValueError, match="2"):
        TextEncoderConfig(max_length=2)
    with pytest.raises(ValueError, match="/nonexistent"):
        TextEncoderConfig(model_dir="/nonexistent")


def test_small_cache_stays_bounded():
    enc = TextEncoder.load(TextEncoderConfig(cache_size=2))
    v = enc.encode(["a block", "the red moon", "the blue cube"])
    assert enc.cache_len <= 2 and v.shape == (3, EMBEDDING_DIM)
