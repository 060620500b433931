"""Skill execution end to end on a drawer (observed-style object properties, prismatic pull code),
and the planner rules it relies on: the table plane and bodies only the gripper may touch."""

from pathlib import Path

import numpy as np
import pybullet as p
import pytest
from scipy.spatial.transform import Rotation

from vlmimic_pipeline.execution.controller import Controller
from vlmimic_pipeline.execution.planner import JointSpacePlanner
from vlmimic_pipeline.execution.skill_executor import ExecutionConfig, SkillExecutor, _across_faces
from vlmimic_pipeline.geometry import make_matrix, matrix_to_pose, yaw_matrix
from vlmimic_pipeline.perception.objects import ObjectProperties
from vlmimic_pipeline.sim.panda import Panda
from vlmimic_pipeline.skills.families import trajectory_code
from vlmimic_pipeline.skills.grasp import GraspRegion

CABINET_URDF = Path(__file__).resolve().parents[2] / "assets" / "urdf" / "cabinet_drawer.urdf"
DRAWER_TRAVEL_M = 0.18
# TCP approach +x (into the cabinet), fingers closing vertically
FACING = matrix_to_pose(make_matrix(np.column_stack([(0, 1, 0), (0, 0, 1), (1, 0, 0)])))[3:]




def _cabinet(client, x: float, y: float) -> tuple[int, int]:
    cabinet = p.loadURDF(str(CABINET_URDF), [x, y, 0.0], useFixedBase=True,
                         flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=client)
    joints = {p.getJointInfo(cabinet, j, physicsClientId=client)[1].decode(): j
              for j in range(p.getNumJoints(cabinet, physicsClientId=client))}
    drawer = joints["drawer_joint"]
    friction = p.getJointInfo(cabinet, drawer, physicsClientId=client)[7]
    p.setJointMotorControl2(cabinet, drawer, p.VELOCITY_CONTROL, targetVelocity=0.0,
                            force=float(friction), physicsClientId=client)
    return cabinet, drawer


def _observed(x: float, y: float) -> tuple[ObjectProperties, ObjectProperties]:
    """Drawer and cabinet as the perception reports them: gravity-aligned boxes, +x toward the robot."""
    drawer = ObjectProperties("drawer", yaw_matrix(np.pi, [x - 0.174, y, 0.226]), np.array([0.067, 0.32, 0.128]), 500)
    cabinet = ObjectProperties("cabinet", yaw_matrix(np.pi, [x, y, 0.16]), np.array([0.30, 0.36, 0.32]), 2000)
    return drawer, cabinet


def _drawer_executor(client, x: float, y: float, seed: int):
    """A Panda, a cabinet at (x, y) and an executor over it; with the drawer as perception reports it."""
    from types import SimpleNamespace

    cabinet, joint = _cabinet(client, x, y)
    panda = Panda(client)
    planner = JointSpacePlanner(client, panda, [cabinet], seed=1)   # the table is not listed: the plane rule holds it
    controller = Controller(client, panda)
    executor = SkillExecutor(panda, planner, controller, ExecutionConfig(), np.random.default_rng(seed))
    drawer, master = _observed(x, y)
    return SimpleNamespace(cabinet=cabinet, joint=joint, panda=panda, planner=planner, controller=controller,
                           executor=executor, drawer=drawer, master=master)


# the learned region of the drawer demos: on the handle bar, approach -x of the drawer (into the cabinet)
HANDLE_REGION = GraspRegion(position_low=[0.75, -0.1, -0.12], position_high=[0.80, 0.1, -0.07],
                            approach=[-1.0, 0.0, 0.0], cone_deg=4.0, closing_axis=[0.0, 0.0, 1.0],
                            width_low=0.015, width_high=0.016, support=3)
PULL_CODE = trajectory_code("prismatic", {"direction": [1.0, 0.0, 0.0], "distance_ratio": 0.52})


