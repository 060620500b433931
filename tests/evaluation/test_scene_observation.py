"""What the adapter sees of an evaluation scene with pixel perception: the objects, not the robot."""

from contextlib import contextmanager

import pytest

from vlmimic_pipeline.evaluation.episodes import (
    build_episode_world,
    observe_scene,
    observed_objects,
    out_of_sight,
    sightings,
)


@pytest.mark.parametrize("segmenter", ["pixels", "instances"])
def test_the_robots_own_body_is_no_object_of_the_scene(segmenter):
    world, _, _, camera = build_episode_world("put_block_on_plate", "seen", 7)
    with world:
        objects, under, _, _ = observed_objects(observe_scene(world, camera), world.instance_labels(), segmenter)
    # the Panda stands in view; its links would read as gray cylinders and panels to the pixels
    assert len(objects) == 2
    # the simulator's names under each perceived object (read here by the test, and by the episode
    # runner only for the planner's collision model)
    assert sorted(under.values()) == ["block", "plate"]


@contextmanager
def first_block_in_the_open_drawer(segmenter: str):
    """The tidy scene with its drawer pulled 15 cm out and the first block in it, seen once:
    (world, scene, cabinet body, first and second block, observed objects, under, within)."""
    import numpy as np

    from vlmimic_pipeline.geometry import pose_to_matrix

    world, scene, _, camera = build_episode_world("tidy_blocks_into_drawer", "seen", 7)
    with world:
        cabinet, _ = scene.parts["drawer"]
        world.set_joint_position(*scene.joints["drawer"], 0.15)
        first, second = scene.params["blocks"]
        T_drawer = pose_to_matrix(world.link_pose(cabinet, "drawer"))
        inside = T_drawer[:3, :3] @ np.array([-0.07, 0.0, 0.2]) + T_drawer[:3, 3]
        world.set_body_pose(scene.objects[first], [*inside, 0, 0, 0, 1])
        world.step(60)
        objects, under, within, _ = observed_objects(observe_scene(world, camera), world.instance_labels(), segmenter)
        yield world, scene, cabinet, first, second, objects, under, within


@pytest.mark.parametrize("segmenter", ["instances", "pixels"])
def test_what_moves_with_a_drawer_is_its_links_and_the_block_seen_in_it(segmenter):
    """Whether perception sees the block apart (its box inside the drawer's) or as part of the drawer
    (a colour segmenter takes a small block in a tray for a tab of it), it moves with the drawer."""
    from vlmimic_pipeline.evaluation.episodes import _moving_with

    with first_block_in_the_open_drawer(segmenter) as (world, scene, cabinet, first, second, objects, under, within):
        names = {instance: name for name, instance in under.items()}
        drawer, outer = names["drawer"], names["cabinet"]
        moving = _moving_with(world, scene, "drawer", objects[drawer], objects, under, exclude=(drawer, outer),
                              seen_in_slave=within[drawer])
        links = {world.link_index(cabinet, "drawer"), world.link_index(cabinet, "drawer_handle")}
    assert moving == {(cabinet, link) for link in links} | {(scene.objects[first], None)}
    assert (scene.objects[second], None) not in moving


@pytest.mark.parametrize("segmenter", ["instances", "pixels"])
def test_a_block_out_of_sight_in_the_drawer_still_moves_with_it(segmenter):
    """Seen in the open drawer (apart, or as a part of the drawer), the block is then out of sight (as
    under the second block put on it) when the drawer is pushed: it is where it was last seen, so it
    moves with the drawer and is no obstacle the fingers would sweep into."""
    from vlmimic_pipeline.evaluation.episodes import _moving_with

    with first_block_in_the_open_drawer(segmenter) as (world, scene, _, first, second, objects, under, within):
        where_last_seen = sightings(objects, under, within)
        # the next look does not see the block at all
        names = {instance: name for name, instance in under.items()}
        drawer, outer = names["drawer"], names["cabinet"]
        seen_now = {"cabinet", "drawer", second}
        now = {name: props for name, props in objects.items() if under[name] in seen_now}
        hidden, hidden_instances = out_of_sight(where_last_seen, seen_now)
        forgetting = _moving_with(world, scene, "drawer", objects[drawer], now, under, exclude=(drawer, outer))
        remembering = _moving_with(world, scene, "drawer", objects[drawer], {**hidden, **now},
                                   {**hidden_instances, **under}, exclude=(drawer, outer))
    assert list(hidden_instances.values()) == [first]
    assert (scene.objects[first], None) not in forgetting
    assert (scene.objects[first], None) in remembering
    assert (scene.objects[second], None) not in remembering


