"""What the adapter sees of an evaluation scene with pixel perception: the objects, not the robot."""

import pytest

from vlmimic_pipeline.evaluation.episodes import (
    build_episode_world,
    observe_scene,
    observed_objects,
)


@pytest.mark.parametrize("segmenter", ["pixels", "instances"])
def test_the_robots_own_body_is_no_object_of_the_scene(segmenter):
    world, _, _, camera = build_episode_world("put_block_on_plate", "seen", 7)
    with world:
        objects, under = observed_objects(observe_scene(world, camera), world.instance_labels(), segmenter)
    # the Panda stands in view; its links would read as gray cylinders and panels to the pixels
    assert len(objects) == 2
    # the simulator's names under each perceived object (read here by the test, and by the episode
    # runner only for the planner's collision model)
    assert sorted(under.values()) == ["block", "plate"]
