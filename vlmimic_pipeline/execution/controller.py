"""Physics-stepped execution on the Panda: joint-path tracking, gripper open/grasp, short TCP lines.

Arm joints use POSITION_CONTROL at the URDF's torque limits; the commanded target moves along the
path at a bounded joint speed, so the tracking error stays small and a held object is not shaken
loose. The finger command persists across every call (including arm motions), which is what keeps
a grasp: the fingers keep squeezing towards closed with the grasp force.
"""

from __future__ import annotations

import numpy as np
import pybullet as p

from vlmimic_pipeline.geometry import interpolate_poses, pose_to_matrix, rotation_angle
from vlmimic_pipeline.sim.panda import MAX_GRIPPER_WIDTH, Panda

TIME_STEP = 1.0 / 240.0
ARM_SPEED = 1.0            # rad/s of the fastest joint at speed=1 (half the Panda's limit)
LINEAR_SPEED = 0.10        # m/s for move_tcp_linear
HELD_Q_RAD = 1e-3          # a path waypoint this close to the previous one repeats it: the arm holds
HOLD_STEPS = 60            # ... for a quarter of a second per repetition
POSITION_GAIN = 0.3
VELOCITY_GAIN = 1.0
FINGER_SPEED = 0.1         # m/s per finger
OPEN_FORCE = 40.0          # N per finger when opening / holding open
REACHED_TOLERANCE = 0.01   # rad, largest joint error at the end of a path
BLOCKED_TOLERANCE = 0.35   # rad: a larger tracking error means the arm is blocked


class Controller:
    """Steps the simulation while driving the Panda; ``steps_taken`` counts every physics step."""

    def __init__(self, client: int, panda: Panda, *, max_steps_per_waypoint: int = 240):
        self.client = client
        self.panda = panda
        self.max_steps_per_waypoint = max_steps_per_waypoint
        self.steps_taken = 0
        self._finger_target = panda.gripper_width() / 2.0
        self._finger_force = OPEN_FORCE
        self._command_arm(panda.q())
        self._command_fingers()

    # ---- arm ----------------------------------------------------------------------------------
    def follow(self, joint_path, *, speed: float = 1.0) -> bool:
        """Track ``joint_path`` (list of 7-vectors); True when the last configuration is reached."""
        if joint_path is None or len(joint_path) == 0:
            return False
        step = ARM_SPEED * speed * TIME_STEP
        current = self.panda.q()
        previous = None
        for waypoint in (np.asarray(q, dtype=float) for q in joint_path):
            if previous is not None and np.max(np.abs(waypoint - previous)) < HELD_Q_RAD:
                # a pose the path repeats is held there a while (a pour's hold), not passed in a step
                self.hold(HOLD_STEPS)
                continue
            previous = waypoint
            count = max(1, int(np.ceil(np.max(np.abs(waypoint - current)) / step)))
            for k in range(1, count + 1):
                target = current + (waypoint - current) * (k / count)
                self._command_arm(target, velocity=(waypoint - current) / (count * TIME_STEP))
                self._step()
                if np.max(np.abs(self.panda.q() - target)) > BLOCKED_TOLERANCE:
                    self._command_arm(self.panda.q())  # stop pushing into whatever blocks us
                    return False
            current = waypoint
        return self._settle(current)

    def move_tcp_linear(self, tcp_pose7, *, steps: int | None = None, speed: float = 1.0,
                        tol_pos: float = 0.01) -> bool:
        """Straight TCP line from the current pose (approach / retreat / pull); no collision check.

        ``steps`` IK waypoints (default: one per 5 mm or 0.05 rad), each seeded by the previous one.
        True when the TCP ends within ``tol_pos`` of the target.
        """
        target = np.asarray(tcp_pose7, dtype=float)
        start = self.panda.tcp_pose()
        distance = float(np.linalg.norm(target[:3] - start[:3]))
        angle = rotation_angle(pose_to_matrix(start), pose_to_matrix(target))
        if steps is None:
            steps = max(2, int(np.ceil(max(distance / 0.005, angle / 0.05))))
        q = self.panda.q()
        path = []
        for pose in interpolate_poses(np.stack([start, target]), steps + 1)[1:]:
            q = self.panda.ik(pose, q, restarts=0)
            if q is None:
                return False
            path.append(q)
        # slow enough that the line takes distance / LINEAR_SPEED seconds
        joint_travel = sum(np.max(np.abs(b - a)) for a, b in zip([self.panda.q()] + path[:-1], path))
        duration = max(distance / (LINEAR_SPEED * speed), 1e-3)
        if not self.follow(path, speed=min(speed, joint_travel / (ARM_SPEED * duration) + 1e-6)):
            return False
        return float(np.linalg.norm(self.panda.tcp_pose()[:3] - target[:3])) <= tol_pos

    # ---- gripper --------------------------------------------------------------------------------
    def open(self, width: float = MAX_GRIPPER_WIDTH) -> None:
        """Open to ``width`` (m) and keep it there."""
        self._finger_target = float(np.clip(width, 0.0, MAX_GRIPPER_WIDTH)) / 2.0
        self._finger_force = OPEN_FORCE
        self._command_fingers()
        for _ in range(self.max_steps_per_waypoint):
            self._step()
            if abs(self.panda.gripper_width() - 2 * self._finger_target) < 0.002:
                break

    def grasp(self, force: float = 60.0) -> float:
        """Close until blocked, then keep squeezing with ``force`` (N per finger); final width (m)."""
        self._finger_target = 0.0
        self._finger_force = float(force)
        self._command_fingers()
        previous, still = self.panda.gripper_width(), 0
        for _ in range(self.max_steps_per_waypoint):
            self._step()
            width = self.panda.gripper_width()
            still = still + 1 if abs(width - previous) < 1e-4 else 0
            previous = width
            if still >= 12 or width < 1e-3:
                break
        return self.panda.gripper_width()

    def hold(self, steps: int) -> None:
        """Step the simulation with the current commands (let things settle)."""
        for _ in range(steps):
            self._step()

    # ---- internals --------------------------------------------------------------------------------
    def _settle(self, goal: np.ndarray) -> bool:
        self._command_arm(goal)
        for _ in range(self.max_steps_per_waypoint):
            if np.max(np.abs(self.panda.q() - goal)) < REACHED_TOLERANCE:
                return True
            self._step()
        return bool(np.max(np.abs(self.panda.q() - goal)) < REACHED_TOLERANCE)

    def _command_arm(self, q, velocity=None) -> None:
        velocity = np.zeros(len(q)) if velocity is None else velocity
        for joint, position, speed, force, limit in zip(
                self.panda.arm_joints, q, velocity, self.panda.max_force, self.panda.max_velocity):
            p.setJointMotorControl2(
                self.panda.body, joint, p.POSITION_CONTROL, targetPosition=float(position),
                targetVelocity=float(speed), force=float(force), positionGain=POSITION_GAIN,
                velocityGain=VELOCITY_GAIN, maxVelocity=float(limit), physicsClientId=self.client,
            )

    def _command_fingers(self) -> None:
        for joint in self.panda.finger_joints:
            p.setJointMotorControl2(
                self.panda.body, joint, p.POSITION_CONTROL, targetPosition=self._finger_target,
                force=self._finger_force, maxVelocity=FINGER_SPEED, physicsClientId=self.client,
            )

    def _step(self) -> None:
        self._command_fingers()
        p.stepSimulation(physicsClientId=self.client)
        self.steps_taken += 1
