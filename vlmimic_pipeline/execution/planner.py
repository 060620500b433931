"""Collision-free joint-space planning for the Panda with OMPL (RRTConnect) over PyBullet geometry.

Validity of a configuration = joint limits + no robot link below the table plane (z = 0, +``margin``)
+ no robot/obstacle contact within ``margin`` + no self-collision between non-adjacent links (+ the
held object, if any, against the obstacles and the arm). Bodies passed as ``ignore`` may be touched
by the gripper (hand and fingers) only; ``moving`` (body, link) pairs (link None: the whole body) are
no obstacle at all: they move with the manipulated part (the drawer being pushed, a block lying in it),
so the static model's copy of them is not where they will be. Every query restores the simulation
state it found.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np
import pybullet as p
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

from vlmimic_pipeline.geometry import interpolate_poses, matrix_to_pose, pose_to_matrix, rotation_angle
from vlmimic_pipeline.sim.panda import Panda

ou.setLogLevel(ou.LOG_ERROR)
SUBDIVISIONS = 3  # halvings of a Cartesian step whose joint jump is too large (down to 1/8)
_SEEDED = False  # OMPL's global seed can only be set before its first random number is drawn

Attached = tuple[int, np.ndarray] | None
# rad a start configuration may lie beyond a joint limit and still be planned from (clamped onto it)
START_LIMIT_SLACK = 0.05


@dataclass
class PlanResult:
    path: list[np.ndarray] | None
    planning_time_s: float
    reason: str  # "" on success

    @property
    def ok(self) -> bool:
        return self.path is not None


def _seed_ompl(seed: int) -> None:
    global _SEEDED
    if not _SEEDED:
        ou.RNG.setSeed(int(seed) + 1)  # OMPL rejects seed 0
        _SEEDED = True


# Link pairs of the pybullet_data Panda that never came within 2.5 cm of each other over 20 000
# configurations (uniform and near the joint-limit corners, fingers open and closed); skipping them
# halves the cost of a validity check.
_NEVER_CLOSE = [
    ("panda_link0", "panda_link2"), ("panda_link0", "panda_link3"), ("panda_link0", "panda_link4"),
    ("panda_link1", "panda_link3"), ("panda_link1", "panda_link4"), ("panda_link2", "panda_link4"),
    ("panda_link3", "panda_link5"), ("panda_link3", "panda_link6"), ("panda_link3", "panda_link7"),
    ("panda_link3", "panda_hand"), ("panda_link3", "panda_leftfinger"),
    ("panda_link3", "panda_rightfinger"), ("panda_link4", "panda_link6"),
    ("panda_link4", "panda_link7"), ("panda_link4", "panda_hand"),
    ("panda_link4", "panda_leftfinger"), ("panda_link4", "panda_rightfinger"),
    ("panda_link6", "panda_link8"), ("panda_link6", "panda_hand"),
    ("panda_link6", "panda_leftfinger"), ("panda_link6", "panda_rightfinger"),
    ("panda_link7", "panda_leftfinger"), ("panda_link7", "panda_rightfinger"),
    # not "never close": the convex hulls of link5 and link7 overlap whenever q6 is near 0, where
    # the real arm is free (MoveIt's Panda SRDF disables this pair for the same reason)
    ("panda_link5", "panda_link7"),
]


def default_allowed_pairs(panda: Panda) -> set[tuple[int, int]]:
    """Link pairs not checked for self-collision.

    Kinematic neighbours (skipping links without collision geometry, so link7-hand counts as
    adjacent: they touch in every configuration), the two fingers, and ``_NEVER_CLOSE``.
    """
    client, body = panda.client, panda.body
    parent = {j: p.getJointInfo(body, j, physicsClientId=client)[16]
              for j in range(p.getNumJoints(body, physicsClientId=client))}
    link_index = {p.getJointInfo(body, j, physicsClientId=client)[12].decode(): j for j in parent}
    link_index[p.getBodyInfo(body, physicsClientId=client)[0].decode()] = -1

    def has_geometry(link: int) -> bool:
        return bool(p.getCollisionShapeData(body, link, physicsClientId=client))

    def collision_parent(link: int) -> int:
        link = parent[link]
        while link != -1 and not has_geometry(link):
            link = parent[link]
        return link

    allowed = {tuple(sorted((link, collision_parent(link)))) for link in parent if has_geometry(link)}
    allowed.add(tuple(sorted(panda.finger_joints)))
    allowed |= {tuple(sorted((link_index[a], link_index[b]))) for a, b in _NEVER_CLOSE
                if a in link_index and b in link_index}
    return allowed


class JointSpacePlanner:
    """RRTConnect in the Panda's 7-D joint space; PyBullet ``getClosestPoints`` as the collision test."""

    def __init__(self, client: int, panda: Panda, obstacles: list[int], *,
                 allowed_pairs: Iterable[tuple[int, int]] | None = None, timeout_s: float = 2.0,
                 resolution: float = 0.02, seed: int = 0, margin: float = 0.005,
                 simplify_time_s: float = 0.3, floor_z: float | None = 0.0):
        self.client = client
        self.panda = panda
        self.obstacles = list(obstacles)
        self.timeout_s = timeout_s
        self.resolution = resolution
        self.margin = margin
        self.simplify_time_s = simplify_time_s
        self.floor_z = floor_z
        self.rng = np.random.default_rng(seed)
        _seed_ompl(seed)
        allowed = default_allowed_pairs(panda) if allowed_pairs is None else allowed_pairs
        allowed = {tuple(sorted(pair)) for pair in allowed}
        links = [link for link in range(-1, p.getNumJoints(panda.body, physicsClientId=client))
                 if p.getCollisionShapeData(panda.body, link, physicsClientId=client)]
        self.self_pairs = [pair for pair in itertools.combinations(links, 2) if pair not in allowed]
        # a held object touches the hand and fingers by design, and sits next to link7
        hand_side = {panda.hand_link, *panda.finger_joints}
        self.gripper_links = hand_side
        self.arm_links_for_attached = [link for link in links if link not in hand_side
                                       and link != panda.arm_joints[-1]]
        # collision-mesh vertices per moving link, in the frame getLinkState reports first (the
        # link's inertial frame): the table plane z = 0 bounds every scene, so it is checked even
        # when the table is not among the obstacles
        self._floor_links = [link for link in links if link != -1]
        self._floor_vertices = [np.asarray(p.getMeshData(panda.body, link, physicsClientId=client)[1], dtype=float)
                                for link in self._floor_links]
        self._floor_reach = [float(np.max(np.linalg.norm(v, axis=1))) for v in self._floor_vertices]

    # ---- validity ---------------------------------------------------------------------------
    def is_valid(self, q, attached: Attached = None, *, ignore: Iterable[int] = (),
                 moving: Iterable[tuple[int, int | None]] = ()) -> bool:
        """True if ``q`` is inside the limits and collision-free (sim state left as found)."""
        return not self.why_invalid(q, attached, ignore=ignore, moving=moving)

    def why_invalid(self, q, attached: Attached = None, *, ignore: Iterable[int] = (),
                    moving: Iterable[tuple[int, int | None]] = ()) -> str:
        """"" for a valid configuration, else a short reason naming the offending bodies/links."""
        saved_joints = self.panda.save_joints()
        saved_object = None
        if attached is not None:
            saved_object = p.getBasePositionAndOrientation(attached[0], physicsClientId=self.client)
        try:
            return self._check(np.asarray(q, dtype=float), attached, set(ignore), set(moving))
        finally:
            self.panda.restore_joints(saved_joints)
            if saved_object is not None:
                p.resetBasePositionAndOrientation(attached[0], *saved_object, physicsClientId=self.client)

    def _check(self, q: np.ndarray, attached: Attached, ignore: set[int],
               moving: set[tuple[int, int | None]] = frozenset()) -> str:
        """Validity without restoring state (the planner restores once per query)."""
        if np.any(q < self.panda.lower - 1e-9) or np.any(q > self.panda.upper + 1e-9):
            return "joint limits"
        self.panda.set_q(q)
        body, client = self.panda.body, self.client
        below = self._link_below_floor()
        if below is not None:
            return f"robot link {below} below the table plane"
        held = attached[0] if attached is not None else None
        for obstacle in (o for o in self.obstacles if o != held and (o, None) not in moving):
            touchable = obstacle in ignore
            for contact in p.getClosestPoints(body, obstacle, self.margin, physicsClientId=client):
                if contact[3] == -1:  # the fixed base resting on the table is not a collision
                    continue
                if (obstacle, contact[4]) in moving:
                    continue
                if touchable and contact[3] in self.gripper_links:
                    continue
                return f"robot link {contact[3]} hits body {obstacle}"
        obstacles = [o for o in self.obstacles if o not in ignore and o != held]
        for link_a, link_b in self.self_pairs:
            if p.getClosestPoints(body, body, 0.0, linkIndexA=link_a, linkIndexB=link_b,
                                  physicsClientId=client):
                return f"self-collision links {link_a}-{link_b}"
        if held is not None:
            pose = matrix_to_pose(pose_to_matrix(self.panda.tcp_pose()) @ np.asarray(attached[1]))
            p.resetBasePositionAndOrientation(held, pose[:3], pose[3:7], physicsClientId=client)
            for obstacle in obstacles:
                if p.getClosestPoints(held, obstacle, self.margin, physicsClientId=client):
                    return f"held body {held} hits body {obstacle}"
            for link in self.arm_links_for_attached:
                if p.getClosestPoints(held, body, 0.0, linkIndexB=link, physicsClientId=client):
                    return f"held body {held} hits robot link {link}"
        return ""

    def floor_clearance(self, q) -> float:
        """Height of the robot's lowest collision vertex above the table plane at ``q`` (inf without a
        floor); the simulation state is left as found."""
        if self.floor_z is None:
            return float("inf")
        saved = self.panda.save_joints()
        try:
            self.panda.set_q(np.asarray(q, dtype=float))
            states = p.getLinkStates(self.panda.body, self._floor_links, computeForwardKinematics=True,
                                     physicsClientId=self.client)
            lowest = float("inf")
            for state, vertices in zip(states, self._floor_vertices):
                qx, qy, qz, qw = state[1]
                row = np.array([2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx * qx + qy * qy)])
                lowest = min(lowest, state[0][2] + float(np.min(vertices @ row)))
            return lowest - self.floor_z
        finally:
            self.panda.restore_joints(saved)

    def _link_below_floor(self) -> int | None:
        """The first link whose collision mesh comes within ``margin`` of the table plane, if any."""
        if self.floor_z is None:
            return None
        limit = self.floor_z + self.margin
        states = p.getLinkStates(self.panda.body, self._floor_links, computeForwardKinematics=True,
                                 physicsClientId=self.client)
        for link, state, vertices, reach in zip(self._floor_links, states, self._floor_vertices, self._floor_reach):
            z = state[0][2]
            if z - reach > limit:
                continue
            qx, qy, qz, qw = state[1]
            # third row of the link's rotation matrix: world z of its local axes
            row = np.array([2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx * qx + qy * qy)])
            if z + float(np.min(vertices @ row)) < limit:
                return link
        return None

    # ---- planning ---------------------------------------------------------------------------
    def plan(self, q_start, q_goal, attached: Attached = None) -> PlanResult:
        """RRTConnect from ``q_start`` to ``q_goal``, simplified, interpolated to ``resolution``."""
        started = time.perf_counter()
        q_start, q_goal = np.asarray(q_start, dtype=float), np.asarray(q_goal, dtype=float)
        # the simulated joints' limits are soft: an arm pushed against one (a blocked carry, a retreat)
        # rests a little beyond it, and the motion back from there is what is asked for
        beyond = np.maximum(self.panda.lower - q_start, q_start - self.panda.upper)
        if np.all(beyond <= START_LIMIT_SLACK):
            q_start = np.clip(q_start, self.panda.lower, self.panda.upper)
        for name, q in (("start", q_start), ("goal", q_goal)):
            reason = self.why_invalid(q, attached)
            if reason:
                return PlanResult(None, time.perf_counter() - started, f"{name} invalid: {reason}")
        state_id = p.saveState(physicsClientId=self.client)
        try:
            path, reason = self._straight_line(q_start, q_goal, attached), ""
            if path is None:
                path, reason = self._solve(q_start, q_goal, attached)
        finally:
            p.restoreState(stateId=state_id, physicsClientId=self.client)
            p.removeState(state_id, physicsClientId=self.client)
        return PlanResult(path, time.perf_counter() - started, reason)

    def _solve(self, q_start, q_goal, attached):
        space = ob.RealVectorStateSpace(len(q_start))
        bounds = ob.RealVectorBounds(len(q_start))
        for i, (low, high) in enumerate(zip(self.panda.lower, self.panda.upper)):
            bounds.setLow(i, float(low))
            bounds.setHigh(i, float(high))
        space.setBounds(bounds)
        setup = og.SimpleSetup(space)
        dimension = len(q_start)
        setup.setStateValidityChecker(
            lambda state: not self._check(np.array([state[i] for i in range(dimension)]), attached, set()))
        information = setup.getSpaceInformation()
        information.setStateValidityCheckingResolution(self.resolution / space.getMaximumExtent())
        start, goal = space.allocState(), space.allocState()
        for i in range(dimension):
            start[i], goal[i] = float(q_start[i]), float(q_goal[i])
        setup.setStartAndGoalStates(start, goal)
        setup.setPlanner(og.RRTConnect(information))
        setup.solve(self.timeout_s)
        if not setup.haveExactSolutionPath():
            return None, f"no path found within {self.timeout_s:.1f} s"
        setup.simplifySolution(self.simplify_time_s)
        solution = setup.getSolutionPath()
        waypoints = [np.array([s[i] for i in range(dimension)]) for s in solution.getStates()]
        waypoints[0], waypoints[-1] = q_start.copy(), q_goal.copy()
        path = self._densify(waypoints)
        for q in path:  # the interpolated states are not the ones OMPL checked
            if self._check(q, attached, set()):
                return None, "interpolated path touches an obstacle"
        return path, ""

    def _straight_line(self, q_start, q_goal, attached):
        """The direct joint-space segment when it is free: most approach/retreat queries are."""
        path = self._densify([q_start, q_goal])
        if any(self._check(q, attached, set()) for q in path[1:-1]):
            return None
        return path

    def _densify(self, waypoints: list[np.ndarray]) -> list[np.ndarray]:
        path = [waypoints[0]]
        for a, b in zip(waypoints[:-1], waypoints[1:]):
            count = max(1, int(np.ceil(np.linalg.norm(b - a) / self.resolution)))
            path += [a + (b - a) * (k / count) for k in range(1, count + 1)]
        return path

    def ik_solutions(self, tcp_pose7, q_seed, attached: Attached = None, *,
                     attempts: int = 10) -> Iterator[np.ndarray]:
        """Distinct collision-free IK solutions, lazily: the one nearest ``q_seed`` first, then
        from random seeds (callers usually stop at the first goal that connects)."""
        found: list[np.ndarray] = []
        seeds = itertools.chain([np.asarray(q_seed, dtype=float)], (
            self.rng.uniform(self.panda.lower, self.panda.upper) for _ in range(attempts - 1)))
        for seed in seeds:
            q = self.panda.ik(tcp_pose7, seed, restarts=0)
            if q is None or not self.is_valid(q, attached):
                continue
            if all(np.max(np.abs(q - other)) > 0.1 for other in found):
                found.append(q)
                yield q

    def plan_to_pose(self, q_start, tcp_pose7, attached: Attached = None, *,
                     max_goals: int = 3) -> PlanResult:
        """IK goals (several seeds, nearest first), then ``plan`` to the first one that connects."""
        started = time.perf_counter()
        reasons = []
        for goal in itertools.islice(self.ik_solutions(tcp_pose7, q_start, attached), max_goals):
            result = self.plan(q_start, goal, attached)
            if result.ok:
                return PlanResult(result.path, time.perf_counter() - started, "")
            reasons.append(result.reason)
        if not reasons:
            return PlanResult(None, time.perf_counter() - started, "no collision-free IK solution")
        return PlanResult(None, time.perf_counter() - started, "; ".join(sorted(set(reasons))))

    def cartesian_path(self, q_start, tcp_poses: list, attached: Attached = None,
                       max_joint_step: float = 0.05, *, ignore: Iterable[int] = (),
                       step_m: float = 0.005, step_rad: float = 0.05,
                       moving: Iterable[tuple[int, int | None]] = ()) -> tuple[list | None, float]:
        """Straight TCP lines from ``q_start``'s TCP through ``tcp_poses``.

        Each segment is cut into steps of at most ``step_m`` / ``step_rad``; each step's IK is seeded
        by the previous one. A waypoint is feasible when every step up to it has an IK solution, a
        joint jump below ``max_joint_step`` and no collision (``ignore`` lists bodies the gripper
        may touch, e.g. the cabinet whose handle is pulled; the rest of the arm must stay clear of
        them). Returns (joint path or None, fraction of waypoints reached before the first
        infeasible step).
        """
        if not tcp_poses:
            return [np.asarray(q_start, dtype=float)], 1.0
        ignore, moving = set(ignore), set(moving)
        q = np.asarray(q_start, dtype=float)
        pose = self.panda.tcp_pose_at(q)
        path, feasible = [q], 0
        for target in (np.asarray(t, dtype=float) for t in tcp_poses):
            segment = self._segment_joints(q, pose, target, attached, max_joint_step, ignore,
                                           step_m, step_rad, moving)
            if segment is None:
                break
            path += segment
            q, pose, feasible = segment[-1], target, feasible + 1
        fraction = feasible / len(tcp_poses)
        return (path if feasible == len(tcp_poses) else None), fraction

    def _segment_joints(self, q, pose_from, pose_to, attached, max_joint_step, ignore, step_m, step_rad,
                        moving=frozenset()):
        distance = float(np.linalg.norm(pose_to[:3] - pose_from[:3]))
        angle = rotation_angle(pose_to_matrix(pose_from), pose_to_matrix(pose_to))
        count = max(1, int(np.ceil(max(distance / step_m, angle / step_rad))))
        out = []
        previous = pose_from
        for step_pose in interpolate_poses(np.stack([pose_from, pose_to]), count + 1)[1:]:
            steps = self._ik_step(q, previous, step_pose, max_joint_step, SUBDIVISIONS)
            if steps is None:
                return None
            for q_next in steps:
                if not self.is_valid(q_next, attached, ignore=ignore, moving=moving):
                    return None
            out += steps
            q, previous = steps[-1], step_pose
        return out

    def _ik_step(self, q, pose_from, pose_to, max_joint_step: float, depth: int) -> list | None:
        """Joint configurations from ``q`` (at ``pose_from``) to ``pose_to``, each within
        ``max_joint_step`` of the last. A step that jumps further is halved (up to ``depth`` times):
        turning the hand about its own axis moves some joints further than the hand turns, and that
        shrinks with the step; a jump to another IK branch does not."""
        q_next = self.panda.ik(pose_to, q, restarts=0)
        if q_next is not None and np.max(np.abs(q_next - q)) <= max_joint_step:
            return [q_next]
        if depth <= 0:
            return None
        middle = interpolate_poses(np.stack([pose_from, pose_to]), 3)[1]
        first = self._ik_step(q, pose_from, middle, max_joint_step, depth - 1)
        if first is None:
            return None
        second = self._ik_step(first[-1], middle, pose_to, max_joint_step, depth - 1)
        return None if second is None else first + second
