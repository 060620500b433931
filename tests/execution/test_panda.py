"""Panda loading, FK conventions and accurate IK."""

import numpy as np
import pybullet as p
import pytest

from vlmimic_pipeline.geometry import pose_to_matrix, rotation_angle
from vlmimic_pipeline.sim.panda import HOME, Panda


@pytest.fixture(scope="module")
def panda():
    client = p.connect(p.DIRECT)
    yield Panda(client)
    p.disconnect(client)


def test_home_points_the_tcp_down_with_fingers_along_y(panda):
    panda.reset()
    rotation = pose_to_matrix(panda.tcp_pose())[:3, :3]
    assert rotation[:, 2] == pytest.approx([0, 0, -1], abs=1e-3)      # approach: down
    assert abs(rotation[:, 1] @ [0, 1, 0]) == pytest.approx(1, abs=1e-3)  # fingers close along y
    assert 0.2 < panda.tcp_pose()[2] < 0.6
    assert panda.gripper_width() == pytest.approx(0.08)


def _reachable_config(panda, index: int) -> np.ndarray:
    """A random configuration whose TCP is above the table (what callers ever ask for)."""
    rng = np.random.default_rng(index)
    while True:
        q = rng.uniform(panda.lower, panda.upper)
        if panda.tcp_pose_at(q)[2] > 0.05:
            return q


@pytest.mark.parametrize("index", range(10))
def test_ik_round_trip_reaches_the_fk_pose(panda, index):
    panda.reset()
    target = panda.tcp_pose_at(_reachable_config(panda, index))
    q = panda.ik(target, HOME, restarts=10, rng=np.random.default_rng(index))
    assert q is not None
    reached = panda.tcp_pose_at(q)
    assert np.linalg.norm(reached[:3] - target[:3]) < 0.005
    assert rotation_angle(pose_to_matrix(reached), pose_to_matrix(target)) < 0.05
    assert np.all(q >= panda.lower) and np.all(q <= panda.upper)


def test_ik_leaves_the_simulation_as_it_found_it(panda):
    panda.reset(HOME, gripper_width=0.05)
    before = panda.q()
    target = panda.tcp_pose_at(_reachable_config(panda, 99))
    panda.ik(target)
    assert panda.q() == pytest.approx(before)
    assert panda.gripper_width() == pytest.approx(0.05)


def test_ik_of_an_unreachable_pose_is_none(panda):
    panda.reset()
    far = np.array([2.0, 0.0, 0.3, 0.0, 0.0, 0.0, 1.0])
    assert panda.ik(far, restarts=2) is None
    assert panda.q() == pytest.approx(HOME)


def test_ik_prefers_the_solution_near_the_seed(panda):
    panda.reset()
    home_pose = panda.tcp_pose()
    nudged = home_pose.copy()
    nudged[0] += 0.02
    q = panda.ik(nudged, HOME)
    assert np.max(np.abs(q - np.asarray(HOME))) < 0.2
