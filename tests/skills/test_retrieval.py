"""Bank retrieval: paraphrased instructions find their task, Parquet round trip, top-k, image descriptor."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from vlmimic_pipeline.skills.embedding import get_encoder
from vlmimic_pipeline.skills.retrieval import BANK_INDEX_SCHEMA, BankIndex, describe_image, top_k

TASK_PARAPHRASES = {
    "put the block on the plate": [
        "place the cube onto the dish", "set the red block on the plate", "move the cube over to the plate and let go",
        "transfer the brick to the saucer", "drop the cube on the dish"],
    "open the drawer": [
        "pull the drawer open", "slide out the drawer", "open the cabinet drawer",
        "pull out the drawer by its handle", "extend the sliding drawer"],
    "stack the blocks": [
        "put one block on top of the other", "pile the cubes up", "build a tower out of the cubes",
        "place a cube on top of another cube", "make a stack from the two bricks"],
    "open the door": [
        "swing the door open", "open the cabinet door", "pull the hinged door open",
        "rotate the door around its hinge", "unclose the door of the cupboard"],
    "press the button": [
        "push the button", "press down on the switch", "hit the push button", "push the red button down",
        "depress the key"],
    "pour the cup into the other cup": [
        "pour water from one cup into another", "tip the mug so it empties into the second mug",
        "empty the cup into the other cup", "transfer the liquid between the cups",
        "tilt the glass to pour into the other glass"],
}
TASK_ENTRIES = [{"key": task, "level": "high", "kind": "task", "text": task} for task in TASK_PARAPHRASES]
LOW_ENTRIES = [{"key": "grasp the drawer handle", "level": "low", "kind": "grasp", "text": "grasp the drawer handle"},
               {"key": "pull the drawer open", "level": "low", "kind": "pull", "text": "pull the drawer open"}]


@pytest.fixture(scope="module")
def minilm():
    return get_encoder("minilm")          # loaded once per process


def paraphrase_accuracy(encoder: str) -> tuple[float, list[str]]:
    index = BankIndex.build(TASK_ENTRIES, encoder)
    queries = [(query, task) for task, queries in TASK_PARAPHRASES.items() for query in queries]
    hits = index.search_many([q for q, _ in queries], k=1)
    misses = [f"{q!r} -> {h[0].key!r}" for (q, task), h in zip(queries, hits) if h[0].key != task]
    return 1 - len(misses) / len(queries), misses


def test_there_are_enough_paraphrases():
    assert sum(map(len, TASK_PARAPHRASES.values())) >= 20 and len(TASK_PARAPHRASES) >= 6


def test_minilm_retrieves_the_right_task_for_paraphrases(minilm):
    accuracy, misses = paraphrase_accuracy("minilm")
    assert accuracy >= 0.9, misses


def test_hashed_paraphrase_accuracy_is_reported():
    # Measured, not a target: trigrams miss synonyms (cube/block, dish/plate). Only better than chance.
    accuracy, misses = paraphrase_accuracy("hashed")
    print(f"hashed top-1 paraphrase accuracy: {accuracy:.2f}; misses: {misses}")
    assert accuracy > 1 / len(TASK_PARAPHRASES)


@pytest.mark.parametrize("encoder", ["minilm", "hashed"])
def test_index_round_trips_through_parquet(minilm, tmp_path, encoder):
    index = BankIndex.build(TASK_ENTRIES + LOW_ENTRIES, encoder)
    path = index.save(tmp_path / "bank" / "index.parquet")
    assert sorted(p.name for p in path.parent.iterdir()) == ["index.parquet"]      # no temp file left
    assert pq.read_schema(path).remove_metadata() == BANK_INDEX_SCHEMA
    loaded = BankIndex.load(path)
    assert (loaded.encoder, len(loaded), loaded.dimensions) == (encoder, len(index), index.dimensions)
    assert loaded.embeddings.dtype == np.float32
    np.testing.assert_array_equal(loaded.embeddings, index.embeddings)
    for column in ("key", "level", "kind", "text"):
        assert list(loaded.columns[column]) == list(index.columns[column])
    query = "slide out the drawer"
    assert loaded.search(query, k=3) == index.search(query, k=3)   # queries embed with the stored encoder


def test_loading_refuses_a_table_of_another_schema(tmp_path):
    path = tmp_path / "other.parquet"
    pq.write_table(pa.table({"key": ["a"], "text": ["b"]}), path)
    with pytest.raises(ValueError, match="not a bank index"):
        BankIndex.load(path)


def unit_index(vectors, levels=None) -> BankIndex:
    levels = levels or ["high"] * len(vectors)
    entries = [{"key": f"e{i}", "level": level, "kind": "task" if level == "high" else "grasp", "text": f"e{i}"}
               for i, level in enumerate(levels)]
    return BankIndex(entries, np.asarray(vectors, np.float32), "hashed")


ANGLES = np.deg2rad([80, 10, 45, 170, 30, 60])     # similarity to the query (1, 0) is cos(angle)
PLANE = np.stack([np.cos(ANGLES), np.sin(ANGLES)], axis=1)


@pytest.mark.parametrize("k, expected", [(1, ["e1"]), (3, ["e1", "e4", "e2"]),
                                         (6, ["e1", "e4", "e2", "e5", "e0", "e3"]),
                                         (50, ["e1", "e4", "e2", "e5", "e0", "e3"])])
def test_top_k_is_best_first(k, expected):
    hits = unit_index(PLANE).search(np.array([1.0, 0.0]), k=k)
    assert [h.key for h in hits] == expected
    np.testing.assert_allclose([h.score for h in hits], np.cos(ANGLES[[int(h.key[1:]) for h in hits]]), atol=1e-6)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("k", [1, 5, 37])
def test_top_k_matches_a_full_sort(seed, k):
    scores = np.random.default_rng(seed).normal(size=200).astype(np.float32)
    np.testing.assert_array_equal(top_k(scores, k), np.argsort(-scores, kind="stable")[:k])


def test_ties_keep_the_lower_row_first():
    assert list(top_k(np.array([0.5, 0.9, 0.9, 0.1, 0.9]), 2)) == [1, 2]


def test_level_filter_returns_only_that_level_with_its_own_rows():
    index = unit_index(PLANE, levels=["high", "low", "high", "low", "low", "high"])
    hits = index.search(np.array([1.0, 0.0]), k=2, level="high")
    assert [(h.key, h.row, h.level) for h in hits] == [("e2", 2, "high"), ("e5", 5, "high")]
    assert index.search(np.array([1.0, 0.0]), k=2, kind="nothing") == []


def test_a_query_of_the_wrong_width_is_refused():
    with pytest.raises(ValueError, match="dimensions"):
        unit_index(PLANE).search(np.ones(3))


def test_mixed_bank_routes_a_step_to_its_low_level_entry(minilm):
    index = BankIndex.build(TASK_ENTRIES + LOW_ENTRIES, "minilm")
    assert index.search("slide the drawer out", k=1, level="low")[0].key == "pull the drawer open"
    assert index.search("slide the drawer out", k=1, level="high")[0].key == "open the drawer"


def object_crop(colour, height=24, width=16, size=48, offset=6) -> tuple[np.ndarray, np.ndarray]:
    """A crop with one coloured rectangle (the object) on a grey-green background the mask leaves out."""
    rgb = np.full((size, size, 3), (90, 140, 90), np.uint8)
    mask = np.zeros((size, size), bool)
    mask[offset:offset + height, offset:offset + width] = True
    rgb[mask] = colour
    return rgb, mask


RED, CRIMSON, BLUE, NAVY, WHITE = (210, 35, 30), (190, 20, 70), (30, 60, 210), (20, 30, 120), (235, 235, 235)


@pytest.mark.parametrize("same, other", [((RED, CRIMSON), BLUE), ((BLUE, NAVY), RED), ((RED, CRIMSON), WHITE)])
def test_image_descriptor_separates_colours(same, other):
    a, b, c = (describe_image(*object_crop(colour)) for colour in (*same, other))
    assert a @ b > a @ c + 0.3


def test_image_descriptor_is_a_unit_vector_of_the_masked_pixels_only():
    red = describe_image(*object_crop(RED))
    rgb, mask = object_crop(RED)
    rgb[~mask] = (0, 0, 255)                       # background changes, object does not
    assert red.dtype == np.float32 and np.linalg.norm(red) == pytest.approx(1.0)
    np.testing.assert_allclose(describe_image(rgb, mask), red, atol=1e-6)


def test_image_descriptor_accepts_float_images():
    rgb, mask = object_crop(BLUE)
    np.testing.assert_allclose(describe_image(rgb.astype(np.float32) / 255, mask), describe_image(rgb, mask), atol=1e-6)


def test_image_descriptor_sees_size_and_aspect():
    upright = describe_image(*object_crop(RED, height=30, width=10))
    lying = describe_image(*object_crop(RED, height=10, width=30))
    assert upright @ lying < 0.99


def test_empty_mask_gives_a_zero_descriptor():
    rgb, mask = object_crop(RED)
    assert not describe_image(rgb, np.zeros_like(mask)).any()