@pytest.mark.parametrize("x, y", [(0.70, -0.05), (0.71, 0.05), (0.78, -0.08)])  # near: the pull ends 0.35 m out
def test_run_pair_pulls_the_drawer_open(client, x, y):
    scene = _drawer_executor(client, x, y, seed=3)
    report = scene.executor.run_pair("pull the drawer", HANDLE_REGION, PULL_CODE, scene.drawer, scene.master,
                                     ignore={scene.cabinet})
    scene.controller.hold(60)
    assert report.ok, report.reason
    assert p.getJointState(scene.cabinet, scene.joint, physicsClientId=client)[0] >= 0.6 * DRAWER_TRAVEL_M


def test_scoring_keeps_the_branch_it_scored(client):
    scene = _drawer_executor(client, 0.71, 0.0, seed=0)
    panda = scene.panda
    candidate = scene.executor.candidates(HANDLE_REGION, PULL_CODE, scene.drawer, scene.master)[0]
    scene.executor.score(candidate, {scene.cabinet})
    assert candidate.fraction > 0.2
    assert np.allclose(candidate.approach[0], candidate.q_pregrasp)
    assert np.linalg.norm(panda.tcp_pose_at(candidate.q_grasp)[:3] - candidate.grasp[:3]) < 0.005
    if candidate.fraction == 1.0:
        assert np.linalg.norm(panda.tcp_pose_at(candidate.carry[-1])[:3] - candidate.trajectory[-1][:3]) < 0.005


def test_a_hand_under_the_table_is_invalid_without_the_table_as_obstacle(client):
    panda = Panda(client)
    planner = JointSpacePlanner(client, panda, [])
    q_low = panda.ik(np.concatenate([[0.5, 0.0, -0.02], matrix_to_pose(make_matrix(np.diag([1.0, -1.0, -1.0])))[3:]]),
                     restarts=0)
    assert q_low is not None
    assert "below the table plane" in planner.why_invalid(q_low)
    assert JointSpacePlanner(client, panda, [], floor_z=None).is_valid(q_low)


def test_ignored_bodies_may_touch_the_gripper_but_not_the_arm(client):
    cabinet, _ = _cabinet(client, 0.75, 0.0)
    panda = Panda(client)
    planner = JointSpacePlanner(client, panda, [cabinet])
    # open fingers straddling the bar, their tips pressed against the drawer front (x = 0.5925)
    q_on_front = panda.ik(np.concatenate([[0.59, 0.0, 0.22], FACING]), restarts=5)
    assert planner.why_invalid(q_on_front).startswith("robot link")
    assert planner.is_valid(q_on_front, ignore={cabinet})
    # the forearm swung down through the cabinet top stays a collision when the cabinet is ignored
    q_through_top = panda.ik(np.concatenate([[0.75, 0.0, 0.24], FACING]), restarts=5)
    assert q_through_top is not None
    assert not planner.is_valid(q_through_top, ignore={cabinet})


# ---- letting go at the end ------------------------------------------------------------------------
BLOCK, PLATE = (0.05, 0.05, 0.05), (0.2, 0.2, 0.02)


@pytest.mark.parametrize("slave_in_master, slave, master, rests", [
    ((0.0, 0.0, 0.036), BLOCK, PLATE, True),          # placed on the plate (1 cm drop)
    ((0.3, 0.0, 0.015), BLOCK, PLATE, True),          # set down beside it, on the plate's own support
    ((0.0, 0.0, 0.0), (0.02, 0.1, 0.02), (0.4, 0.4, 0.4), True),   # a part inside its master (a handle)
    ((0.0, 0.0, 0.14), (0.06, 0.06, 0.08), (0.3, 0.3, 0.001), False),   # a cup lifted 10 cm off the table
    ((0.0, 0.0, 0.12), BLOCK, PLATE, False),          # held 9 cm above the plate: letting go drops it
])
def test_rests_at_end_lets_go_only_where_the_slave_stays(slave_in_master, slave, master, rests):
    from vlmimic_pipeline.execution.skill_executor import rests_at_end

    assert rests_at_end(make_matrix(np.eye(3), slave_in_master), slave, master) is rests


