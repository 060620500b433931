import numpy as np
import pytest

from vlmimic_pipeline.sim.demonstrator import FloatingGripper, min_jerk, run_demonstration, sample_plan
from vlmimic_pipeline.sim.recorder import ground_truth_segments
from vlmimic_pipeline.sim.tasks import get_task
from vlmimic_pipeline.sim.world import World

TASK_IDS = ["put_block_on_plate", "open_drawer"]


def _run(task_id, seed, keep_waypoints=None):
    task = get_task(task_id)
    world = World()
    rng = np.random.default_rng(seed)
    scene = task.build(world, rng)
    gripper = FloatingGripper(world)
    waypoints = task.demonstration(scene, world, rng)[:keep_waypoints]
    frames = list(run_demonstration(world, scene, waypoints, gripper))
    return task, world, scene, gripper, waypoints, frames


@pytest.fixture(scope="module", params=[(t, s) for t in TASK_IDS for s in (3, 11)], ids=str)
def demo(request):
    task, world, scene, gripper, waypoints, frames = _run(*request.param)
    yield task, world, scene, gripper, waypoints, frames
    world.close()


def test_min_jerk_starts_and_ends_at_rest():
    assert [min_jerk(0.0), min_jerk(0.5), min_jerk(1.0)] == pytest.approx([0.0, 0.5, 1.0])
    assert min_jerk(0.01) < 0.001


def test_demonstration_ends_in_success(demo):
    task, world, scene, *_ = demo
    assert task.success(world, scene)


def test_demo_length_is_a_few_seconds(demo):
    frames = demo[-1]
    assert 65 <= len(frames) <= 125


def test_gripper_follows_the_plan(demo):
    _, _, _, gripper, waypoints, frames = demo
    pose, opening, _ = sample_plan(waypoints, frames[-1].time_s)
    assert gripper.tcp_pose()[:3] == pytest.approx(pose[:3], abs=1e-6)
    assert gripper.opening() == pytest.approx(opening, abs=1e-6)


def test_held_object_moves_with_the_gripper(demo):
    _, _, _, _, _, frames = demo
    held = [f for f in frames if f.attached is not None]
    label = held[0].attached
    gripper_path = np.linalg.norm(held[-1].tcp_pose[:3] - held[0].tcp_pose[:3])
    object_path = np.linalg.norm(held[-1].object_poses[label][:3] - held[0].object_poses[label][:3])
    assert gripper_path > 0.08
    assert object_path == pytest.approx(gripper_path, rel=0.15)


def test_ground_truth_segments_are_ordered_and_in_range(demo):
    _, _, _, _, waypoints, frames = demo
    segments = ground_truth_segments(frames, waypoints)
    assert [s["phase"] for s in segments] == ["grasp", "manipulation"]
    assert segments[0]["slave"] == "gripper" and segments[1]["slave"] == segments[0]["master"]
    bounds = [(s["start_frame"], s["end_frame"]) for s in segments]
    assert 0 <= bounds[0][0] < bounds[0][1] <= bounds[1][0] < bounds[1][1] < len(frames)


@pytest.mark.parametrize("task_id", TASK_IDS)
def test_stopping_before_the_release_does_not_succeed(task_id):
    task, world, scene, *_ = _run(task_id, 3, keep_waypoints=3)      # start, pregrasp, grasp: never closes
    try:
        assert not task.success(world, scene)
    finally:
        world.close()


def test_demos_vary_between_seeds():
    grasps = []
    for seed in (1, 2):
        _, world, scene, _, waypoints, _ = _run("open_drawer", seed)
        world.close()
        grasps.append(next(w.pose for w in waypoints if w.name == "grasp"))
    assert np.linalg.norm(grasps[0][:3] - grasps[1][:3]) > 0.002
