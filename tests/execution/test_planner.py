"""OMPL joint-space planning around obstacles, IK goals and Cartesian lines."""

import numpy as np
import pybullet as p
import pybullet_data
import pytest

from vlmimic_pipeline.execution.planner import JointSpacePlanner
from vlmimic_pipeline.geometry import make_matrix, matrix_to_pose
from vlmimic_pipeline.sim.panda import HOME, Panda

DOWN = matrix_to_pose(make_matrix(np.diag([1.0, -1.0, -1.0])))[3:]  # TCP approach -z, fingers along y


def _pose(x, y, z):
    return np.concatenate([[x, y, z], DOWN])


class Scene:
    """Plane + a 30 cm high wall between y = +0.2 and y = -0.2, and a Panda."""

    def __init__(self):
        self.client = c = p.connect(p.DIRECT)
        self.plane = p.loadURDF(f"{pybullet_data.getDataPath()}/plane.urdf", physicsClientId=c)
        wall_shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.1, 0.03, 0.15], physicsClientId=c)
        self.wall = p.createMultiBody(0, wall_shape, basePosition=[0.5, 0.0, 0.15], physicsClientId=c)
        self.panda = Panda(c)
        self.planner = JointSpacePlanner(c, self.panda, [self.plane, self.wall], timeout_s=3.0)
        self.q_left = self.panda.ik(_pose(0.5, 0.2, 0.1), HOME)
        self.q_right = self.panda.ik(_pose(0.5, -0.2, 0.1), HOME)

    def colliding(self, q) -> bool:
        """Independent check: any robot link (bar the base on the floor) touching an obstacle."""
        for joint, value in zip(self.panda.arm_joints, q):
            p.resetJointState(self.panda.body, joint, value, physicsClientId=self.client)
        for obstacle in (self.plane, self.wall):
            for contact in p.getClosestPoints(self.panda.body, obstacle, 0.0, physicsClientId=self.client):
                if contact[3] != -1:
                    return True
        return False


@pytest.fixture(scope="module")
def scene():
    scene = Scene()
    yield scene
    p.disconnect(scene.client)


def test_the_straight_joint_line_would_hit_the_wall(scene):
    line = [scene.q_left + (scene.q_right - scene.q_left) * t for t in np.linspace(0, 1, 50)]
    assert any(scene.colliding(q) for q in line)
    scene.panda.reset()


def test_plan_around_the_wall_is_collision_free_and_exact_at_the_ends(scene):
    scene.panda.reset()
    result = scene.planner.plan(scene.q_left, scene.q_right)
    assert result.reason == "" and result.path is not None
    assert result.path[0] == pytest.approx(scene.q_left)
    assert result.path[-1] == pytest.approx(scene.q_right)
    steps = [np.linalg.norm(b - a) for a, b in zip(result.path[:-1], result.path[1:])]
    assert max(steps) <= scene.planner.resolution + 1e-9
    assert not any(scene.colliding(q) for q in result.path)
    scene.panda.reset()


def test_plan_restores_the_simulation_state(scene):
    scene.panda.reset(HOME, gripper_width=0.03)
    scene.planner.plan(scene.q_left, scene.q_right)
    assert scene.panda.q() == pytest.approx(HOME)
    assert scene.panda.gripper_width() == pytest.approx(0.03)
    scene.panda.reset()


def test_goal_inside_the_wall_gives_no_path_and_a_reason(scene):
    q_inside = scene.panda.ik(_pose(0.5, 0.0, 0.1), HOME)
    result = scene.planner.plan(scene.q_left, q_inside)
    assert result.path is None
    assert "goal invalid" in result.reason and str(scene.wall) in result.reason


def test_plan_to_pose_inside_the_wall_has_no_ik_goal(scene):
    result = scene.planner.plan_to_pose(HOME, _pose(0.5, 0.0, 0.1))
    assert result.path is None and "IK" in result.reason


def test_plan_to_pose_reaches_the_requested_tcp_pose(scene):
    target = _pose(0.45, -0.15, 0.2)
    result = scene.planner.plan_to_pose(HOME, target)
    assert result.path is not None
    reached = scene.panda.tcp_pose_at(result.path[-1])
    assert np.linalg.norm(reached[:3] - target[:3]) < 0.005


def test_folded_elbow_is_a_self_collision(scene):
    folded = np.array([0.0, 0.0, 0.0, -3.0, 0.0, 0.3, 0.785])
    assert not scene.planner.is_valid(folded)
    assert "self-collision" in scene.planner.why_invalid(folded)
    assert scene.planner.is_valid(HOME)