# ---- a held object that falls out on the way ---------------------------------------------------
class _Hand:
    """A scripted arm: the fingers close to ``grasped_m`` and read ``after_carry_m`` once carried."""

    def __init__(self, grasped_m: float, after_carry_m: float):
        self.width, self.after_carry_m, self.grasped_m = 0.08, after_carry_m, grasped_m

    def q(self):
        return np.zeros(7)

    def gripper_width(self):
        return self.width

    def tcp_pose(self):
        return np.array([0.5, 0.0, 0.2, 0.0, 0.0, 0.0, 1.0])

    def open(self, width=0.08):
        self.width = width

    def grasp(self):
        self.width = self.grasped_m
        return self.width

    def follow(self, path, speed=1.0):
        if path == ["carry"]:
            self.width = self.after_carry_m
        return True

    def move_tcp_linear(self, pose):
        return True


def _one_candidate_executor(monkeypatch, hand) -> SkillExecutor:
    """An executor on a scripted ``hand`` whose one grasp candidate is reached and whose carry is planned
    whole, held at its end (what candidates() would say of a carry the fingers keep closed)."""
    from types import SimpleNamespace

    from vlmimic_pipeline.execution.skill_executor import Candidate

    planner = SimpleNamespace(cartesian_path=lambda q, trajectory, ignore=None, moving=frozenset(): (["carry"], 1.0))
    executor = SkillExecutor(hand, planner, hand, ExecutionConfig(), np.random.default_rng(0))
    candidate = Candidate(np.eye(4), np.zeros(7), np.zeros(7), [np.zeros(7)], 1.0, np.zeros(7), ["approach"], None)
    monkeypatch.setattr(executor, "candidates", lambda *args: [candidate])
    monkeypatch.setattr(executor, "_select", lambda candidates, ignore, moving=frozenset(): (
        candidate, SimpleNamespace(path=["pre"]), ""))
    executor.release_at_end = False
    return executor


@pytest.mark.parametrize("after_carry_m, reason", [(0.0, "the object slipped out of the grasp during the carry"),
                                                   (0.019, "")])
def test_fingers_that_meet_during_the_carry_report_a_slip(monkeypatch, after_carry_m, reason):
    executor = _one_candidate_executor(monkeypatch, _Hand(grasped_m=0.02, after_carry_m=after_carry_m))
    report = executor.run_pair("put the knife on the board", None, "", None, None, set())
    assert (report.ok, report.reason) == (not reason, reason)


class _LoadedHand(_Hand):
    """A scripted arm that never settles into the carry's last configuration (a loaded wrist), its TCP
    ending ``off_m`` from where that configuration puts it."""

    def __init__(self, off_m: float):
        super().__init__(grasped_m=0.015, after_carry_m=0.015)
        self.off_m = off_m

    def tcp_pose_at(self, q):
        return np.array([0.43, 0.0, 0.22, 0.0, 0.0, 0.0, 1.0])

    def tcp_pose(self):
        return self.tcp_pose_at(None) + [self.off_m, 0, 0, 0, 0, 0, 0]

    def follow(self, path, speed=1.0):
        return path != ["carry"]


@pytest.mark.parametrize("off_m, reason", [(0.002, ""), (0.03, "lost track of the trajectory")])
def test_a_carry_that_ends_in_place_without_settling_is_done(monkeypatch, off_m, reason):
    executor = _one_candidate_executor(monkeypatch, _LoadedHand(off_m))
    report = executor.run_pair("pull the drawer out of the cabinet", None, "", None, None, set())
    assert (report.ok, report.reason) == (not reason, reason)


class _RailHand(_LoadedHand):
    """A scripted arm pushing a drawer shut along +x from 0.43 to 0.58 m, stopped by the drawer's rail
    ``offset`` (x, y, z) from the carry's end."""

    def __init__(self, offset):
        super().__init__(off_m=0.0)
        self.offset = np.asarray(offset, float)

    def tcp_pose_at(self, q):
        return np.array([0.43 if q == "start" else 0.58, 0.0, 0.22, 0.0, 0.0, 0.0, 1.0])

    def tcp_pose(self):
        return self.tcp_pose_at("end") - np.concatenate([self.offset, np.zeros(4)])

    def follow(self, path, speed=1.0):
        return path != ["start", "end"]


