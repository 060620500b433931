"""Object frames, properties and pose tracks from segmented point clouds.

An object's frame is gravity aligned: +z up (world), origin at the centre of the observed points'
yaw-aligned bounding box, +x the horizontal box axis that points most nearly toward the reference
frame's origin (the robot's base in world-frame recordings). The convention uses only the observed
points, so a demonstration and a new scene give the same frame for the same kind of object.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np
import open3d as o3d

from vlmimic_pipeline.geometry import invert, transform_points, yaw_matrix

MIN_POINTS = 12


@dataclass
class ObjectProperties:
    """P_o of the paper: the object's frame in the world and its extents along the frame's axes."""

    label: str
    T_world_object: np.ndarray     # 4x4
    extents: np.ndarray            # (3,) metres along the object's x, y, z
    points: int                    # observed points behind the estimate

    def as_dict(self) -> dict:
        return {"label": self.label, "extents": self.extents.tolist(), "points": self.points,
                "T_world_object": self.T_world_object.tolist()}


def estimate_properties(label: str, points_world: np.ndarray, facing_point=(0.0, 0.0, 0.0)) -> ObjectProperties:
    """Gravity-aligned bounding box of an object's points, +x toward ``facing_point`` (see module doc)."""
    if len(points_world) < MIN_POINTS:
        raise ValueError(f"object {label!r}: only {len(points_world)} points, need {MIN_POINTS}")
    (cx, cy), (w, h), angle = cv2.minAreaRect(points_world[:, :2].astype(np.float32))
    base_yaw = np.deg2rad(angle)
    # four yaws describe the same rectangle; choose the one whose +x faces the facing point
    to_facing = np.asarray(facing_point[:2], float) - np.array([cx, cy])
    to_facing_yaw = np.arctan2(to_facing[1], to_facing[0])
    candidates = base_yaw + np.arange(4) * np.pi / 2
    diffs = np.abs(np.angle(np.exp(1j * (candidates - to_facing_yaw))))
    k = int(np.argmin(diffs))
    yaw = float(np.angle(np.exp(1j * candidates[k])))
    extent_x, extent_y = (w, h) if k % 2 == 0 else (h, w)
    z_low, z_high = np.percentile(points_world[:, 2], [1, 99])
    T = yaw_matrix(yaw, [cx, cy, (z_low + z_high) / 2])
    extents = np.array([extent_x, extent_y, max(z_high - z_low, 1e-3)])
    return ObjectProperties(label, T, extents, len(points_world))


def reach_down(properties: ObjectProperties, z: float) -> ObjectProperties:
    """The object's box with its bottom at height ``z``: the part of it under what was seen is hidden."""
    top = properties.T_world_object[2, 3] + properties.extents[2] / 2
    T = properties.T_world_object.copy()
    T[2, 3] = (top + z) / 2
    extents = properties.extents.copy()
    extents[2] = top - z
    return replace(properties, T_world_object=T, extents=extents)


def _point_cloud(points: np.ndarray) -> o3d.geometry.PointCloud:
    cloud = o3d.geometry.PointCloud()
    cloud.points = o3d.utility.Vector3dVector(np.ascontiguousarray(points, dtype=np.float64))
    return cloud


@dataclass
class PoseTrack:
    poses: list[np.ndarray]        # T_world_object per frame (4x4)
    fitness: np.ndarray            # ICP inlier fraction per frame (0 where the object was not seen)
    rmse: np.ndarray


def track_object(model_points: np.ndarray, frames_points: list[np.ndarray], T_start: np.ndarray,
                 max_correspondence_m: float = 0.015, min_fitness: float = 0.3,
                 voxel_m: float = 0.004) -> PoseTrack:
    """Track a rigid object by ICP of each frame's points against the model (points in the object frame).

    Each frame starts from the previous pose shifted by the observed centroid's motion, then ICP runs
    coarse to fine. A frame with too few points or no good fit keeps that initial guess (occlusion),
    with fitness 0, so a lost frame never drags the track away.
    """
    model = _point_cloud(model_points)
    criteria = o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=30)
    estimator = o3d.pipelines.registration.TransformationEstimationPointToPoint()
    poses, fitness, rmse = [], [], []
    previous, previous_centroid = T_start, None
    for points in frames_points:
        if len(points) < MIN_POINTS:
            poses.append(previous.copy())
            fitness.append(0.0)
            rmse.append(np.nan)
            continue
        centroid = points.mean(axis=0)
        observed = _point_cloud(points).voxel_down_sample(voxel_m)
        guess = previous.copy()
        if previous_centroid is not None:
            guess[:3, 3] += centroid - previous_centroid
        # register the observed points onto the model: the result maps world -> object
        transform = invert(guess)
        for distance in (2 * max_correspondence_m, max_correspondence_m):
            result = o3d.pipelines.registration.registration_icp(
                observed, model, distance, transform, estimator, criteria)
            transform = np.asarray(result.transformation)
        if result.fitness >= min_fitness:
            current = invert(transform)
            fitness.append(float(result.fitness))
            rmse.append(float(result.inlier_rmse))
        else:
            current = guess
            fitness.append(0.0)
            rmse.append(np.nan)
        poses.append(current)
        previous, previous_centroid = current, centroid
    return PoseTrack(poses, np.array(fitness), np.array(rmse))


def model_points_in_object(points_world: np.ndarray, T_world_object: np.ndarray,
                           voxel_m: float = 0.004) -> np.ndarray:
    """The reference model: observed points in the object frame, voxel-downsampled."""
    local = transform_points(invert(T_world_object), points_world)
    cloud = _point_cloud(local).voxel_down_sample(voxel_m)
    return np.asarray(cloud.points)


def convex_hull_mesh(points_object: np.ndarray):
    """A watertight trimesh of the observed points (the object model stored with the interaction)."""
    import trimesh

    return trimesh.convex.convex_hull(points_object)


def relative_pose(T_world_master: np.ndarray, T_world_slave: np.ndarray) -> np.ndarray:
    return invert(T_world_master) @ T_world_slave

