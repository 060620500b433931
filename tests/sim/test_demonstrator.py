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


# -- revolute and pressed parts (the articulated tasks) ---------------------------------------------

def _hinge_angle_of(frame_a, frame_b, pivot, axis):
    ra, rb = (f.tcp_pose[:3] - pivot for f in (frame_a, frame_b))
    ra, rb = ra - axis * (ra @ axis), rb - axis * (rb @ axis)
    return np.arctan2(axis @ np.cross(ra, rb), ra @ rb)


@pytest.mark.parametrize("task_id,part,local_axis", [("open_door", "door", [0, 0, -1]), ("open_box", "lid", [0, 1, 0])])
def test_revolute_part_turns_by_the_tcps_rotation_about_the_hinge(task_id, part, local_axis):
    from scipy.spatial.transform import Rotation

    from vlmimic_pipeline.geometry import invert, pose_to_matrix

    task, world, scene, gripper, waypoints, frames = _run(task_id, 4)
    try:
        body, joint = scene.joints[part]
        held = [f for f in frames if f.attached == part]
        assert len(held) > 10
        # The hinge in its closed pose: the part's link frame at q = 0 (the scene starts closed).
        world.set_joint_position(body, joint, 0.0)
        hinge = world.link_pose(body, part)
        pivot, axis = hinge[:3], Rotation.from_quat(hinge[3:7]).apply(local_axis)
        angle = _hinge_angle_of(held[0], held[-1], pivot, axis)
        assert np.degrees(angle) > 40
        # The handle stays where the fingers hold it: rigid in the TCP frame throughout the swing.
        handle_in_tcp = []
        for f in held:
            T = invert(pose_to_matrix(f.tcp_pose)) @ pose_to_matrix(f.object_poses[part])
            handle_in_tcp.append(T[:3, 3])
        assert np.ptp(np.array(handle_in_tcp), axis=0).max() < 1e-4
    finally:
        world.close()


def test_revolute_joint_stops_at_its_limit_and_carries_the_tcp_on_the_circle():
    from vlmimic_pipeline.sim.tasks import Waypoint
    from vlmimic_pipeline.sim.tasks._articulated import hinge_of, rotate_about

    task = get_task("open_door")
    with World() as world:
        scene = task.build(world, np.random.default_rng(0))
        plan = task.demonstration(scene, world, np.random.default_rng(0))
        grasp_index = next(i for i, w in enumerate(plan) if w.attach == "door")
        grasp = plan[grasp_index].pose
        pivot, axis = hinge_of(world, scene.objects["door"], "door", [0, 0, -1])
        too_far = rotate_about(grasp, pivot, axis, np.radians(150))      # the door's limit is 100 deg
        waypoints = plan[:grasp_index + 1] + [Waypoint(too_far, plan[grasp_index].opening, 2.0, attach="door")]
        frames = list(run_demonstration(world, scene, waypoints, FloatingGripper(world), settle_s=0.0))
        body, joint = scene.joints["door"]
        assert world.joint_position(body, joint) == pytest.approx(world.joint_limits(body, joint)[1])
        at_limit = rotate_about(grasp, pivot, axis, world.joint_limits(body, joint)[1])
        assert frames[-1].tcp_pose[:3] == pytest.approx(at_limit[:3], abs=1e-6)


def test_pressed_prismatic_part_moves_by_the_push_and_stays_down():
    task, world, scene, gripper, waypoints, frames = _run("press_button", 2)
    try:
        body, joint = scene.joints["button"]
        touch = next(w for w in waypoints if w.name == "touch")
        press = next(w for w in waypoints if w.name == "press")
        pushed = touch.pose[2] - press.pose[2]
        held = [f for f in frames if f.attached == "button"]
        assert held[-1].object_poses["button"][2] == pytest.approx(held[0].object_poses["button"][2] - pushed, abs=1e-4)
        assert frames[-1].attached is None and frames[-1].tcp_pose[2] > press.pose[2] + 0.05   # lifted off
        assert world.joint_position(body, joint) >= pushed - 1e-4                               # latched
    finally:
        world.close()


def test_a_grasp_on_the_hinge_line_is_refused():
    from vlmimic_pipeline.sim.tasks import Waypoint

    task = get_task("open_door")
    with World() as world:
        scene = task.build(world, np.random.default_rng(0))
        hinge = world.link_pose(scene.objects["door"], "door")
        on_hinge = np.array([*hinge[:3], 0, 0, 0, 1.0])
        waypoints = [Waypoint(on_hinge, 0.02, 0.0), Waypoint(on_hinge, 0.02, 0.3, attach="door")]
        with pytest.raises(ValueError, match="hinge line"):
            list(run_demonstration(world, scene, waypoints, FloatingGripper(world)))