@pytest.mark.parametrize("offset, reason", [
    ((0.005, 0.0, 0.012), ""),                               # drawn down to the handle, the drawer shut
    ((0.03, 0.0, 0.0), "lost track of the trajectory"),      # stopped 3 cm short
    ((0.005, 0.0, 0.03), "lost track of the trajectory"),    # 3 cm beside the end: not where it was sent
])
def test_a_carry_stopped_beside_its_end_but_as_far_along_is_done(monkeypatch, offset, reason):
    executor = _one_candidate_executor(monkeypatch, _RailHand(offset))
    executor.planner.cartesian_path = lambda q, trajectory, ignore=None, moving=frozenset(): (["start", "end"], 1.0)
    report = executor.run_pair("push the drawer into the cabinet", None, "", None, None, set())
    assert (report.ok, report.reason) == (not reason, reason)


DRAWER, CABINET, SUPPORT = (0.067, 0.32, 0.128), (0.30, 0.36, 0.32), (0.3, 0.3, 0.001)


@pytest.mark.parametrize("start, end, slave, master, rests", [
    ((-0.174, 0.0, 0.066), (-0.33, 0.0, 0.066), DRAWER, CABINET, True),   # a drawer pulled out: its joint holds it
    ((0.0, 0.0, 0.0225), (0.0, 0.0, 0.12), BLOCK, SUPPORT, False),        # a block lifted off the table
    ((0.0, 0.0, 0.036), (0.0, 0.0, 0.14), BLOCK, PLATE, False),           # one lifted off a plate it stood on
])
def test_rests_at_end_lets_go_of_a_part_of_the_master_wherever_it_ends(start, end, slave, master, rests):
    from vlmimic_pipeline.execution.skill_executor import rests_at_end

    assert rests_at_end(make_matrix(np.eye(3), end), slave, master, make_matrix(np.eye(3), start)) is rests


def test_a_part_pushed_along_with_the_hand_is_no_obstacle_while_it_moves(client):
    cabinet, _ = _cabinet(client, 0.75, 0.0)
    panda = Panda(client)
    planner = JointSpacePlanner(client, panda, [cabinet])
    # the fingers on the drawer's front (x = 0.5925), the hand on its handle: both move along with them
    q_in_front = panda.ik(np.concatenate([[0.59, 0.0, 0.22], FACING]), restarts=5)
    assert q_in_front is not None
    assert not planner.is_valid(q_in_front)
    drawer_links = {(cabinet, link) for link in range(p.getNumJoints(cabinet, physicsClientId=client))}
    assert planner.why_invalid(q_in_front, moving=drawer_links) == ""
    # the forearm through the cabinet's top is no part of the drawer: still a collision
    q_through_top = panda.ik(np.concatenate([[0.75, 0.0, 0.24], FACING]), restarts=5)
    assert not planner.is_valid(q_through_top, ignore={cabinet}, moving=drawer_links)


def test_run_pair_lets_go_of_a_pulled_drawer_where_it_ends_and_backs_off(client):
    scene = _drawer_executor(client, 0.72, 0.0, seed=3)
    panda, planner, executor = scene.panda, scene.planner, scene.executor
    report = executor.run_pair("pull the drawer", HANDLE_REGION, PULL_CODE, scene.drawer, scene.master,
                               ignore={scene.cabinet})
    assert report.ok, report.reason
    # what was let go is reported where it ended: the drawer's seen frame pulled out along -x by the
    # joint's travel, turned as it was
    pulled = p.getJointState(scene.cabinet, scene.joint, physicsClientId=client)[0]
    assert pulled > 0.05
    expected = scene.drawer.T_world_object[:3, 3] - [pulled, 0.0, 0.0]
    assert np.allclose(report.released_at[:3, 3], expected, atol=0.01)
    assert np.allclose(report.released_at[:3, :3], scene.drawer.T_world_object[:3, :3], atol=0.05)
    # the drawer stays where its joint holds it: the fingers open and back off, so the next motion
    # can be planned from here
    assert executor.release_at_end
    assert panda.gripper_width() > 0.05
    assert planner.is_valid(panda.q())


