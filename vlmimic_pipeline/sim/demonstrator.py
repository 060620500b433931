"""Kinematic execution of a waypoint plan with the floating gripper, frame by frame."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterator

import numpy as np
import pybullet as p
from scipy.spatial.transform import Rotation, Slerp

from vlmimic_pipeline.geometry import invert, matrix_to_pose, pose_to_matrix
from vlmimic_pipeline.sim.objects import OBJECTS
from vlmimic_pipeline.sim.tasks.base import Scene, Waypoint, object_pose
from vlmimic_pipeline.sim.world import TIME_STEP_S, World

FINGER_JOINTS = ("finger_joint_left", "finger_joint_right")
FINGER_TRAVEL_M = 0.04


@dataclass
class DemoFrame:
    """World state after one video frame of the demonstration."""

    index: int
    time_s: float
    tcp_pose: np.ndarray                # TCP pose7 in world
    opening: float                      # finger opening, m
    attached: str | None                # label of the held object
    object_poses: dict[str, np.ndarray] = field(default_factory=dict)


class FloatingGripper:
    """The demonstrator's kinematic gripper: set its TCP pose and finger opening directly."""

    def __init__(self, world: World, label: str = "gripper", pose7=None):
        self.world = world
        spec = OBJECTS["gripper"]
        self.urdf = str(spec.path)
        start = [0.3, 0.0, 0.6, 1.0, 0.0, 0.0, 0.0] if pose7 is None else pose7
        self.body = world.load_object(label, spec.path, start, fixed=True)
        self.instance = world.set_instance(self.body, label)
        # The root link is the palm; the TCP is a fixed child.
        self.T_palm_tcp = invert(pose_to_matrix(world.body_pose(self.body))) @ pose_to_matrix(
            world.link_pose(self.body, "tcp"))
        self.set_tcp_pose(start if pose7 is not None else world.link_pose(self.body, "tcp"))

    def set_tcp_pose(self, pose7) -> None:
        self.world.set_body_pose(self.body, matrix_to_pose(pose_to_matrix(pose7) @ invert(self.T_palm_tcp)))

    def tcp_pose(self) -> np.ndarray:
        return self.world.link_pose(self.body, "tcp")

    def set_opening(self, width_m: float) -> None:
        finger = float(np.clip(width_m / 2.0, 0.0, FINGER_TRAVEL_M))
        for joint in FINGER_JOINTS:
            self.world.set_joint_position(self.body, joint, finger)
            # Hold the fingers there while physics runs (after a release), against gravity.
            p.setJointMotorControl2(self.body, self.world.joint_index(self.body, joint), p.POSITION_CONTROL,
                                    targetPosition=finger, force=20.0, physicsClientId=self.world.client)

    def opening(self) -> float:
        return sum(self.world.joint_position(self.body, joint) for joint in FINGER_JOINTS)


def min_jerk(s: float) -> float:
    s = min(max(s, 0.0), 1.0)
    return s ** 3 * (10.0 - 15.0 * s + 6.0 * s * s)


def _blend(pose_a, pose_b, s: float) -> np.ndarray:
    pose_a, pose_b = np.asarray(pose_a, dtype=float), np.asarray(pose_b, dtype=float)
    position = (1.0 - s) * pose_a[:3] + s * pose_b[:3]
    quat = Slerp([0.0, 1.0], Rotation.from_quat([pose_a[3:7], pose_b[3:7]]))([s]).as_quat()[0]
    return np.concatenate([position, quat])


def plan_duration(waypoints: list[Waypoint]) -> float:
    return float(sum(w.duration for w in waypoints[1:]))


def sample_plan(waypoints: list[Waypoint], t: float) -> tuple[np.ndarray, float, str | None]:
    """TCP pose, opening and held object at time ``t``; the first waypoint is the start state."""
    elapsed = 0.0
    for previous, current in zip(waypoints, waypoints[1:]):
        if t < elapsed + current.duration:
            s = min_jerk((t - elapsed) / current.duration)
            opening = (1.0 - s) * previous.opening + s * current.opening
            return _blend(previous.pose, current.pose, s), opening, previous.attach
        elapsed += current.duration
    last = waypoints[-1]
    return np.asarray(last.pose, dtype=float), last.opening, last.attach


def _prismatic_axis(world: World, body: int, joint: str, link: str) -> np.ndarray:
    """World direction in which the link moves when the joint value grows (finite difference)."""
    q = world.joint_position(body, joint)
    lower, upper = world.joint_limits(body, joint)
    delta = 1e-3 if q + 1e-3 <= upper else -1e-3
    before = world.link_pose(body, link)[:3]
    world.set_joint_position(body, joint, q + delta)
    after = world.link_pose(body, link)[:3]
    world.set_joint_position(body, joint, q)
    axis = (after - before) / delta
    return axis / np.linalg.norm(axis)


def _revolute_axis(world: World, body: int, joint: str, link: str) -> tuple[np.ndarray, np.ndarray]:
    """A point on the hinge line and the world axis about which the link turns when the joint value grows."""
    q = world.joint_position(body, joint)
    lower, upper = world.joint_limits(body, joint)
    delta = 1e-3 if q + 1e-3 <= upper else -1e-3
    before = world.link_pose(body, link)
    world.set_joint_position(body, joint, q + delta)
    after = world.link_pose(body, link)
    world.set_joint_position(body, joint, q)
    turn = Rotation.from_quat(after[3:7]) * Rotation.from_quat(before[3:7]).inv()
    axis = turn.as_rotvec() / delta
    # A URDF child link's frame is the joint frame, so its origin lies on the hinge line.
    return before[:3].copy(), axis / np.linalg.norm(axis)


