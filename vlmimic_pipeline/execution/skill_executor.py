"""Executing an adapted skill: grasp candidates in the learned region, object-centric trajectories
turned into end-effector trajectories, OMPL for free-space motion, the Panda for the rest.

The executor works from an observation of the scene (segmented RGB-D through the grounding
perception), not from object poses read out of the simulator. Collision checking uses the
simulator's geometry as the robot's world model.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass, field

import numpy as np
from pydantic import BaseModel

from vlmimic_pipeline.geometry import invert, matrix_to_pose, pose_to_matrix, rotation_angle
from vlmimic_pipeline.perception.objects import ObjectProperties
from vlmimic_pipeline.sim.panda import MAX_GRIPPER_WIDTH
from vlmimic_pipeline.skills.families import props_for
from vlmimic_pipeline.skills.sandbox import SandboxError, run_trajectory_code


class ExecutionConfig(BaseModel):
    grasp_samples: int = 12            # K grasp candidates drawn from the region
    pregrasp_offset_m: float = 0.10
    retreat_m: float = 0.08
    # where no candidate is wholly feasible, the best is executed (the paper's rule) if at least this much
    # is: a hinge swung 96 % of its demonstrated arc is open; half a carry leaves the object mid-air
    min_feasible_fraction: float = 0.95
    planning_timeout_s: float = 3.0
    pregrasp_solutions: int = 4        # IK branches of the pre-grasp scored per candidate
    pregrasp_ik_attempts: int = 12     # IK seeds (current joints, then random) tried to find them
    pregrasp_plans: int = 2            # fully feasible candidates tried when the pre-grasp has no path


@dataclass
class Candidate:
    T_object_tcp: np.ndarray
    pregrasp: np.ndarray          # pose7
    grasp: np.ndarray             # pose7
    trajectory: list[np.ndarray]  # TCP pose7 per waypoint
    fraction: float = 0.0
    q_pregrasp: np.ndarray | None = None       # the IK branch the fraction was scored on
    approach: list[np.ndarray] | None = None   # joint path pre-grasp -> grasp
    carry: list[np.ndarray] | None = None      # joint path along the trajectory (when fully feasible)

    @property
    def q_grasp(self) -> np.ndarray | None:
        return None if self.approach is None else self.approach[-1]


@dataclass
class StepReport:
    description: str
    ok: bool
    reason: str = ""
    candidates: int = 0
    best_fraction: float = 0.0
    planning_time_s: float = 0.0
    released_at: np.ndarray | None = None     # 4x4 world pose of what the fingers let go at the end


@dataclass
class ExecutionResult:
    ok: bool
    failure_reason: str
    planning_time_s: float
    steps: int
    reports: list[StepReport] = field(default_factory=list)


def slave_trajectory(code: str, slave: ObjectProperties, master: ObjectProperties) -> list[np.ndarray]:
    """Run the trajectory code (sandboxed) for this scene: the slave's poses in the master frame (4x4)."""
    pose_in_master = matrix_to_pose(invert(master.T_world_object) @ slave.T_world_object)
    props = props_for(pose_in_master, slave.extents, master.extents)
    return [pose_to_matrix(p) for p in run_trajectory_code(code, props)]


FLOOR_CLEARANCE_M = 0.003   # beyond the planner's margin: the fingers' clearance over the table at the grasp
MIN_DOWNWARD_APPROACH = 0.3  # |z| of an approach that comes down on the object (cos of 72 deg off vertical)
REST_TOLERANCE_M = 0.03     # a slave let go this close above a surface settles on it (a short drop)
EMPTY_GRASP_M = 0.002       # the fingers closed this far hold nothing
SHORTER_APPROACHES = (0.6, 0.35)   # shares of pregrasp_offset_m tried when the pre-grasp has no IK
RETREAT_STEPS = 8           # the retreat is checked in this many pieces; the valid prefix is taken
END_POSITION_TOLERANCE_M = 0.01    # a carry that ends with the TCP this close to its end pose is done
END_ANGLE_TOLERANCE_RAD = 0.05
# ... or this close across its direction of travel (and no farther than the above along it), turned
# this little: a part on its rail holds the hand where the rail is, not where the grasp put it
END_ACROSS_TOLERANCE_M = 0.02
END_ACROSS_ANGLE_RAD = 0.1