# a 4 cm cube on the floor, touched from above with closed fingers (a press's touch, nothing held)
CUBE_HALF_M = 0.02
TOP_TOUCH = GraspRegion(position_low=[-0.05, -0.05, 1.35], position_high=[0.05, 0.05, 1.4],
                        approach=[0.0, 0.0, -1.0], cone_deg=4.0, closing_axis=[0.0, 1.0, 0.0],
                        width_low=0.0, width_high=0.0, support=3)
STAY_CODE = trajectory_code("keypoint_replay", {"offsets": [[0.0, 0.0, 0.0]] * 10})


@pytest.mark.parametrize("touch", [True, False])
def test_a_touch_keeps_the_fingers_at_the_demonstrated_opening_and_stays(client, touch):
    shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=[CUBE_HALF_M] * 3, physicsClientId=client)
    cube = p.createMultiBody(0, shape, basePosition=[0.5, 0.0, CUBE_HALF_M], physicsClientId=client)
    panda = Panda(client)
    planner = JointSpacePlanner(client, panda, [cube], seed=1)
    controller = Controller(client, panda)
    executor = SkillExecutor(panda, planner, controller, ExecutionConfig(), np.random.default_rng(0))
    slave = ObjectProperties("cube", yaw_matrix(0.0, [0.5, 0.0, CUBE_HALF_M]), np.full(3, 2 * CUBE_HALF_M), 300)
    support = ObjectProperties("table", yaw_matrix(0.0, [0.5, 0.0, 0.0]), np.array([0.3, 0.3, 0.001]), 256)
    report = executor.run_pair("touch the cube", TOP_TOUCH, STAY_CODE, slave, support, ignore={cube}, touch=touch)
    if not touch:           # a grasp closes on the cube's top from above: nothing between the fingers
        assert report.reason == "grasp closed on nothing"
        return
    assert report.ok, report.reason
    assert panda.gripper_width() < 0.003                # closed all along, never opened to let go
    tcp = panda.tcp_pose()[:3]
    assert abs(tcp[0] - 0.5) < 0.01 and abs(tcp[1]) < 0.01
    assert tcp[2] < 2 * CUBE_HALF_M + 0.02              # still at the cube's top: no retreat after a touch


@pytest.mark.parametrize("fractions, expected", [
    ((0.6, 0.97), "0.97"),                     # none wholly feasible: the best, feasible enough, runs
    ((0.6, 0.9), "no feasible candidate (best fraction 0.90)"),
    ((1.0, 0.97), "1.0"),                      # a wholly feasible one wins at once
])
def test_select_runs_the_best_candidate_where_it_is_feasible_enough(fractions, expected):
    from types import SimpleNamespace

    from vlmimic_pipeline.execution.skill_executor import Candidate

    planner = SimpleNamespace(plan=lambda q_from, q_to: SimpleNamespace(ok=True, reason="", path=["pre"]))
    panda = SimpleNamespace(q=lambda: np.zeros(7))
    executor = SkillExecutor(panda, planner, None, ExecutionConfig(), np.random.default_rng(0))
    candidates = [Candidate(np.eye(4), np.zeros(7), np.zeros(7), [np.zeros(7)], fraction, np.zeros(7), ["approach"])
                  for fraction in fractions]
    executor.score = lambda candidate, ignore, moving=frozenset(): None     # the fractions are given
    best, plan, reason = executor._select(candidates, set())
    assert (reason if best is None else str(best.fraction)) == expected


def _turned_grasp(approach, closing_deg_about_approach: float) -> np.ndarray:
    """A TCP in the object frame: ``approach`` its z, the closing axis turned about it from the box axis."""
    z = np.asarray(approach, float)
    start = np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.9 else np.array([0.0, 0.0, 1.0])
    start -= z * (start @ z)
    y = Rotation.from_rotvec(z * np.radians(closing_deg_about_approach)).apply(start / np.linalg.norm(start))
    return make_matrix(np.column_stack([np.cross(y, z), y, z]), [0.003, -0.002, 0.01])


