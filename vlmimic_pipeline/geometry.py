"""Rigid-body helpers shared by every stage.

Poses travel as 7-vectors ``[x, y, z, qx, qy, qz, qw]`` (the artifact convention of DESIGN §4.2)
and are composed as 4x4 homogeneous matrices. Quaternions are xyzw, as in PyBullet and foxglove.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp


def pose_to_matrix(pose) -> np.ndarray:
    """7-vector ``[x, y, z, qx, qy, qz, qw]`` -> 4x4 matrix."""
    pose = np.asarray(pose, dtype=float)
    out = np.eye(4)
    out[:3, :3] = Rotation.from_quat(pose[3:7]).as_matrix()
    out[:3, 3] = pose[:3]
    return out


def matrix_to_pose(matrix) -> np.ndarray:
    """4x4 matrix -> 7-vector with a unit quaternion whose w is non-negative."""
    matrix = np.asarray(matrix, dtype=float)
    quat = Rotation.from_matrix(matrix[:3, :3]).as_quat()
    if quat[3] < 0:
        quat = -quat
    return np.concatenate([matrix[:3, 3], quat])


def make_matrix(rotation=None, translation=None) -> np.ndarray:
    out = np.eye(4)
    if rotation is not None:
        out[:3, :3] = rotation
    if translation is not None:
        out[:3, 3] = translation
    return out


def invert(matrix) -> np.ndarray:
    matrix = np.asarray(matrix, dtype=float)
    out = np.eye(4)
    out[:3, :3] = matrix[:3, :3].T
    out[:3, 3] = -matrix[:3, :3].T @ matrix[:3, 3]
    return out


def transform_points(matrix, points) -> np.ndarray:
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    return points @ np.asarray(matrix)[:3, :3].T + np.asarray(matrix)[:3, 3]


def yaw_matrix(yaw: float, translation=None) -> np.ndarray:
    return make_matrix(Rotation.from_euler("z", yaw).as_matrix(), translation)


def rotation_angle(matrix_a, matrix_b) -> float:
    """Angle in radians of the rotation taking frame a to frame b."""
    relative = np.asarray(matrix_a)[:3, :3].T @ np.asarray(matrix_b)[:3, :3]
    return float(np.linalg.norm(Rotation.from_matrix(relative).as_rotvec()))


def interpolate_poses(poses, count: int) -> np.ndarray:
    """Resample a pose sequence (N x 7) to ``count`` poses evenly spaced in index.

    Positions interpolate linearly, orientations by slerp.
    """
    poses = np.asarray(poses, dtype=float)
    if len(poses) == 1:
        return np.repeat(poses, count, axis=0)
    source = np.linspace(0.0, 1.0, len(poses))
    target = np.linspace(0.0, 1.0, count)
    positions = np.stack([np.interp(target, source, poses[:, i]) for i in range(3)], axis=1)
    rotations = Slerp(source, Rotation.from_quat(poses[:, 3:7]))(target).as_quat()
    rotations[rotations[:, 3] < 0] *= -1
    return np.concatenate([positions, rotations], axis=1)
