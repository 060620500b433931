"""Long-horizon tasks: five or more subtasks, both environments, the demonstrator succeeds, success is real."""

import numpy as np
import pytest

from vlmimic_pipeline.sim.demos import simulate_demo
from vlmimic_pipeline.sim.recorder import ground_truth_segments
from vlmimic_pipeline.sim.tasks import TASKS, build_scene, get_task
from vlmimic_pipeline.sim.world import World
from tests.shared_data import YCB

LONG = sorted(t for t, cls in TASKS.items() if cls.horizon == "long")


def test_there_are_long_horizon_tasks_of_five_or_more_subtasks():
    assert len(LONG) >= 1
    for task_id in LONG:
        assert len(get_task(task_id).subtasks) >= 5, task_id


@pytest.mark.parametrize("env", ["seen", "unseen"])
@pytest.mark.parametrize("task_id", LONG)
def test_demonstrator_succeeds_with_a_segment_pair_per_held_object(task_id, env):
    outcome = simulate_demo(task_id, env, 11)
    assert outcome.success, outcome.reason
    held = [f.attached for f in outcome.frames]
    grasps = sum(1 for before, now in zip([None] + held, held) if now is not None and before is None)
    assert grasps * 2 >= len(get_task(task_id).subtasks)


@pytest.mark.parametrize("task_id", LONG)
def test_unseen_scenes_take_distractors_from_an_object_pool(task_id):
    with World() as world:
        scene = build_scene(get_task(task_id), world, np.random.default_rng(2), "unseen", seed=2, object_pool=YCB)
        assert any(label.startswith("ycb") for label in world.instance_labels().values())
        assert all(label in scene.urdfs for label in scene.objects)


def test_tidy_fails_when_the_drawer_is_left_open():
    from vlmimic_pipeline.sim.demonstrator import FloatingGripper, run_demonstration

    task = get_task("tidy_blocks_into_drawer")
    rng = np.random.default_rng(5)
    with World() as world:
        scene = build_scene(task, world, rng, "seen", seed=5)
        waypoints = task.demonstration(scene, world, rng)
        before_closing = max(i for i, w in enumerate(waypoints) if w.name == "pregrasp drawer handle")
        for _ in run_demonstration(world, scene, waypoints[:before_closing], FloatingGripper(world)):
            pass
        assert not task.success(world, scene)
        assert "drawer is open" in task.failure_reason(world, scene)


def test_tidy_ground_truth_has_four_grasp_manipulation_pairs():
    outcome = simulate_demo("tidy_blocks_into_drawer", "seen", 3)
    task = get_task("tidy_blocks_into_drawer")
    rng = np.random.default_rng(3)
    with World() as world:
        waypoints = task.demonstration(build_scene(task, world, rng, "seen", seed=3), world, rng)
    segments = ground_truth_segments(outcome.frames, waypoints)
    assert [s["phase"] for s in segments] == ["grasp", "manipulation"] * 4
    slaves = [s["slave"] for s in segments if s["phase"] == "manipulation"]
    assert slaves[0] == slaves[3] == "drawer" and set(slaves[1:3]) == {"red_block", "green_block"}


def _set_tower(world, scene, order, offset_m=0.0):
    """Teleport the blocks into a tower on the plate, ``order`` lowest first, each shifted by ``offset_m`` in x."""
    plate = world.body_pose(scene.objects["plate"])
    top = plate[2] + scene.params["plate_height"] / 2
    for level, name in enumerate(order):
        size = scene.params["block_sizes"][name]
        world.set_body_pose(scene.objects[name], [plate[0] + level * offset_m, plate[1], top + size / 2, 0, 0, 0, 1])
        world.set_body_velocity(scene.objects[name])
        top += size


@pytest.mark.parametrize("env", ["seen", "unseen"])
@pytest.mark.parametrize("reverse", [False, True])
def test_tower_on_plate_counts_in_any_order_since_the_instruction_names_none(env, reverse):
    task = get_task("stack_tower_on_plate")
    assert not any(word in task.description for word in ("red", "green", "blue", "yellow", "order"))
    with World() as world:
        scene = build_scene(task, world, np.random.default_rng(4), env, seed=4)
        order = scene.params["order"][::-1] if reverse else scene.params["order"]
        _set_tower(world, scene, order)
        assert task.success(world, scene), task.failure_reason(world, scene)


def test_tower_on_plate_still_fails_when_a_level_is_off_the_one_below():
    task = get_task("stack_tower_on_plate")
    with World() as world:
        scene = build_scene(task, world, np.random.default_rng(4), "unseen", seed=4)
        _set_tower(world, scene, scene.params["order"][::-1], offset_m=0.03)
        assert not task.success(world, scene)
        assert "off the centre below it" in task.failure_reason(world, scene)


@pytest.mark.parametrize("seed", [1, 2])
@pytest.mark.parametrize("task_id", ["sort_blocks", "tidy_blocks_into_drawer"])
def test_the_demonstrator_moves_the_drawer_only_by_its_handle(task_id, seed):
    # on the way from the block it set in the open drawer to the handle, the gripper used to sweep
    # through the drawer's front panel and push the drawer 3-5 cm before grasping the handle
    from vlmimic_pipeline.sim.demonstrator import FloatingGripper, run_demonstration

    task = get_task(task_id)
    rng = np.random.default_rng(seed)
    with World() as world:
        scene = build_scene(task, world, rng, "seen", seed=seed)
        waypoints = task.demonstration(scene, world, rng)
        body, joint = scene.joints["drawer"]
        moved, last, held = 0.0, world.joint_position(body, joint), None
        for frame in run_demonstration(world, scene, waypoints, FloatingGripper(world)):
            position = world.joint_position(body, joint)
            if "drawer" not in (frame.attached, held):
                moved += abs(position - last)
            last, held = position, frame.attached
        assert task.success(world, scene)
    assert moved < 0.02


@pytest.mark.parametrize("swap", [False, True])
def test_sort_blocks_counts_either_block_put_away_first(swap):
    # "put the first block in the drawer ... the second block on the plate": first and second are the
    # order of handling, not blocks the instruction names, so either block may go into the drawer
    task = get_task("sort_blocks")
    with World() as world:
        scene = build_scene(task, world, np.random.default_rng(6), "unseen", seed=6)
        into_drawer, onto_plate = scene.params["drawer_blocks"][0], scene.params["plate_block"]
        if swap:
            into_drawer, onto_plate = onto_plate, into_drawer
        body, link = scene.parts["drawer"]
        drawer = world.link_pose(body, link)
        floor_z = drawer[2] + 0.172 + scene.params["block_sizes"][into_drawer] / 2 + 0.002
        world.set_body_pose(scene.objects[into_drawer], [drawer[0], drawer[1], floor_z, 0, 0, 0, 1])
        plate = world.body_pose(scene.objects["plate"])
        top = plate[2] + scene.params["plate_height"] / 2 + scene.params["block_sizes"][onto_plate] / 2 + 0.002
        world.set_body_pose(scene.objects[onto_plate], [plate[0], plate[1], top, 0, 0, 0, 1])
        world.step(60)
        assert task.success(world, scene), task.failure_reason(world, scene)
        # both blocks on the plate's side of the task is still a failure
        world.set_body_pose(scene.objects[into_drawer], [plate[0] + 0.4, plate[1], top, 0, 0, 0, 1])
        world.step(60)
        assert not task.success(world, scene)
        assert "not inside the drawer" in task.failure_reason(world, scene)