@pytest.mark.parametrize("approach, turned_deg, closing", [
    ([0.0, 0.0, -1.0], 29.0, [0.0, 1.0, 0.0]),       # from above, 29 deg off the y faces: across them
    ([0.0, 0.0, -1.0], 61.0, [1.0, 0.0, 0.0]),       # ... 61 deg off: across the x faces, the side it leans to
    ([0.0, 0.0, -1.0], -120.0, [-1.0, 0.0, 0.0]),
    ([-1.0, 0.0, 0.0], 10.0, [0.0, 1.0, 0.0]),       # into a drawer's front: its closing is kept square too
])
def test_a_grasp_square_to_a_face_closes_across_the_faces_nearest_its_closing_axis(approach, turned_deg, closing):
    T = _turned_grasp(approach, turned_deg)
    turned = _across_faces(T, [0.045, 0.045, 0.045], 0.046)
    np.testing.assert_allclose(turned[:3, 1], closing, atol=1e-9)
    np.testing.assert_allclose(turned[:3, 2], approach, atol=1e-9)      # the approach and the point are kept
    np.testing.assert_allclose(turned[:3, 3], T[:3, 3])
    np.testing.assert_allclose(turned[:3, :3] @ turned[:3, :3].T, np.eye(3), atol=1e-9)
    assert np.linalg.det(turned[:3, :3]) > 0


def test_a_grasp_tilted_off_every_face_is_left_as_demonstrated():
    tilted = np.array([0.0, np.sin(np.radians(30)), -np.cos(np.radians(30))])   # a cup's rim from above and aside
    T = _turned_grasp(tilted, 20.0)
    np.testing.assert_array_equal(_across_faces(T, [0.045, 0.045, 0.045], 0.046), T)


def test_a_grasp_on_a_part_narrower_than_the_box_keeps_its_turn():
    """A lid's knob, 2.4 cm between the fingers on a lid of 17 cm: the knob has its own turn."""
    T = _turned_grasp([0.0, 0.0, -1.0], 24.0)
    np.testing.assert_array_equal(_across_faces(T, [0.177, 0.173, 0.033], 0.024), T)


DIAGONAL_TOP_GRASP = GraspRegion(position_low=[-0.05, -0.05, 0.0], position_high=[0.05, 0.05, 0.1],
                                 approach=[0.0, 0.0, -1.0], cone_deg=4.0,
                                 closing_axis=[-0.87542, -0.48335, 0.0],   # a cube's region fitted across two face pairs
                                 width_low=0.04, width_high=0.04, support=2)
LIFT_CODE = trajectory_code("keypoint_replay", {"offsets": [[0.0, 0.0, 0.01 * k] for k in range(10)]})


@pytest.mark.parametrize("yaw", [0.0, 0.7])
def test_a_cube_is_lifted_between_two_faces_however_the_region_turns_the_fingers(client, yaw):
    shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=[CUBE_HALF_M] * 3, physicsClientId=client)
    cube = p.createMultiBody(0.1, shape, basePosition=[0.5, 0.1, CUBE_HALF_M],
                             baseOrientation=p.getQuaternionFromEuler([0, 0, yaw]), physicsClientId=client)
    panda = Panda(client)
    planner = JointSpacePlanner(client, panda, [cube], seed=1)
    controller = Controller(client, panda)
    executor = SkillExecutor(panda, planner, controller, ExecutionConfig(), np.random.default_rng(0))
    executor.release_at_end = False
    slave = ObjectProperties("cube", yaw_matrix(yaw, [0.5, 0.1, CUBE_HALF_M]), np.full(3, 2 * CUBE_HALF_M), 300)
    support = ObjectProperties("table", yaw_matrix(0.0, [0.5, 0.1, 0.0]), np.array([0.3, 0.3, 0.001]), 256)
    report = executor.run_pair("lift the cube", DIAGONAL_TOP_GRASP, LIFT_CODE, slave, support, ignore={cube})
    assert report.ok, report.reason
    # across two faces the fingers stand the cube's edge apart; across two edges, up to 1.4 times that
    assert panda.gripper_width() < 2 * CUBE_HALF_M + 0.004
    assert p.getBasePositionAndOrientation(cube, physicsClientId=client)[0][2] > CUBE_HALF_M + 0.05
