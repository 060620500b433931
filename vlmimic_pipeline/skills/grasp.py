"""Grasp constraints: bounded regions in the object's normalised frame (after task-space regions).

A grasp is the gripper's TCP pose in the object frame (TCP +z approach, +y finger-closing axis).
Positions are normalised by the object's half extents so a region learned on one object instance
applies to a larger or smaller one.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from vlmimic_pipeline.geometry import make_matrix

POSITION_MARGIN = 0.04       # normalised units added around the demonstrated positions
MIN_CONE_DEG = 4.0


def grasp_features(T_object_tcp: np.ndarray, extents) -> np.ndarray:
    """Normalised position (3), approach (3), sign-free closing axis (6: upper triangle of c c^T)."""
    position = T_object_tcp[:3, 3] / (np.asarray(extents, float) / 2)
    approach = T_object_tcp[:3, 2]
    closing = T_object_tcp[:3, 1]
    outer = np.outer(closing, closing)[np.triu_indices(3)]
    return np.concatenate([position, approach, outer])


def dbscan(features: np.ndarray, eps: float, min_samples: int = 1) -> np.ndarray:
    """Labels of density-connected groups (-1 for noise); small inputs, so a plain implementation."""
    n = len(features)
    labels = np.full(n, -1)
    if n == 0:
        return labels
    tree = cKDTree(features)
    neighbours = tree.query_ball_point(features, eps)
    cluster = 0
    for i in range(n):
        if labels[i] != -1 or len(neighbours[i]) < min_samples:
            continue
        labels[i] = cluster
        frontier = list(neighbours[i])
        while frontier:
            j = frontier.pop()
            if labels[j] == -1:
                labels[j] = cluster
                if len(neighbours[j]) >= min_samples:
                    frontier.extend(neighbours[j])
        cluster += 1
    return labels


def _principal_axis(vectors: np.ndarray) -> np.ndarray:
    """Sign-free mean of unit axes: principal eigenvector of the summed outer products."""
    values, axes = np.linalg.eigh(vectors.T @ vectors)
    return axes[:, np.argmax(values)]


@dataclass
class GraspRegion:
    """Position box (normalised), approach cone, closing axis and width range, in the object frame."""

    position_low: list[float]
    position_high: list[float]
    approach: list[float]
    cone_deg: float
    closing_axis: list[float]
    width_low: float
    width_high: float
    support: int                 # demonstrated grasps inside

    def as_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, doc: dict) -> "GraspRegion":
        return cls(**doc)

    def sample(self, extents, rng: np.random.Generator, count: int) -> list[np.ndarray]:
        """Uniform samples of T_object_tcp inside the region for an object of ``extents``."""
        half = np.asarray(extents, float) / 2
        low, high = np.asarray(self.position_low), np.asarray(self.position_high)
        approach = np.asarray(self.approach, float)
        approach /= np.linalg.norm(approach)      # stored rounded
        closing_mean = np.asarray(self.closing_axis)
        samples = []
        for _ in range(count):
            position = rng.uniform(low, high) * half
            # a uniformly random tilt inside the cone about the mean approach direction
            tilt = np.radians(self.cone_deg) * np.sqrt(rng.uniform())
            axis = np.cross(approach, rng.normal(size=3))
            axis /= max(np.linalg.norm(axis), 1e-9)
            z = Rotation.from_rotvec(axis * tilt).apply(approach)
            y = closing_mean - z * (closing_mean @ z)
            y /= max(np.linalg.norm(y), 1e-9)
            x = np.cross(y, z)
            samples.append(make_matrix(np.stack([x, y, z], axis=1), position))
        return samples

    def contains(self, T_object_tcp: np.ndarray, extents, tol: float = 1e-6) -> bool:
        position = T_object_tcp[:3, 3] / (np.asarray(extents, float) / 2)
        inside = np.all(position >= np.asarray(self.position_low) - tol) and np.all(
            position <= np.asarray(self.position_high) + tol)
        angle = np.degrees(np.arccos(np.clip(T_object_tcp[:3, 2] @ np.asarray(self.approach), -1, 1)))
        return bool(inside and angle <= self.cone_deg + 1e-6)


def fit_region(T_object_tcps: list[np.ndarray], extents_list: list, widths: list[float]) -> GraspRegion:
    """The bounded region spanned by a group of demonstrated grasps."""
    positions = np.array([T[:3, 3] / (np.asarray(e, float) / 2) for T, e in zip(T_object_tcps, extents_list)])
    approaches = np.array([T[:3, 2] for T in T_object_tcps])
    closings = np.array([T[:3, 1] for T in T_object_tcps])
    approach = approaches.mean(axis=0)
    approach /= max(np.linalg.norm(approach), 1e-9)
    cone = max(MIN_CONE_DEG, float(np.degrees(np.arccos(np.clip(approaches @ approach, -1, 1))).max()))
    closing = _principal_axis(closings)
    closing -= approach * (closing @ approach)
    closing /= max(np.linalg.norm(closing), 1e-9)
    widths = np.asarray(widths, float)
    return GraspRegion(
        position_low=(positions.min(axis=0) - POSITION_MARGIN).round(4).tolist(),
        position_high=(positions.max(axis=0) + POSITION_MARGIN).round(4).tolist(),
        approach=approach.round(5).tolist(), cone_deg=math.ceil(cone * 100) / 100, closing_axis=closing.round(5).tolist(),
        width_low=round(float(widths.min()), 4), width_high=round(float(widths.max()), 4),
        support=len(T_object_tcps))


def direction_words(vector) -> str:
    """'from above', 'from the front' ... for a TCP approach vector in the object frame."""
    names = {(2, -1): "from above", (2, 1): "from below", (0, -1): "from the front (+x side)",
             (0, 1): "from the back (-x side)", (1, -1): "from the +y side", (1, 1): "from the -y side"}
    vector = np.asarray(vector, float)
    axis = int(np.argmax(np.abs(vector)))
    return names[(axis, int(np.sign(vector[axis]) or 1))]
