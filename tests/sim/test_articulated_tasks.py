"""The articulated tasks: hinged lid, door, microwave, toilet seat, push button, and the drawer's unseen env."""

from pathlib import Path

import numpy as np
import pybullet as p
import pytest

from vlmimic_pipeline.sim.demonstrator import FloatingGripper, run_demonstration
from vlmimic_pipeline.sim.demos import simulate_demo
from vlmimic_pipeline.sim.objects import load_object_pool
from vlmimic_pipeline.sim.tasks import TASKS, build_scene, get_task, object_pose
from vlmimic_pipeline.sim.tasks._articulated import in_camera_view
from vlmimic_pipeline.sim.world import World
from tests.shared_data import YCB

TASK_IDS = ["open_box", "open_door", "open_microwave", "lift_toilet_seat", "press_button", "open_drawer"]
# The moving part (label of scene.joints) and the fixed body of each task.
ROLES = {"open_box": ("lid", "box"), "open_door": ("door", "frame"), "open_microwave": ("door", "microwave"),
         "lift_toilet_seat": ("seat", "toilet"), "press_button": ("button", "base"),
         "open_drawer": ("drawer", "cabinet")}
ENVS = ["seen", "unseen"]


@pytest.fixture(scope="module")
def pool_names():
    return {o.name.lower() for o in load_object_pool(YCB)}


def _build(task_id, env, seed, object_pool=None):
    world = World()
    scene = build_scene(get_task(task_id), world, np.random.default_rng(seed), env, seed=seed,
                        object_pool=object_pool)
    return world, scene


def _set_part(world, scene, label, value):
    body, joint = scene.joints[label]
    world.set_joint_position(body, joint, value)


@pytest.mark.parametrize("task_id", TASK_IDS)
def test_task_documents_itself(task_id):
    task = TASKS[task_id]
    assert task.id == task_id and task.horizon == "single" and task.description and task.subtasks
    assert task.environments == ("seen", "unseen")
    for section in ("Task Description:", "Randomizations (seen):", "Randomizations (unseen):",
                    "Success Conditions:"):
        assert section in task.__doc__


@pytest.mark.parametrize("env,pool", [("seen", None), ("unseen", None), ("unseen", "ycb")])
@pytest.mark.parametrize("task_id", TASK_IDS)
def test_scene_builds_unsolved_labelled_and_in_view(task_id, env, pool, pool_names):
    world, scene = _build(task_id, env, 5, YCB if pool else None)
    try:
        part, fixed = ROLES[task_id]
        assert {part, fixed} <= set(scene.objects) and part in scene.joints
        assert set(world.instance_labels().values()) == set(scene.objects)
        assert not get_task(task_id).success(world, scene)
        assert world.joint_fraction(*scene.joints[part]) == pytest.approx(0.0)
        distractors = set(scene.objects) - {part, fixed}
        if env == "seen":
            assert not distractors
        else:
            assert 1 <= len(distractors) <= 3
            if pool:
                assert distractors <= pool_names
            else:
                assert distractors <= {"block", "plate", "cube"}
        for label in scene.objects:
            assert in_camera_view(object_pose(world, scene, label)[:3]), label
        handle = scene.parts.get("handle", scene.parts[part])
        assert in_camera_view(world.link_pose(*handle)[:3])
    finally:
        world.close()


@pytest.mark.parametrize("env", ENVS)
@pytest.mark.parametrize("task_id", TASK_IDS)
def test_same_seed_same_scene(task_id, env):
    described = []
    for seed in (4, 4, 9):
        world, scene = _build(task_id, env, seed)
        described.append(scene.description()["build_log"])
        world.close()
    assert described[0] == described[1]
    assert described[0] != described[2]


def test_unseen_instances_differ_from_seen():
    scales, colours = set(), set()
    for seed in range(4):
        world, scene = _build("open_door", "unseen", seed)
        load = scene.build_log[0]
        scales.add(round(load["scale"], 3))
        colours.add(tuple(load["rgba"]))
        world.close()
    assert len(scales) == 4 and all(0.85 <= s <= 1.10 for s in scales) and len(colours) >= 2


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("env", ENVS)
@pytest.mark.parametrize("task_id", TASK_IDS)
def test_demonstrator_succeeds_within_the_pandas_reach(task_id, env, seed):
    outcome = simulate_demo(task_id, env, seed)
    assert outcome.success, outcome.reason
    held = np.array([f.tcp_pose[:3] for f in outcome.frames if f.attached is not None])
    assert len(held) > 5
    assert held[:, 0].min() >= 0.3 and held[:, 0].max() <= 0.8
    assert np.abs(held[:, 1]).max() < 0.35 and held[:, 2].max() < 0.5


@pytest.mark.parametrize("task_id", TASK_IDS)
def test_demos_vary_between_seeds_in_the_same_scene(task_id):
    world, scene = _build(task_id, "seen", 1)
    try:
        plans = [get_task(task_id).demonstration(scene, world, np.random.default_rng(s)) for s in (101, 102)]
    finally:
        world.close()
    grasps = [next(w.pose for w in plan if w.attach is not None) for plan in plans]
    assert np.linalg.norm(grasps[0][:3] - grasps[1][:3]) > 0.002
    assert abs(sum(w.duration for w in plans[0]) - sum(w.duration for w in plans[1])) > 0.01


