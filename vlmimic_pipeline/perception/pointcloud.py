"""Back-projection of depth images into point clouds, and projection of points into images."""

from __future__ import annotations

import numpy as np

from vlmimic_pipeline.geometry import transform_points


def backproject(depth_m: np.ndarray, K: np.ndarray, mask: np.ndarray | None = None,
                stride: int = 1) -> np.ndarray:
    """Camera-frame points (OpenCV axes) of the valid depth pixels, optionally inside ``mask``."""
    depth = depth_m[::stride, ::stride]
    valid = depth > 0
    if mask is not None:
        valid &= mask[::stride, ::stride]
    rows, cols = np.nonzero(valid)
    z = depth[rows, cols].astype(np.float64)
    u = cols * stride
    v = rows * stride
    x = (u - K[0, 2]) * z / K[0, 0]
    y = (v - K[1, 2]) * z / K[1, 1]
    return np.stack([x, y, z], axis=1)


def project(points_camera: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(N, 2) pixel coordinates (u, v, unrounded) of camera-frame points (OpenCV axes, z > 0)."""
    z = points_camera[:, 2]
    return np.stack([K[0, 0] * points_camera[:, 0] / z + K[0, 2], K[1, 1] * points_camera[:, 1] / z + K[1, 2]],
                    axis=1)


def backproject_world(depth_m: np.ndarray, K: np.ndarray, T_world_camera: np.ndarray | None,
                      mask: np.ndarray | None = None, stride: int = 1) -> np.ndarray:
    """Points in the world frame, or in the camera frame when the recording has no camera pose."""
    points = backproject(depth_m, K, mask, stride)
    if T_world_camera is None:
        return points
    return transform_points(T_world_camera, points)
