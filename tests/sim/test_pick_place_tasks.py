"""The free-space, pick-and-place and pouring tasks: scenes, success checks and the scripted demonstrator."""

import re
from pathlib import Path

import numpy as np
import pytest

from vlmimic_pipeline.sim.demonstrator import FloatingGripper, run_demonstration
from vlmimic_pipeline.sim.tasks import TASKS, build_scene, get_task, replay_scene
from vlmimic_pipeline.sim.tasks import _tabletop as tt
from vlmimic_pipeline.sim.world import World
from tests.shared_data import YCB

FAST = ["reach_target", "pick_up_cup", "put_block_on_plate", "stack_blocks", "take_lid_off_saucepan",
        "knife_on_board", "put_toy_in_drawer"]
ALL = FAST + ["pour_cup_to_cup"]
ROLES = {"reach_target": {"target"}, "pick_up_cup": {"cup"}, "put_block_on_plate": {"block", "plate"},
         "stack_blocks": {"block", "target_block"}, "take_lid_off_saucepan": {"lid", "saucepan"},
         "knife_on_board": {"knife", "cutting_board"}, "put_toy_in_drawer": {"toy", "cabinet", "drawer"},
         "pour_cup_to_cup": {"cup", "target_cup", "particles"}}
# Where the plan is cut before its key motion (a waypoint name): the task must not be solved.
CUT_BEFORE = {"reach_target": "touch", "pick_up_cup": "lift", "put_block_on_plate": "lower",
              "stack_blocks": "lower", "take_lid_off_saucepan": "lift", "knife_on_board": "carry",
              "put_toy_in_drawer": "lower", "pour_cup_to_cup": "lift"}


def _demo(task_id, env, seed, object_pool=None, cut_before=None):
    task = get_task(task_id)
    world = World()
    rng = np.random.default_rng(seed)
    scene = build_scene(task, world, rng, env, seed=seed, object_pool=object_pool)
    gripper = FloatingGripper(world)
    waypoints = task.demonstration(scene, world, rng)
    if cut_before is not None:
        waypoints = waypoints[:[w.name for w in waypoints].index(cut_before)]
    for _ in run_demonstration(world, scene, waypoints, gripper):
        pass
    return task, world, scene


@pytest.mark.parametrize("task_id", ALL)
def test_task_documents_itself(task_id):
    task = TASKS[task_id]
    assert task.id == task_id and task.horizon == "single" and task.description and task.subtasks
    assert task.environments == ("seen", "unseen")
    for section in ("Task Description:", "Randomizations (seen):", "Randomizations (unseen):", "Success Conditions:"):
        assert section in task.__doc__


@pytest.mark.parametrize("env", ["seen", "unseen"])
@pytest.mark.parametrize("task_id", ALL)
def test_scene_builds_unsolved_in_reach_and_labelled(task_id, env):
    task = get_task(task_id)
    with World() as world:
        scene = build_scene(task, world, np.random.default_rng(5), env, seed=5)
        labels = set(world.instance_labels().values())
        assert ROLES[task_id] <= labels
        distractors = set(scene.params["distractors"])
        assert (len(distractors) >= 1) == (env == "unseen") and distractors <= labels
        assert not task.success(world, scene)
        for label, body in scene.objects.items():
            if label in ROLES[task_id] or label.startswith("particle_"):
                x, y, z = world.body_pose(body)[:3]
                assert 0.3 <= x <= 0.82 and abs(y) <= 0.35 and z < 0.5, (label, x, y)


@pytest.mark.parametrize("task_id", ["put_block_on_plate", "pick_up_cup", "stack_blocks", "reach_target"])
def test_unseen_with_the_ycb_pool(task_id):
    assert YCB.is_dir(), f"the shared YCB models are expected at {YCB}"
    task = get_task(task_id)
    with World() as world:
        scene = build_scene(task, world, np.random.default_rng(2), "unseen", seed=2, object_pool=YCB)
        distractors = scene.params["distractors"]
        assert distractors and all(d.startswith("ycb") for d in distractors)
        manipulated = {"reach_target": None, "pick_up_cup": "cup"}.get(task_id, "block")
        if manipulated is not None:           # the manipulated object itself came from the pool ...
            assert "/ycb/" in scene.urdfs[manipulated]
            # ... and the instruction calls it by its colour and name ("YcbGelatinBox" -> "the red gelatin
            # box": its texture is missing, so it is tinted the real box's colour)
            model = Path(scene.urdfs[manipulated]).parent.name
            words = " ".join(w.lower() for w in re.findall(r"[A-Z][a-z]+", model)[1:])
            colour = _painted(world, scene.objects[manipulated])
            assert f"the {colour} {words}" in task.instruction(scene), (model, task.instruction(scene))


# (stack_blocks' seed 4919745402 drew the gelatin box both as the block and as its one distractor)
@pytest.mark.parametrize("task_id, seed", [("stack_blocks", 4919745402), ("put_block_on_plate", 7065812325),
                                           ("pick_up_cup", 7834087243)])
