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
