"""The Franka Panda arm in PyBullet: loading, forward kinematics and accurate inverse kinematics.

The TCP is the URDF link ``panda_grasptarget`` (between the fingertip pads). Its frame already follows
the project convention: +z is the approach direction, +y the finger-closing axis.
"""

from __future__ import annotations

import numpy as np
import pybullet as p
import pybullet_data
from scipy.spatial.transform import Rotation


ARM_JOINTS = 7
# TCP pointing straight down (q6 = q2 - q4), ~0.37 m in front of the base and ~0.42 m above the table;
# fingers closing along world y.
HOME = (0.0, -0.6, 0.0, -2.4, 0.0, 1.8, 0.785)
MAX_GRIPPER_WIDTH = 0.08
FINGER_FRICTION = 1.5
_DAMPING = 0.05     # DLS damping: bounded steps near singularities
_MAX_IK_STEP = 0.3  # rad per DLS iteration

_TCP_LINK_NAME = "panda_grasptarget"
_FINGER_JOINT_NAMES = ("panda_finger_joint1", "panda_finger_joint2")


class Panda:
    """A fixed-base Panda in one PyBullet client.

    Physics self-collision is off (the planner checks non-adjacent self-collision itself), which keeps
    the always-touching adjacent links and the finger pair from fighting the solver.
    """

    def __init__(self, client: int, base_pose=(0, 0, 0, 0, 0, 0, 1)):
        self.client = client
        base_pose = np.asarray(base_pose, dtype=float)
        self.body: int = p.loadURDF(
            f"{pybullet_data.getDataPath()}/franka_panda/panda.urdf",
            basePosition=base_pose[:3].tolist(),
            baseOrientation=base_pose[3:7].tolist(),
            useFixedBase=True,
            physicsClientId=client,
        )
        names: dict[str, int] = {}
        link_names: dict[str, int] = {}
        movable: list[int] = []
        for joint in range(p.getNumJoints(self.body, physicsClientId=client)):
            info = p.getJointInfo(self.body, joint, physicsClientId=client)
            names[info[1].decode()] = joint
            link_names[info[12].decode()] = joint
            if info[2] in (p.JOINT_REVOLUTE, p.JOINT_PRISMATIC):
                movable.append(joint)
        self.arm_joints: list[int] = [names[f"panda_joint{i + 1}"] for i in range(ARM_JOINTS)]
        self.finger_joints: list[int] = [names[n] for n in _FINGER_JOINT_NAMES]
        self.movable_joints: list[int] = movable  # the order calculateJacobian expects
        self.tcp_link: int = link_names[_TCP_LINK_NAME]
        self.hand_link: int = link_names["panda_hand"]
        infos = [p.getJointInfo(self.body, j, physicsClientId=client) for j in self.arm_joints]
        self.lower: np.ndarray = np.array([i[8] for i in infos])
        self.upper: np.ndarray = np.array([i[9] for i in infos])
        self.max_force: np.ndarray = np.array([i[10] for i in infos])
        self.max_velocity: np.ndarray = np.array([i[11] for i in infos])
        self._arm_index = [movable.index(j) for j in self.arm_joints]
        for finger in self.finger_joints:
            p.changeDynamics(
                self.body, finger, lateralFriction=FINGER_FRICTION, spinningFriction=0.01,
                rollingFriction=0.0001, frictionAnchor=True, physicsClientId=client,
            )
        # The URDF's <mimic> is ignored by PyBullet; without this gear the two finger motors let a held
        # object drift along the finger axis (measured 5 mm per transfer).
        gear = p.createConstraint(self.body, self.finger_joints[0], self.body, self.finger_joints[1],
                                  p.JOINT_GEAR, [1, 0, 0], [0, 0, 0], [0, 0, 0], physicsClientId=client)
        p.changeConstraint(gear, gearRatio=-1, erp=0.1, maxForce=50, physicsClientId=client)
        self.reset()

    # ---- state -------------------------------------------------------------------------------
    def reset(self, q=HOME, gripper_width: float = MAX_GRIPPER_WIDTH) -> None:
        """Teleport the arm and fingers (no physics, zero velocity)."""
        self.set_q(q)
        half = float(np.clip(gripper_width, 0.0, MAX_GRIPPER_WIDTH)) / 2.0
        for finger in self.finger_joints:
            p.resetJointState(self.body, finger, half, 0.0, physicsClientId=self.client)

    def q(self) -> np.ndarray:
        states = p.getJointStates(self.body, self.arm_joints, physicsClientId=self.client)
        return np.array([s[0] for s in states])

    def gripper_width(self) -> float:
        states = p.getJointStates(self.body, self.finger_joints, physicsClientId=self.client)
        return float(sum(s[0] for s in states))

    def tcp_pose(self) -> np.ndarray:
        state = p.getLinkState(self.body, self.tcp_link, computeForwardKinematics=True,
                               physicsClientId=self.client)
        return np.concatenate([state[4], state[5]])

    def tcp_pose_at(self, q) -> np.ndarray:
        """TCP pose for arm joints ``q``; the simulation state is left untouched."""
        saved = self.save_joints()
        try:
            self.set_q(q)
            return self.tcp_pose()
        finally:
            self.restore_joints(saved)

    # ---- inverse kinematics ----------------------------------------------------------------------
    def ik(self, tcp_pose7, q_seed=None, *, tol_pos: float = 0.005, tol_rot: float = 0.05,
           restarts: int = 5, rng: np.random.Generator | None = None,
           max_iterations: int = 100) -> np.ndarray | None:
        """Arm joints putting the TCP at ``tcp_pose7`` within tolerance, or None.

        Starts from ``q_seed`` (default: the current joints), so a solution near the seed is
        preferred, then tries up to ``restarts`` random seeds. Each attempt runs damped least squares
        on PyBullet's Jacobian with true FK after every step, so the tolerance check is exact.
        (PyBullet's ``calculateInverseKinematics`` with limits stalled on ~15% of reachable poses
        here; DLS with clamping reached 99%.) The simulation state is restored before returning.
        """
        target = np.asarray(tcp_pose7, dtype=float)
        target_rotation = Rotation.from_quat(target[3:7])
        rng = rng if rng is not None else np.random.default_rng(0)
        saved = self.save_joints()
        try:
            first = self.q() if q_seed is None else np.asarray(q_seed, dtype=float)
            for attempt in range(restarts + 1):
                seed = first if attempt == 0 else rng.uniform(self.lower, self.upper)
                q = self._solve_from(seed, target, target_rotation, tol_pos, tol_rot, max_iterations)
                if q is not None:
                    return q
            return None
        finally:
            self.restore_joints(saved)

    def _solve_from(self, seed, target, target_rotation, tol_pos, tol_rot, max_iterations):
        """Damped least squares from ``seed``, clamped to the joint limits."""
        q = np.clip(seed, self.lower, self.upper)
        zeros = [0.0] * len(self.movable_joints)
        pos_error = rot_error = np.inf
        for _ in range(max_iterations):
            self.set_q(q)
            state = p.getLinkState(self.body, self.tcp_link, computeForwardKinematics=True,
                                   physicsClientId=self.client)
            position_delta = target[:3] - np.asarray(state[4])
            rotation_delta = (target_rotation * Rotation.from_quat(state[5]).inv()).as_rotvec()
            pos_error = float(np.linalg.norm(position_delta))
            rot_error = float(np.linalg.norm(rotation_delta))
            # iterate past the tolerance so accepted solutions sit comfortably inside it
            if pos_error <= 0.2 * tol_pos and rot_error <= 0.2 * tol_rot:
                return q
            joints = [s[0] for s in p.getJointStates(self.body, self.movable_joints,
                                                     physicsClientId=self.client)]
            linear, angular = p.calculateJacobian(self.body, self.tcp_link, [0.0, 0.0, 0.0], joints,
                                                  zeros, zeros, physicsClientId=self.client)
            jacobian = np.vstack([np.asarray(linear)[:, self._arm_index],
                                  np.asarray(angular)[:, self._arm_index]])
            error = np.concatenate([position_delta, rotation_delta])
            step = jacobian.T @ np.linalg.solve(jacobian @ jacobian.T + _DAMPING**2 * np.eye(6), error)
            largest = float(np.max(np.abs(step)))
            if largest > _MAX_IK_STEP:
                step *= _MAX_IK_STEP / largest
            q = np.clip(q + step, self.lower, self.upper)
        if pos_error <= tol_pos and rot_error <= tol_rot:
            return q
        return None

    # ---- joint state -------------------------------------------------------------------------------
    def set_q(self, q) -> None:
        """Teleport the arm joints only (zero velocity); fingers untouched."""
        for joint, value in zip(self.arm_joints, q):
            p.resetJointState(self.body, joint, float(value), 0.0, physicsClientId=self.client)

    def save_joints(self) -> list[tuple[float, float]]:
        """(position, velocity) of every movable joint, for ``restore_joints``."""
        states = p.getJointStates(self.body, self.movable_joints, physicsClientId=self.client)
        return [(s[0], s[1]) for s in states]

    def restore_joints(self, saved) -> None:
        for joint, (position, velocity) in zip(self.movable_joints, saved):
            p.resetJointState(self.body, joint, position, velocity, physicsClientId=self.client)