def test_a_held_object_is_checked_against_the_table(scene):
    c = scene.client
    rod_shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.01, 0.01, 0.10], physicsClientId=c)
    rod = p.createMultiBody(0.1, rod_shape, basePosition=[0, 1, 1], physicsClientId=c)
    try:
        q_low = scene.panda.ik(_pose(0.5, 0.2, 0.06), HOME)
        hanging = make_matrix(translation=[0.0, 0.0, 0.08])  # 20 cm rod reaching 18 cm past the TCP
        assert scene.planner.is_valid(q_low)
        assert not scene.planner.is_valid(q_low, attached=(rod, hanging))
        assert p.getBasePositionAndOrientation(rod, physicsClientId=c)[0] == pytest.approx((0, 1, 1))
    finally:
        p.removeBody(rod, physicsClientId=c)


def test_cartesian_descent_stays_on_the_line(scene):
    q_above = scene.panda.ik(_pose(0.5, 0.2, 0.2), HOME)
    path, fraction = scene.planner.cartesian_path(q_above, [_pose(0.5, 0.2, 0.1), _pose(0.5, 0.2, 0.05)])
    assert fraction == 1.0 and path is not None
    tcp = np.array([scene.panda.tcp_pose_at(q)[:3] for q in path])
    assert np.abs(tcp[:, :2] - [0.5, 0.2]).max() < 0.006
    assert tcp[-1, 2] == pytest.approx(0.05, abs=0.005)


def test_cartesian_line_through_the_wall_is_partly_feasible(scene):
    path, fraction = scene.planner.cartesian_path(
        scene.q_left, [_pose(0.5, 0.2, 0.2), _pose(0.5, 0.0, 0.1), _pose(0.5, -0.2, 0.1)])
    assert path is None
    assert fraction == pytest.approx(1 / 3)


def test_a_cartesian_step_whose_joints_move_fast_is_subdivided_not_refused(scene):
    # a 5 mm step of this line turns some joint by ~0.01 rad: with a 0.006 rad limit per step the old
    # check refused the first step; halving it shows the motion is continuous, so the line is feasible
    q_above = scene.panda.ik(_pose(0.5, 0.2, 0.2), HOME)
    path, fraction = scene.planner.cartesian_path(q_above, [_pose(0.5, 0.2, 0.1)], max_joint_step=0.006)
    assert fraction == 1.0 and path is not None
    steps = np.abs(np.diff(np.asarray(path), axis=0)).max(axis=1)
    assert steps.max() <= 0.006 + 1e-9
    assert scene.panda.tcp_pose_at(path[-1])[2] == pytest.approx(0.1, abs=0.005)


def test_an_ik_branch_flip_stays_refused_however_small_the_step(scene):
    # no subdivision makes a joint jump continuous when the limit is far below any real motion
    q_above = scene.panda.ik(_pose(0.5, 0.2, 0.2), HOME)
    path, fraction = scene.planner.cartesian_path(q_above, [_pose(0.5, 0.2, 0.1)], max_joint_step=1e-4)
    assert path is None and fraction == 0.0


def test_a_start_resting_just_beyond_a_joint_limit_is_planned_from(scene):
    # PyBullet's joint limits are soft: an arm pushed against one rests a little past it
    q_start = np.array(HOME, float)
    q_start[3] = scene.panda.upper[3] + 0.02
    result = scene.planner.plan(q_start, scene.q_left)
    assert result.ok, result.reason
    assert np.all(result.path[0] <= scene.panda.upper + 1e-9)
    far = np.array(HOME, float)
    far[3] = scene.panda.upper[3] + 0.3                 # well beyond: still refused, with the reason
    assert scene.planner.plan(far, scene.q_left).reason == "start invalid: joint limits"


@pytest.mark.parametrize("flip_at, expected_steps", [(None, 2), (0.006, None)])
def test_a_step_whose_joints_jump_is_halved_unless_the_jump_is_a_branch_flip(flip_at, expected_steps):
    """A fake IK moves every joint 10 rad per metre of hand travel: a 1 cm step jumps 0.1 rad, over
    the 0.05 limit, its halves 0.05 each (a smooth motion: kept). With a jump to another branch at
    6 mm, halving never brings the jump under the limit: refused."""
    from types import SimpleNamespace

    def ik(pose, seed, restarts=0):
        q = np.full(7, 10.0 * pose[0])
        return q + 1.0 if flip_at is not None and pose[0] > flip_at else q

    fake = SimpleNamespace(panda=SimpleNamespace(ik=ik))
    fake._ik_step = lambda *args: JointSpacePlanner._ik_step(fake, *args)
    start, end = _pose(0.0, 0.0, 0.3), _pose(0.01, 0.0, 0.3)
    steps = JointSpacePlanner._ik_step(fake, np.zeros(7), start, end, 0.05, 3)
    if expected_steps is None:
        assert steps is None
    else:
        assert len(steps) == expected_steps
        np.testing.assert_allclose(steps[-1], np.full(7, 0.1))
