"""Hashed-trigram text embeddings and cosine similarity."""

from __future__ import annotations

import numpy as np
import pytest

from vlmimic_pipeline.skills.embedding import DIMENSIONS, cosine, embed_text


@pytest.mark.parametrize("text", ["put the block on the plate", "open the drawer", "x"])
def test_identical_texts_have_cosine_one(text):
    assert cosine(embed_text(text), embed_text(text)) == pytest.approx(1.0)


@pytest.mark.parametrize("text", ["put the block on the plate", "a"])
def test_embeddings_are_unit_vectors_of_the_default_size(text):
    vector = embed_text(text)
    assert vector.shape == (DIMENSIONS,)
    assert np.linalg.norm(vector) == pytest.approx(1.0)


def test_embedding_size_is_configurable():
    assert embed_text("open the drawer", dimensions=64).shape == (64,)


def test_embeddings_ignore_case_and_surrounding_space():
    np.testing.assert_array_equal(embed_text("  Put the Block on the Plate "), embed_text("put the block on the plate"))


def test_embeddings_are_deterministic_values():
    # blake2b hashing, not Python's salted hash(): the same vector in every process
    vector = embed_text("open the drawer")
    assert np.count_nonzero(vector) > 5
    np.testing.assert_array_equal(vector, embed_text("open the drawer"))


@pytest.mark.parametrize("query, related, unrelated", [
    ("put the block on the plate", "place the block onto the plate", "open the drawer"),
    ("open the drawer", "pull the drawer open", "put the block on the plate"),
    ("put the red cube on the plate", "put the blue cube on the plate", "close the cabinet door"),
])
def test_related_texts_score_higher_than_unrelated(query, related, unrelated):
    q = embed_text(query)
    assert cosine(q, embed_text(related)) > cosine(q, embed_text(unrelated)) + 0.1


def test_different_texts_are_not_identical():
    assert cosine(embed_text("open the drawer"), embed_text("close the drawer")) < 0.99


@pytest.mark.parametrize("a, b, expected", [
    ([1, 0], [1, 0], 1.0),
    ([1, 0], [0, 2], 0.0),
    ([1, 1], [-2, -2], -1.0),
    ([3, 4], [3, 4], 1.0),
    ([0, 0], [1, 0], 0.0),           # a zero vector matches nothing, without dividing by zero
])
def test_cosine(a, b, expected):
    assert cosine(a, b) == pytest.approx(expected)


def test_blank_texts_embed_alike():
    # "" and "   " both pad to four spaces: two identical trigrams in one bucket
    vector = embed_text("")
    assert np.count_nonzero(vector) == 1
    assert np.linalg.norm(vector) == pytest.approx(1.0)
    assert cosine(vector, embed_text("   ")) == pytest.approx(1.0)