def rests_at_end(slave_in_master: np.ndarray, slave_extents, master_extents,
                 start_in_master: np.ndarray | None = None) -> bool:
    """Would the slave stay put if let go at the trajectory's end (4x4 pose in the master frame)?

    Yes when its bottom is at the master's top (placed on it) or at the master's bottom (set down on
    the surface the master stands on), or its centre is within the master's box (put in it, or a part
    of it, as a drawer or a door). A slave that started within the master's box and its height range
    (``start_in_master``; not on top of it, as anything set on a surface is) is a part of it, held by
    its joint wherever the motion leaves it: a drawer pulled out of its cabinet ends outside the
    cabinet's box and still stays. No when it is held up in free space, as a lifted cup: letting go
    there drops it, so the gripper keeps holding.
    """
    half_slave, half_master = np.asarray(slave_extents, float) / 2, np.asarray(master_extents, float) / 2
    centre = np.asarray(slave_in_master, float)[:3, 3]
    bottom = centre[2] - half_slave[2]
    on_surface = min(abs(bottom - half_master[2]), abs(bottom + half_master[2])) <= REST_TOLERANCE_M
    inside = bool(np.all(np.abs(centre) <= half_master + REST_TOLERANCE_M))
    part = False
    if start_in_master is not None:
        first = np.asarray(start_in_master, float)[:3, 3]
        part = bool(np.all(np.abs(first[:2]) <= half_master[:2] + REST_TOLERANCE_M) and abs(first[2]) < half_master[2])
    return bool(on_surface or inside or part)


def _tcp_poses(slave_in_master: list[np.ndarray], master: ObjectProperties,
               T_slave_tcp: np.ndarray) -> list[np.ndarray]:
    return [matrix_to_pose(master.T_world_object @ T @ T_slave_tcp) for T in slave_in_master]


def _offset(pose7: np.ndarray, distance: float) -> np.ndarray:
    """The pose moved back along its own approach axis (TCP +z) by ``distance``."""
    T = pose_to_matrix(pose7)
    T[:3, 3] -= T[:3, 2] * distance
    return matrix_to_pose(T)


def _flip_about_approach(T: np.ndarray) -> np.ndarray:
    """The same parallel-jaw grasp with the fingers swapped (rotated 180° about the approach)."""
    return T @ np.diag([-1.0, -1.0, 1.0, 1.0])


FACE_ALIGNED_APPROACH_DEG = 15.0   # an approach this near a box axis is square to a face ...
SPANS_BOX_SHARE = 0.2              # ... and an opening within this share (+5 mm) of the box across it spans it


def _across_faces(T_object_tcp: np.ndarray, extents, width_m: float) -> np.ndarray:
    """The grasp turned about its approach until the fingers close along the box axis nearest its
    closing axis, where they hold the box itself across two faces: the approach is square to a face
    and the demonstrated opening spans the box along that axis. Else (a knob, a handle, a rim: a part
    with its own turn) it is left as it is.

    Parallel fingers hold a box across two faces; turned off them, they close on two edges and the
    box pivots on the pads as they open. The demonstrated closing axis says which pair of faces, not
    the angle: in the object frame it carries the frame's yaw error (a cube's perceived yaw is one
    of four and tracks drift on it), and a region fitted over demos that took different pairs of a
    cube's faces has its mean between them."""
    R = np.asarray(T_object_tcp, float)[:3, :3]
    approach, closing = R[:, 2], R[:, 1]
    along = int(np.argmax(np.abs(approach)))
    if abs(approach[along]) < np.cos(np.radians(FACE_ALIGNED_APPROACH_DEG)):
        return T_object_tcp
    across = max((i for i in range(3) if i != along), key=lambda i: abs(closing[i]))
    extent = float(np.asarray(extents, float)[across])
    if abs(width_m - extent) > SPANS_BOX_SHARE * extent + 0.005:
        return T_object_tcp
    axis = np.eye(3)[across] - approach * approach[across]
    axis *= np.sign(axis @ closing) / np.linalg.norm(axis)
    out = np.array(T_object_tcp, float)
    out[:3, :3] = np.stack([np.cross(axis, approach), axis, approach], axis=1)
    return out


