"""The registered text encoders: the offline MiniLM model and the hashed-trigram fallback."""

from __future__ import annotations

import os

import numpy as np
import pytest

from vlmimic_pipeline.skills.embedding import (
    DIMENSIONS, TEXT_ENCODERS, TextEncoder, cosine, embed_text, embed_texts, get_encoder)

TEXTS = ["put the block on the plate", "open the drawer", "press the button", ""]


@pytest.fixture(scope="module")
def minilm() -> TextEncoder:
    return get_encoder("minilm")          # loaded once per process; later calls reuse it


def test_both_encoders_are_registered():
    assert {"minilm", "hashed"} <= set(TEXT_ENCODERS)


def test_unknown_encoder_is_refused_with_the_known_names():
    with pytest.raises(ValueError, match="hashed"):
        get_encoder("word2vec")


@pytest.mark.parametrize("name, dimensions", [("minilm", 384), ("hashed", DIMENSIONS)])
def test_encoders_give_unit_float32_rows(minilm, name, dimensions):
    vectors = embed_texts(TEXTS, name)
    assert isinstance(get_encoder(name), TextEncoder)
    assert vectors.shape == (len(TEXTS), dimensions) and vectors.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(vectors, axis=1), 1.0, atol=1e-5)


@pytest.mark.parametrize("name", ["minilm", "hashed"])
def test_empty_batch_has_the_encoder_width(minilm, name):
    assert embed_texts([], name).shape == (0, get_encoder(name).dimensions)


def test_a_bare_string_is_not_taken_for_a_batch_of_characters():
    with pytest.raises(TypeError):
        embed_texts("open the drawer", "hashed")


def test_the_model_is_loaded_once_per_process(minilm):
    assert get_encoder("minilm") is minilm


def test_loading_switched_the_hub_offline(minilm):
    assert os.environ["HF_HUB_OFFLINE"] == "1" and os.environ["TRANSFORMERS_OFFLINE"] == "1"


@pytest.mark.parametrize("name", ["minilm", "hashed"])
def test_a_text_embeds_the_same_alone_and_in_a_batch(minilm, name):
    batch = embed_texts(TEXTS, name)
    alone = embed_texts([TEXTS[1]], name)[0]
    np.testing.assert_allclose(batch[1], alone, atol=1e-5)


def test_hashed_encoder_is_embed_text():
    np.testing.assert_allclose(embed_texts(TEXTS, "hashed"), np.stack([embed_text(t) for t in TEXTS]), atol=1e-7)


@pytest.mark.parametrize("query, related, unrelated", [
    ("put the block on the plate", "place the cube onto the dish", "open the drawer"),
    ("open the drawer", "slide out the drawer", "press the button"),
    ("press the button", "push the switch down", "pour the cup into the other cup"),
    ("stack the blocks", "build a tower out of the cubes", "open the door"),
])
def test_minilm_puts_paraphrases_nearer_than_other_tasks(minilm, query, related, unrelated):
    q, r, u = embed_texts([query, related, unrelated], minilm)
    assert cosine(q, r) > cosine(q, u) + 0.1


def test_minilm_understands_synonyms_that_share_no_trigram(minilm):
    # "cube"/"dish" share no trigram with "block"/"plate": only a learned model sees them as alike
    q, synonym, lookalike = embed_texts(["put the block on the plate", "put the cube on the dish",
                                         "pour the cup into the other cup"], minilm)
    assert cosine(q, synonym) > cosine(q, lookalike)
