"""Object pools: URDF folders (the shared YCB models) measured and placed resting on the table."""

from pathlib import Path

import numpy as np
import pytest

from vlmimic_pipeline.sim.objects import load_object_pool, pick_pool_objects, pool_object_pose
from vlmimic_pipeline.sim.world import World
from tests.shared_data import YCB



@pytest.fixture(scope="module")
def ycb_pool():
    assert YCB.is_dir(), f"the shared YCB models are expected at {YCB}"
    return load_object_pool(YCB)


def test_pool_lists_every_model_with_plausible_size(ycb_pool):
    assert len(ycb_pool) == 8
    for obj in ycb_pool:
        assert all(0.02 < e < 0.3 for e in obj.extents), (obj.name, obj.extents)


@pytest.mark.parametrize("index", range(8))
def test_pool_object_rests_on_the_table_where_placed(ycb_pool, index):
    obj = ycb_pool[index]
    with World() as world:
        body = world.load_object(obj.name, obj.urdf, pool_object_pose(obj, (0.5, 0.1), 0.7))
        world.step(240)
        lo, hi = world.aabb(body)
        assert lo[2] == pytest.approx(0.0, abs=0.02)      # the collision AABB carries a margin
        assert np.linalg.norm((lo[:2] + hi[:2]) / 2 - [0.5, 0.1]) < 0.03


def test_empty_or_missing_pool_is_a_clear_error(tmp_path):
    with pytest.raises(ValueError, match="no URDF"):
        load_object_pool(tmp_path)
    with pytest.raises(FileNotFoundError, match="not a directory"):
        load_object_pool(tmp_path / "missing")


def test_pick_is_reproducible(ycb_pool):
    first = pick_pool_objects(ycb_pool, np.random.default_rng(3), 3)
    again = pick_pool_objects(ycb_pool, np.random.default_rng(3), 3)
    assert [o.name for o in first] == [o.name for o in again] and len({o.name for o in first}) == 3


def test_a_pick_passes_over_the_excluded_models_and_draws_the_rest_as_without(ycb_pool):
    plain = pick_pool_objects(ycb_pool, np.random.default_rng(3), 3)
    excluded = plain[1]
    picked = pick_pool_objects(ycb_pool, np.random.default_rng(3), 3, exclude_urdfs=[excluded.urdf])
    assert excluded.name not in {o.name for o in picked} and len(picked) == 3
    # the same order, with the excluded one left out and the next in the order taking its place
    assert [o.name for o in picked[:2]] == [plain[0].name, plain[2].name]
    untouched = pick_pool_objects(ycb_pool, np.random.default_rng(3), 3, exclude_urdfs=["/no/such.urdf"])
    assert [o.name for o in untouched] == [o.name for o in plain]


def test_models_whose_texture_is_missing_are_tinted_their_objects_colour(ycb_pool):
    by_name = {obj.name: obj for obj in ycb_pool}
    assert by_name["YcbBanana"].colour is None              # it keeps its texture
    assert by_name["YcbMustardBottle"].colour == "yellow"
    assert by_name["YcbTomatoSoupCan"].instruction_words == "red tomato soup can"
    assert by_name["YcbBanana"].instruction_words == "banana"


def test_a_pool_model_without_a_tint_entry_stays_untinted(tmp_path):
    source = YCB / "YcbGelatinBox"
    model = tmp_path / "OddBox"
    model.mkdir()
    for item in source.iterdir():
        (model / item.name).write_bytes(item.read_bytes())
    (obj,) = load_object_pool(tmp_path)
    assert obj.name == "OddBox" and obj.colour is None and obj.phrase == "odd box"