class SkillExecutor:
    """Runs grasp + manipulation step pairs of an adapted skill with a Panda in a PyBullet world."""

    def __init__(self, panda, planner, controller, config: ExecutionConfig, rng: np.random.Generator):
        self.panda, self.planner, self.controller = panda, planner, controller
        self.config, self.rng = config, rng
        self.release_at_end = True      # of the last step `candidates` was asked for (see rests_at_end)

    def candidates(self, region, code: str, slave: ObjectProperties, master: ObjectProperties) -> list[Candidate]:
        out = []
        # the object-centric trajectory does not depend on the grasp: one sandbox run per step
        slave_in_master = slave_trajectory(code, slave, master)
        self.release_at_end = rests_at_end(slave_in_master[-1], slave.extents, master.extents, slave_in_master[0])
        opening = (region.width_low + region.width_high) / 2
        for T_object_tcp in region.sample(slave.extents, self.rng, self.config.grasp_samples):
            T_object_tcp = self._clear_of_floor(slave, _across_faces(T_object_tcp, slave.extents, opening))
            for T in (T_object_tcp, _flip_about_approach(T_object_tcp)):
                grasp = matrix_to_pose(slave.T_world_object @ T)
                trajectory = _tcp_poses(slave_in_master, master, T)
                out.append(Candidate(T, _offset(grasp, self.config.pregrasp_offset_m), grasp, trajectory))
        return out

    def _clear_of_floor(self, slave: ObjectProperties, T_object_tcp: np.ndarray) -> np.ndarray:
        """The grasp backed off along its approach until the fingers stay clear of the table.

        A demonstrator's hand may grasp a flat object (a knife handle) with its fingertips a few mm off
        the table; the robot's planner keeps a margin from it, so such a grasp has no valid IK. Only a
        downward approach is backed off, and only by what the clearance lacks.
        """
        T_world_tcp = slave.T_world_object @ T_object_tcp
        down = -float(T_world_tcp[2, 2])
        if down < MIN_DOWNWARD_APPROACH or getattr(self.planner, "floor_z", None) is None:
            return T_object_tcp
        q = self.panda.ik(matrix_to_pose(T_world_tcp), self.panda.q(), restarts=3)
        if q is None:
            return T_object_tcp
        lacking = self.planner.margin + FLOOR_CLEARANCE_M - self.planner.floor_clearance(q)
        if lacking <= 0:
            return T_object_tcp
        backed = np.array(T_object_tcp, float)
        backed[:3, 3] -= backed[:3, 2] * (lacking / down)
        return backed

    def score(self, candidate: Candidate, ignore: set[int], moving=frozenset()) -> None:
        """Feasible fraction of pre-grasp, approach and trajectory (IK, limits, collisions).

        A pose has many IK branches and the trajectory's feasibility depends on the one the arm starts
        in (a horizontal pull towards the base folds the elbow), so a few pre-grasp branches are scored
        and the best is kept with its joint paths, which execution then follows.
        """
        candidate.fraction = 0.0
        solutions = self.planner.ik_solutions(candidate.pregrasp, self.panda.q(),
                                              attempts=self.config.pregrasp_ik_attempts)
        first = next(solutions, None)
        if first is None:
            # out of reach or folding the arm onto itself (a handle pulled out close to the base):
            # a shorter approach along the same line keeps the grasp
            for share in SHORTER_APPROACHES:
                pregrasp = _offset(candidate.grasp, self.config.pregrasp_offset_m * share)
                solutions = self.planner.ik_solutions(pregrasp, self.panda.q(),
                                                      attempts=self.config.pregrasp_ik_attempts)
                first = next(solutions, None)
                if first is not None:
                    candidate.pregrasp = pregrasp
                    break
        if first is None:
            return
        for q_pregrasp in itertools.islice(itertools.chain([first], solutions), self.config.pregrasp_solutions):
            approach, _ = self.planner.cartesian_path(q_pregrasp, [candidate.grasp], ignore=ignore)
            carry, fraction = None, 0.1          # the pre-grasp alone is reachable
            if approach is not None:
                carry, trajectory_fraction = self.planner.cartesian_path(approach[-1], candidate.trajectory,
                                                                         ignore=ignore, moving=moving)
                fraction = 0.2 + 0.8 * trajectory_fraction
            if fraction > candidate.fraction:
                candidate.fraction, candidate.q_pregrasp = fraction, q_pregrasp
                candidate.approach, candidate.carry = approach, carry
            if fraction >= 1.0:
                return

    def _select(self, candidates: list[Candidate], ignore: set[int], moving=frozenset()):
        """Score candidates in order; the first fully feasible one whose pre-grasp the planner connects
        to wins (else the best-scored one, if ``min_feasible_fraction`` admits it).

        Returns (candidate or None, PlanResult or None, failure reason).
        """
        plans_tried, plan_reasons = 0, []
        for candidate in candidates:
            self.score(candidate, ignore, moving)
            if candidate.fraction < 1.0:
                continue
            # plan to the scored branch itself: another IK solution of the same pose may not admit
            # the approach or the trajectory
            plan = self.planner.plan(self.panda.q(), candidate.q_pregrasp)
            if plan.ok:
                return candidate, plan, ""
            plan_reasons.append(plan.reason)
            plans_tried += 1
            if plans_tried >= self.config.pregrasp_plans:
                break
        if plan_reasons:
            return None, None, f"no path to the pre-grasp: {'; '.join(sorted(set(plan_reasons)))}"
        best = max(candidates, key=lambda c: c.fraction)
        if best.fraction < self.config.min_feasible_fraction or best.approach is None:
            return None, None, f"no feasible candidate (best fraction {best.fraction:.2f})"
        plan = self.planner.plan(self.panda.q(), best.q_pregrasp)
        if not plan.ok:
            return None, None, f"no path to the pre-grasp: {plan.reason}"
        return best, plan, ""

    def run_pair(self, description: str, region, code: str, slave: ObjectProperties, master: ObjectProperties,
                 ignore: set[int], moving=frozenset(), touch: bool = False) -> StepReport:
        """Grasp ``slave`` inside ``region`` and move it along ``code``'s trajectory relative to
        ``master``. ``ignore``: bodies the gripper may touch; ``moving``: (body, link) pairs that move
        with the slave during the carry (its own links, what lies in it), no obstacle then. With
        ``touch`` nothing is held (a press, a reach): the fingers take the region's opening before the
        approach instead of closing at the object, and stay where the trajectory ends, as the
        demonstrated hand did."""
        started = time.perf_counter()
        try:
            candidates = self.candidates(region, code, slave, master)
        except SandboxError as error:
            return StepReport(description, False, f"trajectory code refused: {error.reason}")
        best, plan, reason = self._select(candidates, ignore, moving)
        report = StepReport(description, False, candidates=len(candidates),
                            best_fraction=max(c.fraction for c in candidates),
                            planning_time_s=time.perf_counter() - started)
        if best is None:
            report.reason = reason
            return report
        self.controller.open(region.width_high if touch else MAX_GRIPPER_WIDTH)
        if not self.controller.follow(plan.path):
            report.reason = "did not reach the pre-grasp"
            return report
        if not self.controller.follow(best.approach, speed=0.5):
            report.reason = "approach to the grasp failed"
            return report
        if not touch and self.controller.grasp() < EMPTY_GRASP_M:
            report.reason = "grasp closed on nothing"
            return report
        # re-plan from the actual grasp (contact may have shifted the hand); the scored path from the
        # planned grasp, a few mm away, is the fallback
        carry, fraction = self.planner.cartesian_path(self.panda.q(), best.trajectory, ignore=ignore, moving=moving)
        if carry is None and best.carry is not None:
            carry = best.carry
        if carry is None:
            # execute the feasible prefix
            reachable = best.trajectory[:int(fraction * len(best.trajectory))]
            carry, _ = self.planner.cartesian_path(self.panda.q(), reachable, ignore=ignore, moving=moving)
            report.reason = f"trajectory only {fraction:.0%} feasible from the actual grasp"
        if carry is None or not (self.controller.follow(carry, speed=0.5) or self._at(carry[-1], carry[0])):
            report.reason = report.reason or "lost track of the trajectory"
            return report
        if not touch and self.panda.gripper_width() < EMPTY_GRASP_M:
            # the fingers met: what they held fell out on the way (a grasp on an edge or a corner)
            report.reason = "the object slipped out of the grasp during the carry"
            return report
        if self.release_at_end and not touch:
            # where the held object is as the fingers open: the robot knows where it put it down
            report.released_at = pose_to_matrix(self.panda.tcp_pose()) @ invert(best.T_object_tcp)
            self.controller.open()
            self.retreat(ignore)
        report.ok = not report.reason
        return report

    def _at(self, q_end, q_start=None) -> bool:
        """Whether the TCP is where ``q_end`` puts it, though the arm did not settle into ``q_end``
        itself: a part held on its joint (a drawer pulled out 15 cm) loads the wrist, which then stays
        a little beyond the controller's joint tolerance (0.012 rad for 0.01) with the hand in place;
        or the part met its stop just short of the end (a drawer whose travel is a few mm shorter than
        the demonstrated pull: the hand stopped 6 mm short, the drawer fully out).

        With the carry's start ``q_start``, a TCP that got as far along the carry's direction but stands
        up to END_ACROSS_TOLERANCE_M beside its end is there too: a drawer pushed shut from a grasp 1.3 cm
        above its handle's middle drew the hand down to the handle on the way, and it stopped 1.2 cm
        below the planned end, the drawer closed."""
        here, end = pose_to_matrix(self.panda.tcp_pose()), pose_to_matrix(self.panda.tcp_pose_at(q_end))
        offset, angle = end[:3, 3] - here[:3, 3], rotation_angle(here, end)
        if np.linalg.norm(offset) <= END_POSITION_TOLERANCE_M and angle <= END_ANGLE_TOLERANCE_RAD:
            return True
        if q_start is None:
            return False
        travel = end[:3, 3] - pose_to_matrix(self.panda.tcp_pose_at(q_start))[:3, 3]
        length = float(np.linalg.norm(travel))
        if length < END_ACROSS_TOLERANCE_M:
            return False
        along = float(offset @ travel) / length
        across = float(np.linalg.norm(offset - along * travel / length))
        return bool(along <= END_POSITION_TOLERANCE_M and across <= END_ACROSS_TOLERANCE_M
                    and angle <= END_ACROSS_ANGLE_RAD)

    def retreat(self, ignore: set[int]) -> None:
        """Back off along the approach by up to ``retreat_m``, as far as the planner finds the line
        valid: near the robot's base a straight retreat can fold the arm onto itself or into its joint
        limits, a start no later motion can be planned from."""
        start = self.panda.tcp_pose()
        line = [_offset(start, d) for d in np.linspace(0.0, self.config.retreat_m, RETREAT_STEPS + 1)[1:]]
        _, fraction = self.planner.cartesian_path(self.panda.q(), line, ignore=ignore)
        reachable = line[:int(round(fraction * len(line)))]
        if reachable:
            self.controller.move_tcp_linear(reachable[-1])
