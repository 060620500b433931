"""Evaluation seeds never repeat a demonstration's seed; episode tables keep their columns."""

import pytest

from vlmimic_pipeline.evaluation.episodes import evaluation_seeds
from vlmimic_pipeline.sim.demos import demo_seed


@pytest.mark.parametrize("task", ["put_block_on_plate", "open_drawer"])
@pytest.mark.parametrize("seed", [0, 1, 7])
def test_evaluation_seeds_differ_from_demonstration_seeds(task, seed):
    evaluation = set(evaluation_seeds(task, "seen", 200, seed))
    demos = {demo_seed(s, task, i) for s in range(10) for i in range(200)}
    assert len(evaluation) == 200 and not evaluation & demos


def test_evaluation_seeds_are_reproducible_and_depend_on_the_scenario():
    assert evaluation_seeds("open_drawer", "seen", 5) == evaluation_seeds("open_drawer", "seen", 5)
    assert evaluation_seeds("open_drawer", "seen", 5) != evaluation_seeds("put_block_on_plate", "seen", 5)


def _box(centre, extents, label="box"):
    import numpy as np

    from vlmimic_pipeline.perception.objects import ObjectProperties

    T = np.eye(4)
    T[:3, 3] = centre
    return ObjectProperties(label, T, np.asarray(extents, float), 100)


@pytest.mark.parametrize(("released_z", "xy", "landed_z"), [
    (0.35, (0.0, 0.0), 0.22),      # let go over the open drawer's rim (top at 0.2): it lands on the top
    (0.22, (0.0, 0.0), 0.22),      # set on the top: stays
    (0.15, (0.0, 0.0), 0.15),      # set inside, below the top: stays (the floor is not seen)
    (0.35, (0.3, 0.0), 0.35),      # let go beside it, over nothing seen: stays
], ids=["over the rim", "on the top", "inside", "beside"])
def test_a_released_object_drops_onto_the_highest_box_below_it(released_z, xy, landed_z):
    from vlmimic_pipeline.evaluation.episodes import dropped

    drawer = _box((0.0, 0.0, 0.15), (0.3, 0.3, 0.1), "drawer")
    block = _box((*xy, released_z), (0.04, 0.04, 0.04), "block")
    assert dropped(block, [drawer]).T_world_object[2, 3] == pytest.approx(landed_z)
    assert dropped(block, [drawer]).T_world_object[:2, 3] == pytest.approx(xy)