def test_no_distractor_copies_the_pool_model_the_instruction_names(task_id, seed):
    task = get_task(task_id)
    with World() as world:
        scene = build_scene(task, world, np.random.default_rng(seed), "unseen", seed=seed, object_pool=YCB)
        manipulated = "cup" if task_id == "pick_up_cup" else "block"
        distractors = scene.params["distractors"]
        assert distractors and "/ycb/" in scene.urdfs[manipulated]
        assert scene.urdfs[manipulated] not in {scene.urdfs[d] for d in distractors}


# the colour words of each instruction, and the objects they name
COLOURED = {"put_block_on_plate": ("block",), "stack_blocks": ("block", "target_block"),
            "reach_target": ("target",), "pour_cup_to_cup": ("cup", "target_cup")}


def _painted(world, body) -> str:
    """The PALETTE colour nearest to what the simulator shows of a body's base link."""
    import pybullet as p

    rgba = np.asarray(p.getVisualShapeData(body, physicsClientId=world.client)[0][7])
    return min(tt.PALETTE, key=lambda name: float(np.linalg.norm(np.asarray(tt.PALETTE[name]) - rgba)))


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize("task_id", sorted(COLOURED))
def test_an_unseen_instruction_names_the_colours_its_objects_were_painted(task_id, seed):
    task = get_task(task_id)
    with World() as world:
        scene = build_scene(task, world, np.random.default_rng(seed), "unseen", seed=seed)
        painted = [_painted(world, scene.objects[label]) for label in COLOURED[task_id]]
        words = [w for w in re.findall(r"[a-z]+", task.instruction(scene)) if w in tt.PALETTE]
    assert words == painted


@pytest.mark.parametrize("task_id", ALL)
def test_a_seen_instruction_is_the_tasks_description(task_id):
    task = get_task(task_id)
    with World() as world:
        scene = build_scene(task, world, np.random.default_rng(0), "seen", seed=0)
    assert task.instruction(scene) == task.description


@pytest.mark.parametrize("env", ["seen", "unseen"])
@pytest.mark.parametrize("task_id", FAST)
def test_same_seed_same_scene_and_replay(task_id, env):
    descriptions, poses = [], []
    for _ in range(2):
        with World() as world:
            scene = build_scene(get_task(task_id), world, np.random.default_rng(9), env, seed=9)
            descriptions.append(scene.description())
            poses.append(np.concatenate([world.body_pose(b) for b in scene.objects.values()]))
    assert poses[0] == pytest.approx(poses[1])
    with World() as world:
        replayed = replay_scene(world, descriptions[0])
        again = np.concatenate([world.body_pose(b) for b in replayed.objects.values()])
    assert again == pytest.approx(poses[0], abs=1e-6)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("env", ["seen", "unseen"])
@pytest.mark.parametrize("task_id", FAST)
def test_demonstrator_succeeds(task_id, env, seed):
    task, world, scene = _demo(task_id, env, seed)
    try:
        assert task.success(world, scene), task.failure_reason(world, scene)
    finally:
        world.close()


@pytest.mark.parametrize("env", ["seen", "unseen"])
def test_pouring_demonstration_fills_the_target_cup(env):
    # One seed per environment: a pouring demo runs ~4000 physics steps with 20 beads (seconds each).
    task, world, scene = _demo("pour_cup_to_cup", env, 0)
    try:
        assert task.success(world, scene), task.failure_reason(world, scene)
    finally:
        world.close()


@pytest.mark.parametrize("task_id", ALL)
def test_a_plan_cut_before_its_key_motion_fails(task_id):
    task, world, scene = _demo(task_id, "seen", 1, cut_before=CUT_BEFORE[task_id])
    try:
        assert not task.success(world, scene)
        assert task.failure_reason(world, scene) != "the success condition was not met"
    finally:
        world.close()


def _scene(task_id, seed=0):
    task = get_task(task_id)
    world = World()
    scene = build_scene(task, world, np.random.default_rng(seed), "seen", seed=seed)
    return task, world, scene


@pytest.mark.parametrize("offset_m,expected", [(0.004, True), (0.02, False)])
def test_reach_counts_only_a_gripper_within_a_centimetre(offset_m, expected):
    task, world, scene = _scene("reach_target")
    try:
        body, link = scene.parts["marker"]
        centre = world.link_pose(body, link)[:3]
        gripper = FloatingGripper(world)
        gripper.set_opening(0.0)
        # Closed fingertips (7.4 mm below the TCP) held just above the ball's top.
        tcp = [*centre[:2], centre[2] + scene.params["marker_radius"] + 0.0074 + offset_m, 1, 0, 0, 0]
        gripper.set_tcp_pose(tcp)
        assert task.success(world, scene) is expected
    finally:
        world.close()


def test_reach_ignores_objects_that_are_not_the_robot():
    task, world, scene = _scene("reach_target")
    try:
        body, link = scene.parts["marker"]
        centre = world.link_pose(body, link)[:3]
        block = world.load_object("block", tt.asset_path("block.urdf"), [*centre[:2], centre[2] + 0.04, 0, 0, 0, 1],
                                  fixed=True)
        world.set_instance(block, "block")
        assert tt.robot_distance(world, body, world.link_index(body, link)) == np.inf
        assert not task.success(world, scene)
    finally:
        world.close()


