"""Physics-stepped execution: pick a cube, carry it without slipping, pull a drawer open."""

import time
from pathlib import Path

import numpy as np
import pybullet as p
import pybullet_data
import pytest

from vlmimic_pipeline.execution.controller import Controller
from vlmimic_pipeline.execution.planner import JointSpacePlanner
from vlmimic_pipeline.geometry import invert, make_matrix, matrix_to_pose, pose_to_matrix
from vlmimic_pipeline.sim.panda import Panda

CABINET_URDF = Path(__file__).resolve().parents[2] / "assets" / "urdf" / "cabinet_drawer.urdf"
DOWN = matrix_to_pose(make_matrix(np.diag([1.0, -1.0, -1.0])))[3:]
CUBE_XYZ = np.array([0.5, 0.1, 0.0225])


def _pose(xyz, quat=DOWN):
    return np.concatenate([xyz, quat])


def _body_matrix(client, body):
    position, orientation = p.getBasePositionAndOrientation(body, physicsClientId=client)
    return pose_to_matrix(np.concatenate([position, orientation]))




def _picked_cube(client):
    """Run the whole pick; returns (panda, planner, controller, cube, cube z before, wall seconds)."""
    plane = 0
    cube = p.loadURDF(f"{pybullet_data.getDataPath()}/cube_small.urdf", CUBE_XYZ.tolist(),
                      globalScaling=0.9, physicsClientId=client)
    panda = Panda(client)
    planner = JointSpacePlanner(client, panda, [plane, cube])
    controller = Controller(client, panda)
    controller.hold(20)
    z_before = _body_matrix(client, cube)[2, 3]
    started = time.perf_counter()
    pre_grasp = planner.plan_to_pose(panda.q(), _pose(CUBE_XYZ + [0, 0, 0.10]))
    assert pre_grasp.path is not None, pre_grasp.reason
    assert controller.follow(pre_grasp.path)
    controller.open()
    assert controller.move_tcp_linear(_pose(CUBE_XYZ))
    width = controller.grasp()
    assert 0.03 < width < 0.05  # closed on the 4.5 cm cube, not on air
    assert controller.move_tcp_linear(_pose(CUBE_XYZ + [0, 0, 0.10]))
    controller.hold(60)
    wall = time.perf_counter() - started
    print(f"\npick: {wall:.2f} s wall, {controller.steps_taken} physics steps, "
          f"pre-grasp planning {pre_grasp.planning_time_s:.2f} s")
    return panda, planner, controller, cube, z_before, wall


def test_pick_lifts_the_cube_and_keeps_it_in_the_hand(client):
    panda, _, _, cube, z_before, _ = _picked_cube(client)
    cube_in_tcp = invert(pose_to_matrix(panda.tcp_pose())) @ _body_matrix(client, cube)
    assert _body_matrix(client, cube)[2, 3] - z_before > 0.08
    assert np.linalg.norm(cube_in_tcp[:3, 3]) < 0.015


def test_carried_cube_does_not_slip_during_a_planned_transfer(client):
    panda, planner, controller, cube, _, _ = _picked_cube(client)
    held = invert(pose_to_matrix(panda.tcp_pose())) @ _body_matrix(client, cube)
    transfer = planner.plan_to_pose(panda.q(), _pose([0.45, -0.15, 0.15]), attached=(cube, held))
    assert transfer.path is not None, transfer.reason
    assert controller.follow(transfer.path, speed=1.5)
    controller.hold(60)
    after = invert(pose_to_matrix(panda.tcp_pose())) @ _body_matrix(client, cube)
    assert np.linalg.norm(after[:3, 3] - held[:3, 3]) < 0.003  # 5 mm drift before the finger gear


def test_follow_reports_a_blocked_arm(client):
    panda = Panda(client)
    controller = Controller(client, panda)
    block_shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.1, 0.1, 0.02], physicsClientId=client)
    p.createMultiBody(0, block_shape, basePosition=[0.37, 0.0, 0.3], physicsClientId=client)
    q_down = panda.ik(_pose([0.37, 0.0, 0.1]))
    assert not controller.follow([q_down])


@pytest.mark.skipif(not CABINET_URDF.exists(), reason="cabinet URDF not provided yet")
def test_pull_the_drawer_open_by_its_handle(client):
    cabinet = p.loadURDF(str(CABINET_URDF), [0.75, 0.0, 0.0], useFixedBase=True,
                         flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=client)
    joints = {p.getJointInfo(cabinet, j, physicsClientId=client)[1].decode(): j
              for j in range(p.getNumJoints(cabinet, physicsClientId=client))}
    drawer, handle = joints["drawer_joint"], joints["drawer_handle_joint"]
    friction = p.getJointInfo(cabinet, drawer, physicsClientId=client)[7]
    # replace PyBullet's default joint motor by the URDF's joint friction, as the world does
    p.setJointMotorControl2(cabinet, drawer, p.VELOCITY_CONTROL, targetVelocity=0.0,
                            force=float(friction), physicsClientId=client)
    panda = Panda(client)
    planner = JointSpacePlanner(client, panda, [0, cabinet])
    controller = Controller(client, panda)
    handle_xyz = np.array(p.getLinkState(cabinet, handle, physicsClientId=client)[4])
    # approach along +x (into the cabinet), fingers closing vertically across the bar
    facing = matrix_to_pose(make_matrix(np.column_stack([(0, 1, 0), (0, 0, 1), (1, 0, 0)])))[3:]
    pre_grasp = planner.plan_to_pose(panda.q(), _pose(handle_xyz - [0.10, 0, 0], facing))
    assert pre_grasp.path is not None, pre_grasp.reason
    assert controller.follow(pre_grasp.path)
    controller.open()
    assert controller.move_tcp_linear(_pose(handle_xyz, facing))
    assert controller.grasp() > 0.005  # holding the 1.5 cm bar
    assert controller.move_tcp_linear(_pose(handle_xyz - [0.15, 0, 0], facing))
    controller.hold(30)
    assert p.getJointState(cabinet, drawer, physicsClientId=client)[0] >= 0.10


def test_a_pose_the_path_repeats_is_held_not_passed_in_a_step(client):
    from vlmimic_pipeline.execution.controller import HOLD_STEPS

    panda = Panda(client)
    controller = Controller(client, panda)
    q = panda.q()
    moved = q + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.2])

    def steps_of(path) -> int:
        before = controller.steps_taken
        assert controller.follow(path)
        return controller.steps_taken - before

    plain = steps_of([q, moved])
    steps_of([moved, q])
    held = steps_of([q, moved, moved, moved])           # the path holds its end twice
    assert held - plain >= 2 * HOLD_STEPS - 10
    assert held - plain <= 2 * HOLD_STEPS + 10