@pytest.mark.parametrize("task_id", TASK_IDS)
def test_stopping_before_the_key_motion_does_not_succeed(task_id):
    task = get_task(task_id)
    world, scene = _build(task_id, "seen", 3)
    try:
        rng = np.random.default_rng(3)
        waypoints = task.demonstration(scene, world, rng)
        first_grasp = next(i for i, w in enumerate(waypoints) if w.attach is not None)
        frames = list(run_demonstration(world, scene, waypoints[:first_grasp + 1], FloatingGripper(world)))
        assert frames[-1].attached == ROLES[task_id][0]        # it did take hold of the part ...
        assert not task.success(world, scene)                  # ... but never moved it
        assert task.failure_reason(world, scene)
    finally:
        world.close()


# success thresholds on constructed states: (task, joint value just short, just enough)
THRESHOLDS = [
    ("open_box", np.radians(69.5), np.radians(70.5)),
    ("open_door", np.radians(39.5), np.radians(40.5)),
    ("open_microwave", np.radians(44.5), np.radians(45.5)),
    ("lift_toilet_seat", np.radians(79.5), np.radians(80.5)),
    ("press_button", 0.59 * 0.012, 0.61 * 0.012),
    ("open_drawer", 0.59 * 0.18, 0.61 * 0.18),
]


@pytest.mark.parametrize("task_id,short,enough", THRESHOLDS)
def test_success_threshold_on_constructed_states(task_id, short, enough):
    task = get_task(task_id)
    world, scene = _build(task_id, "seen", 0)
    try:
        part = ROLES[task_id][0]
        _set_part(world, scene, part, short)
        assert not task.success(world, scene)
        reason = task.failure_reason(world, scene)
        assert "below" in reason and any(ch.isdigit() for ch in reason)
        _set_part(world, scene, part, enough)
        assert task.success(world, scene)
    finally:
        world.close()


# Released parts under physics: (task, joint value, seconds, expected value after, tolerance)
RESTING = [
    ("open_box", np.radians(100), 1.0, 1.92, 0.02),           # past vertical: falls open onto its limit
    ("open_box", np.radians(30), 1.5, 0.0, 0.05),             # below vertical: the lid falls shut
    ("lift_toilet_seat", np.radians(93), 1.0, 1.70, 0.02),
    ("lift_toilet_seat", np.radians(40), 1.5, 0.0, 0.05),
    ("open_door", np.radians(50), 1.0, np.radians(50), 0.01),  # vertical hinge: stays where it is left
    ("press_button", 0.009, 1.0, 0.009, 0.0005),              # latches where it is pushed
    ("press_button", 0.0, 1.0, 0.0, 0.0005),                  # and does not sink by its own weight
]


@pytest.mark.parametrize("task_id,start,seconds,expected,tol", RESTING)
def test_released_part_settles_physically(task_id, start, seconds, expected, tol):
    world, scene = _build(task_id, "seen", 0)
    try:
        part = ROLES[task_id][0]
        _set_part(world, scene, part, start)
        world.step(int(seconds * 240))
        assert world.joint_position(*scene.joints[part]) == pytest.approx(expected, abs=tol)
    finally:
        world.close()


CLEARANCE_M = 0.01


@pytest.mark.parametrize("pool", [None, "ycb"])
@pytest.mark.parametrize("task_id", TASK_IDS)
def test_distractors_stay_clear_of_the_demonstration(task_id, pool):
    task = get_task(task_id)
    seed = 6
    world, scene = _build(task_id, "unseen", seed, YCB if pool else None)
    try:
        part, fixed = ROLES[task_id]
        distractors = {label: body for label, body in scene.objects.items() if label not in (part, fixed)}
        start = {label: world.body_pose(body) for label, body in distractors.items()}
        gripper = FloatingGripper(world)
        waypoints = task.demonstration(scene, world, np.random.default_rng(seed))
        for frame in run_demonstration(world, scene, waypoints, gripper):
            for label, body in distractors.items():
                near = p.getClosestPoints(gripper.body, body, CLEARANCE_M, physicsClientId=world.client)
                assert not near, f"frame {frame.index}: the gripper passes within {CLEARANCE_M} m of {label}"
        assert task.success(world, scene)
        for label, body in distractors.items():
            assert np.linalg.norm(world.body_pose(body)[:3] - start[label][:3]) < 0.01, label
    finally:
        world.close()



def _panda_reaches_opened_pose(task_id, env, seed) -> bool:
    """Has the part's end pose past vertical (the demonstrator's last held pose) a collision-free Panda IK
    solution? (A floating gripper reaches anywhere; the robot that must repeat the task does not.)"""
    from vlmimic_pipeline.execution.planner import JointSpacePlanner
    from vlmimic_pipeline.sim.panda import Panda

    world, scene = _build(task_id, env, seed)
    try:
        panda = Panda(world.client)
        panda.reset()
        planner = JointSpacePlanner(world.client, panda, sorted({world.table, *scene.objects.values()}))
        waypoints = get_task(task_id).demonstration(scene, world, np.random.default_rng(seed))
        opened = [w.pose for w in waypoints if w.attach][-1]
        return next(planner.ik_solutions(opened, panda.q(), attempts=20), None) is not None
    finally:
        world.close()


@pytest.mark.parametrize("env", ENVS)
@pytest.mark.parametrize("task_id", ["open_box", "lift_toilet_seat"])
def test_a_panda_reaches_the_demonstrated_opened_pose_in_half_the_scenes(task_id, env):
    # where they first stood, 0-2 scenes of 6 had one; the demonstrator's steeper pitches (more of the hand
    # beyond the tab at the end) still put some out of reach, where the robot's own grasps may differ
    reached = sum(_panda_reaches_opened_pose(task_id, env, seed) for seed in range(6))
    assert reached >= 3, f"{reached} of 6 scenes"