@pytest.mark.parametrize("lift_m,held,expected", [(0.105, True, True), (0.09, True, False), (0.105, False, False)])
def test_cup_must_be_lifted_ten_centimetres_and_held(lift_m, held, expected):
    task, world, scene = _scene("pick_up_cup")
    try:
        cup = scene.objects["cup"]
        pose = world.body_pose(cup)
        pose[2] += lift_m
        world.set_body_pose(cup, pose)
        gripper = FloatingGripper(world)
        from vlmimic_pipeline.sim.tasks.base import frame_from_axes
        tcp = frame_from_axes([0, 0, -1], [0, 1, 0], pose[:3] + [0, 0, 0.01]) if held else \
            frame_from_axes([0, 0, -1], [0, 1, 0], pose[:3] + [0, 0, 0.3])
        gripper.set_tcp_pose(tcp)
        gripper.set_opening(scene.params["cup_width"])
        assert task.success(world, scene) is expected
    finally:
        world.close()


@pytest.mark.parametrize("height_m,expected", [(0.008, True), (0.05, False)])
def test_stacked_block_counts_only_when_resting_on_the_other(height_m, expected):
    task, world, scene = _scene("stack_blocks")
    try:
        base = world.body_pose(scene.objects["target_block"])
        top_z = base[2] + scene.params["target_size"] / 2 + scene.params["block_size"] / 2 + height_m
        world.set_body_pose(scene.objects["block"], [*base[:2], top_z, 0, 0, 0, 1])
        assert task.success(world, scene) is expected       # placed, not yet simulated: exact height counts
    finally:
        world.close()


@pytest.mark.parametrize("shift_m,expected", [(0.0, True), (0.08, False)])
def test_knife_must_lie_within_the_board(shift_m, expected):
    task, world, scene = _scene("knife_on_board")
    try:
        board = tt.urdf_pose(world, scene.objects["cutting_board"])
        knife = scene.objects["knife"]
        # Outline centred on the board (the knife's URDF frame is its handle centre, 7.5 cm from the middle).
        yaw = tt.yaw_of(board)
        along = np.array([np.cos(yaw), np.sin(yaw), 0.0])
        centre = board[:3] - along * (0.075 - shift_m) + [0, 0, 0.01 + 0.009 + 0.002]
        from vlmimic_pipeline.geometry import make_matrix, matrix_to_pose, pose_to_matrix
        import pybullet as p
        info = p.getDynamicsInfo(knife, -1, physicsClientId=world.client)
        T_urdf = make_matrix(pose_to_matrix(board)[:3, :3], centre)
        world.set_body_pose(knife, matrix_to_pose(T_urdf @ make_matrix(None, info[3])))
        assert task.success(world, scene) is expected
    finally:
        world.close()


@pytest.mark.parametrize("where,expected", [("table", True), ("rim", False), ("leaning", False)])
def test_lid_counts_only_flat_on_the_table_beside_the_pan(where, expected):
    task, world, scene = _scene("take_lid_off_saucepan")
    try:
        lid = scene.objects["lid"]
        spot = scene.params["put_down_xy"]
        poses = {"table": [*spot, 0.0035, 0, 0, 0, 1], "rim": world.body_pose(lid).tolist(),
                 "leaning": [*spot, 0.03, *tt.Rotation.from_euler("x", 0.4).as_quat()]}
        world.set_body_pose(lid, poses[where])
        assert task.success(world, scene) is expected
    finally:
        world.close()


@pytest.mark.parametrize("local,expected", [((-0.06, 0.0, 0.2), True), ((-0.06, 0.0, 0.30), False),
                                            ((-0.20, 0.0, 0.2), False)])
def test_toy_counts_only_inside_the_drawer_box(local, expected):
    task, world, scene = _scene("put_toy_in_drawer")
    try:
        body, link = scene.parts["drawer"]
        from vlmimic_pipeline.geometry import pose_to_matrix
        T = pose_to_matrix(world.link_pose(body, link))
        world.set_body_pose(scene.objects["toy"], [*(T[:3, :3] @ local + T[:3, 3]), 0, 0, 0, 1])
        assert task.success(world, scene) is expected
    finally:
        world.close()


@pytest.mark.parametrize("inside,expected", [(12, True), (11, False)])
def test_pouring_needs_sixty_percent_of_the_beads_in_the_target(inside, expected):
    task, world, scene = _scene("pour_cup_to_cup")
    try:
        target = world.body_pose(scene.objects["target_cup"])
        for i, label in enumerate(scene.params["particles"]):          # 20 beads in the seen scene
            xy = target[:2] + [0.012 * (i % 2), 0.0] if i < inside else [0.3 + 0.02 * i, 0.3]
            world.set_body_pose(scene.objects[label], [*xy, 0.03 + 0.016 * (i // 2), 0, 0, 0, 1])
        assert len(scene.params["particles"]) == 20
        assert task.success(world, scene) is expected
    finally:
        world.close()