@dataclass
class _JointGrip:
    """How a held articulated part is coupled to the TCP, fixed at the moment of the grasp."""

    body: int
    joint: str
    q0: float
    tcp0: np.ndarray            # TCP pose7 at the grasp
    axis: np.ndarray            # world direction of motion (prismatic) or rotation axis (revolute)
    pivot: np.ndarray | None = None   # a point on the hinge line (revolute only)

    @property
    def revolute(self) -> bool:
        return self.pivot is not None


def _grip_joint(world: World, scene: Scene, label: str, tcp_pose: np.ndarray) -> _JointGrip:
    body, joint = scene.joints[label]
    link = scene.parts[label][1]
    q0 = world.joint_position(body, joint)
    kind = p.getJointInfo(body, world.joint_index(body, joint), physicsClientId=world.client)[2]
    if kind == p.JOINT_PRISMATIC:
        return _JointGrip(body, joint, q0, tcp_pose.copy(), _prismatic_axis(world, body, joint, link))
    if kind != p.JOINT_REVOLUTE:
        raise ValueError(f"{label}: joint {joint!r} is neither prismatic nor revolute; the demonstrator cannot move it")
    pivot, axis = _revolute_axis(world, body, joint, link)
    radial = tcp_pose[:3] - pivot
    if np.linalg.norm(radial - axis * (radial @ axis)) < 0.01:
        raise ValueError(f"{label}: the grasp is on the hinge line of {joint!r}; a hinged part is moved from away from it")
    return _JointGrip(body, joint, q0, tcp_pose.copy(), axis, pivot)


def _hinge_angle(grip: _JointGrip, position) -> float:
    """Signed rotation about the hinge axis that takes the grasp position to ``position``."""
    def radial(point):
        v = np.asarray(point, dtype=float) - grip.pivot
        return v - grip.axis * (v @ grip.axis)

    r0, r = radial(grip.tcp0[:3]), radial(position)
    return float(np.arctan2(grip.axis @ np.cross(r0, r), r0 @ r))


def _drive_joint(world: World, grip: _JointGrip, tcp_pose: np.ndarray) -> np.ndarray:
    """Set the held part's joint from the planned TCP pose; returns the TCP pose the part allows.

    Prismatic: the joint moves by the TCP displacement along its axis and the TCP goes where planned.
    Revolute: the joint turns by the TCP position's rotation about the hinge since the grasp (clipped to
    the limits), and the TCP is carried on the circle about the hinge, as a real hinge constrains a
    hand, so the grasp stays rigid in the part's frame between the plan's (straight-line) waypoints.
    """
    lower, upper = world.joint_limits(grip.body, grip.joint)
    if not grip.revolute:
        world.set_joint_position(grip.body, grip.joint,
                                 float(np.clip(grip.q0 + (tcp_pose[:3] - grip.tcp0[:3]) @ grip.axis, lower, upper)))
        return tcp_pose
    q = float(np.clip(grip.q0 + _hinge_angle(grip, tcp_pose[:3]), lower, upper))
    world.set_joint_position(grip.body, grip.joint, q)
    turn = Rotation.from_rotvec(grip.axis * (q - grip.q0))
    position = grip.pivot + turn.apply(grip.tcp0[:3] - grip.pivot)
    quat = (turn * Rotation.from_quat(grip.tcp0[3:7])).as_quat()
    return np.concatenate([position, quat])


def run_demonstration(world: World, scene: Scene, waypoints: list[Waypoint], gripper: FloatingGripper, *,
                      fps: float = 15.0, settle_s: float = 0.4) -> Iterator[DemoFrame]:
    """Execute ``waypoints`` kinematically, yielding the world state at every video frame.

    A held free object follows the TCP rigidly; a held articulated part (``scene.joints``) follows it
    through its joint: a prismatic part moves by the TCP displacement along the joint axis, a revolute
    part turns by the TCP's rotation about the hinge (see `_drive_joint`). Physics runs only after the
    first release (or throughout when ``scene.dynamic``), so released objects settle.
    """
    steps_per_frame = max(1, int(round(1.0 / (fps * TIME_STEP_S))))
    frame_count = int(np.floor(plan_duration(waypoints) * fps)) + 1 + int(np.ceil(settle_s * fps))
    held: str | None = None
    T_tcp_object = None
    joint_grip: _JointGrip | None = None
    physics = scene.dynamic
    labels = list(scene.urdfs)
    for index in range(frame_count):
        t = index / fps
        tcp_pose, opening, attach = sample_plan(waypoints, t)
        if attach != held:
            if held is not None:
                _release(world, scene, held)
                physics = True
            held = attach
            if held is not None:
                if held in scene.joints:
                    joint_grip = _grip_joint(world, scene, held, tcp_pose)
                else:
                    T_tcp_object = invert(pose_to_matrix(tcp_pose)) @ pose_to_matrix(object_pose(world, scene, held))
        if held is not None and held in scene.joints:
            tcp_pose = _drive_joint(world, joint_grip, tcp_pose)
        gripper.set_tcp_pose(tcp_pose)
        gripper.set_opening(opening)
        if held is not None and held not in scene.joints:
            world.set_body_pose(scene.objects[held], matrix_to_pose(pose_to_matrix(tcp_pose) @ T_tcp_object))
            world.set_body_velocity(scene.objects[held])
        if physics:
            world.step(steps_per_frame)
        yield DemoFrame(index=index, time_s=t, tcp_pose=np.asarray(tcp_pose, dtype=float), opening=opening,
                        attached=held, object_poses={label: object_pose(world, scene, label) for label in labels})


def _release(world: World, scene: Scene, label: str) -> None:
    if label in scene.joints:
        body, joint = scene.joints[label]
        world.set_joint_position(body, joint, world.joint_position(body, joint), 0.0)
    else:
        world.set_body_velocity(scene.objects[label])