@pytest.mark.parametrize("remembered", [True, False])
@pytest.mark.parametrize("segmenter", ["instances", "pixels"])
def test_a_block_put_in_the_drawer_and_not_seen_again_moves_with_it(segmenter, remembered):
    """Seen on the table, then set in the drawer where no look sees it: it lies where the robot let go of
    it (`put_down`), so the push carries it; remembered where it was seen, it would stay an obstacle."""
    from dataclasses import replace

    import numpy as np

    from vlmimic_pipeline.evaluation.episodes import _moving_with, put_down
    from vlmimic_pipeline.geometry import pose_to_matrix

    world, scene, _, camera = build_episode_world("tidy_blocks_into_drawer", "seen", 7)
    with world:
        objects, under, within, _ = observed_objects(observe_scene(world, camera), world.instance_labels(), segmenter)
        where_last_seen = sightings(objects, under, within)
        first, second = scene.params["blocks"]
        cabinet, _ = scene.parts["drawer"]
        world.set_joint_position(*scene.joints["drawer"], 0.15)
        T_drawer = pose_to_matrix(world.link_pose(cabinet, "drawer"))
        inside = T_drawer[:3, :3] @ np.array([-0.07, 0.0, 0.2]) + T_drawer[:3, 3]
        world.set_body_pose(scene.objects[first], [*inside, 0, 0, 0, 1])
        world.step(60)
        if remembered:
            block = {instance: name for name, instance in under.items()}[first]
            released = np.eye(4)
            released[:3, 3] = inside
            put_down(where_last_seen, first, replace(objects[block], T_world_object=released))
        objects, under, _, _ = observed_objects(observe_scene(world, camera), world.instance_labels(), segmenter)
        names = {instance: name for name, instance in under.items()}
        drawer, outer = names["drawer"], names["cabinet"]
        # the next look does not see the block
        now = {name: props for name, props in objects.items() if under[name] in {"cabinet", "drawer", second}}
        hidden, hidden_instances = out_of_sight(where_last_seen, {"cabinet", "drawer", second})
        moving = _moving_with(world, scene, "drawer", objects[drawer], {**hidden, **now},
                              {**hidden_instances, **under}, exclude=(drawer, outer))
    assert ((scene.objects[first], None) in moving) == remembered
    assert (scene.objects[second], None) not in moving


@pytest.mark.parametrize("segmenter", ["instances", "pixels"])
def test_a_block_let_go_over_the_open_drawers_rim_and_not_seen_again_moves_with_it(segmenter):
    """The fingers open 4 cm over the rim of the drawer seen open; the block falls in, behind the front,
    where no look sees it: it lies on the drawer (`put_down` drops it), so the push carries it."""
    from dataclasses import replace

    import numpy as np

    from vlmimic_pipeline.evaluation.episodes import _half_height, _moving_with, put_down

    with first_block_in_the_open_drawer(segmenter) as (world, scene, _, first, second, objects, under, within):
        where_last_seen = sightings(objects, under, within)
        names = {instance: name for name, instance in under.items()}
        drawer, outer = names["drawer"], names["cabinet"]
        # over the middle of the drawer seen open (pixels see the block in it as a part of the drawer)
        released = objects[drawer].T_world_object.copy()
        released[2, 3] += _half_height(objects[drawer]) + 0.0225 + 0.04
        block = replace(objects[drawer], label="block", T_world_object=released, extents=np.full(3, 0.045))
        put_down(where_last_seen, first, block)
        hidden, hidden_instances = out_of_sight(where_last_seen, {"cabinet", "drawer", second})
        now = {name: props for name, props in objects.items() if under[name] in {"cabinet", "drawer", second}}
        moving = _moving_with(world, scene, "drawer", objects[drawer], {**hidden, **now},
                              {**hidden_instances, **under}, exclude=(drawer, outer))
    assert where_last_seen[first].T_world_object[2, 3] < released[2, 3] - 0.03
    assert (scene.objects[first], None) in moving
    assert (scene.objects[second], None) not in moving


def test_the_arm_returns_to_the_view_pose_from_a_start_the_planner_refuses():
    import numpy as np

    from vlmimic_pipeline.evaluation.episodes import _to_view_pose
    from vlmimic_pipeline.execution.controller import Controller
    from vlmimic_pipeline.execution.planner import JointSpacePlanner
    from vlmimic_pipeline.geometry import pose_to_matrix
    from vlmimic_pipeline.sim.tasks.base import frame_from_axes

    world, scene, panda, _ = build_episode_world("open_drawer", "seen", 3)
    with world:
        planner = JointSpacePlanner(world.client, panda, sorted({world.table, *scene.objects.values()}))
        q_view = panda.q()
        body, link = scene.parts["handle"]
        T_handle = pose_to_matrix(world.link_pose(body, link))
        into = pose_to_matrix(world.body_pose(body))[:3, 0]
        # the hand against the handle, as a released pull can leave it: within the planner's margin
        panda.set_q(panda.ik(frame_from_axes(into, [0, 0, -1], T_handle[:3, 3] + 0.035 * into), restarts=5))
        controller = Controller(world.client, panda)
        assert planner.why_invalid(panda.q())
        assert _to_view_pose(planner, controller, panda, q_view)
        assert np.max(np.abs(panda.q() - q_view)) < 0.05
