"""The fixed RGB-D camera of the simulated scenes (OpenCV axes: x right, y down, z forward)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pybullet as p

from vlmimic_pipeline.geometry import make_matrix


@dataclass
class Camera:
    """Pinhole camera looking from ``eye`` at ``target``; square pixels, vertical field of view."""

    width: int = 320
    height: int = 240
    fov_deg: float = 45.0
    near: float = 0.05
    far: float = 3.0
    eye: tuple[float, float, float] = (0.15, -0.75, 0.95)
    target: tuple[float, float, float] = (0.58, 0.0, 0.08)
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)

    @property
    def K(self) -> np.ndarray:
        """3x3 intrinsics of the images PyBullet's tiny renderer produces.

        The renderer samples pixel (u, v) at the corner, not the centre, of the ideal pixel and its
        row flip is off by one, so the principal point is (W/2, H/2 - 1) rather than the textbook
        ((W-1)/2, (H-1)/2). Measured: back-projected table and wall pixels land within 0.01 mm.
        """
        focal = 0.5 * self.height / math.tan(math.radians(self.fov_deg) / 2.0)
        return np.array([
            [focal, 0.0, self.width / 2.0],
            [0.0, focal, self.height / 2.0 - 1.0],
            [0.0, 0.0, 1.0],
        ])

    @property
    def T_world_camera(self) -> np.ndarray:
        """4x4 pose of the camera (OpenCV axes) in the world."""
        eye = np.asarray(self.eye, dtype=float)
        forward = np.asarray(self.target, dtype=float) - eye
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, np.asarray(self.up, dtype=float))
        right /= np.linalg.norm(right)
        down = np.cross(forward, right)
        return make_matrix(np.stack([right, down, forward], axis=1), eye)

    @property
    def view_matrix(self) -> list[float]:
        return list(p.computeViewMatrix(self.eye, self.target, self.up))

    @property
    def projection_matrix(self) -> list[float]:
        return list(p.computeProjectionMatrixFOV(self.fov_deg, self.width / self.height, self.near, self.far))

    def depth_to_metres(self, zbuffer) -> np.ndarray:
        """OpenGL depth buffer values in [0, 1] -> distance along the optical axis in metres."""
        d = np.asarray(zbuffer, dtype=np.float64)
        return (self.far * self.near / (self.far - (self.far - self.near) * d)).astype(np.float32)

    def project(self, points_world) -> np.ndarray:
        """World points (N x 3) -> pixel coordinates (N x 2, u right, v down) and depth (N,) as N x 3."""
        points = np.asarray(points_world, dtype=float).reshape(-1, 3)
        T_camera_world = np.linalg.inv(self.T_world_camera)
        in_camera = points @ T_camera_world[:3, :3].T + T_camera_world[:3, 3]
        uv = in_camera @ self.K.T
        return np.column_stack([uv[:, :2] / uv[:, 2:3], in_camera[:, 2]])

    def back_project(self, u, v, depth_m) -> np.ndarray:
        """Pixel(s) with depth (metres along z) -> world points (N x 3)."""
        u, v, z = (np.atleast_1d(np.asarray(a, dtype=float)) for a in (u, v, depth_m))
        K = self.K
        in_camera = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], axis=1)
        T = self.T_world_camera
        return in_camera @ T[:3, :3].T + T[:3, 3]
