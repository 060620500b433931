"""A human hand's 21 landmarks: lifted to 3-D with aligned depth, refined by ICP, retargeted to a gripper.

The landmark layout is MediaPipe's (wrist 0, thumb 1-4, index 5-8, middle 9-12, ring 13-16,
pinky 17-20), but nothing here needs MediaPipe: the functions take pixel landmarks and the model's
relative depth, so tests can build hands with known geometry.

Depth at a finger is unreliable: holes where the sensor saw nothing, and edge bleeding where a
landmark's pixel falls on the background behind a thin finger. Each landmark therefore takes the
depths in a small neighbourhood that agree with what the palm (the most reliable, largest surface)
and the model's relative depth predict, and falls back to that prediction when none agree.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.spatial.transform import Rotation, Slerp

WRIST, THUMB_TIP, INDEX_MCP, INDEX_TIP, MIDDLE_MCP, PINKY_MCP = 0, 4, 5, 8, 9, 17
PALM = (0, 1, 5, 9, 13, 17)
BONES = ((0, 1), (1, 2), (2, 3), (3, 4), (0, 5), (5, 6), (6, 7), (7, 8), (5, 9), (9, 10), (10, 11),
         (11, 12), (9, 13), (13, 14), (14, 15), (15, 16), (13, 17), (0, 17), (17, 18), (18, 19), (19, 20))
LANDMARKS = 21


class HandGeometryError(ValueError):
    """Landmarks that cannot be lifted or retargeted (wrong shape, degenerate hand)."""


@dataclass
class HandLandmarks2D:
    """One detected hand in one image.

    ``uv`` (21, 2) pixel coordinates; ``rel_z_px`` (21,) the model's depth relative to the wrist in
    pixels (MediaPipe's normalised z times the image width; smaller is nearer); ``handedness`` the
    actual hand, "right" or "left" (None when unknown); ``score`` the detector's confidence.
    """

    uv: np.ndarray
    rel_z_px: np.ndarray
    handedness: str | None = None
    score: float = 1.0

    def __post_init__(self):
        self.uv = np.asarray(self.uv, float).reshape(-1, 2)
        self.rel_z_px = np.asarray(self.rel_z_px, float).reshape(-1)
        if len(self.uv) != LANDMARKS or len(self.rel_z_px) != LANDMARKS:
            raise HandGeometryError(f"a hand has {LANDMARKS} landmarks, got {len(self.uv)} pixels and "
                                    f"{len(self.rel_z_px)} depths")

    @property
    def scale_px(self) -> float:
        """Wrist to middle-finger knuckle in pixels: the hand's size in the image."""
        return float(np.linalg.norm(self.uv[MIDDLE_MCP] - self.uv[WRIST]))


@dataclass
class LiftedHand:
    """Camera-frame (OpenCV axes) 3-D landmarks; ``from_depth`` says which came from the depth image."""

    points: np.ndarray
    from_depth: np.ndarray
    anchor_depth_m: float
    icp: dict = field(default_factory=dict)


@dataclass(frozen=True)
class LiftConfig:
    neighbourhood: float = 0.06          # sampling radius as a fraction of the hand's size in pixels
    tolerance_m: float = 0.03            # a depth further than this from the prediction is background
    surface_offset_m: float = 0.008      # landmarks sit inside the finger; depth sees its surface
    min_samples: int = 3


def _disc_values(depth: np.ndarray, u: float, v: float, radius: int) -> np.ndarray:
    h, w = depth.shape
    col, row = int(round(u)), int(round(v))
    r0, r1, c0, c1 = max(row - radius, 0), min(row + radius + 1, h), max(col - radius, 0), min(col + radius + 1, w)
    if r0 >= r1 or c0 >= c1:
        return np.zeros(0, np.float32)
    patch = depth[r0:r1, c0:c1]
    rr, cc = np.mgrid[r0:r1, c0:c1]
    inside = (rr - row) ** 2 + (cc - col) ** 2 <= radius ** 2
    values = patch[inside]
    return values[values > 0]


def _foreground(values: np.ndarray, band_m: float) -> float | None:
    """Median of the nearest depth cluster: a hand is in front of what bleeds in around it."""
    if len(values) == 0:
        return None
    near = np.percentile(values, 20)
    return float(np.median(values[values <= near + band_m]))


def palm_polygon_mask(uv: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    mask = np.zeros(shape, np.uint8)
    cv2.fillPoly(mask, [np.round(uv[list(PALM)]).astype(np.int32)], 1)
    return mask.astype(bool)


def lift_landmarks(hand: HandLandmarks2D, depth_m: np.ndarray, K: np.ndarray,
                   config: LiftConfig = LiftConfig()) -> LiftedHand | None:
    """3-D landmarks from pixels + aligned depth; None when the hand has no usable depth at all."""
    depth = np.asarray(depth_m, np.float32)
    fx = float(K[0, 0])
    radius = max(2, int(round(config.neighbourhood * hand.scale_px)))
    palm_values = depth[palm_polygon_mask(hand.uv, depth.shape) & (depth > 0)]
    anchor = _foreground(palm_values, config.tolerance_m)
    if anchor is None:       # the palm is a hole: take the nearest cluster around all landmarks instead
        samples = [_disc_values(depth, u, v, radius) for u, v in hand.uv]
        anchor = _foreground(np.concatenate(samples), config.tolerance_m)
        if anchor is None:
            return None
    anchor += config.surface_offset_m
    rel_anchor = float(np.mean(hand.rel_z_px[list(PALM)]))

    def predicted(anchor_z: float) -> np.ndarray:
        # the model's relative depth is in pixels; at the palm's distance a pixel spans anchor_z / fx metres
        return anchor_z + (hand.rel_z_px - rel_anchor) * anchor_z / fx

    expected = predicted(anchor)
    measured = np.full(LANDMARKS, np.nan)
    for i, (u, v) in enumerate(hand.uv):
        values = _disc_values(depth, u, v, radius) + config.surface_offset_m
        agree = values[np.abs(values - expected[i]) < config.tolerance_m]
        if len(agree) >= config.min_samples:
            measured[i] = float(np.median(agree))
    from_depth = np.isfinite(measured)
    if from_depth.any():     # re-anchor the model's prediction on every landmark depth that agreed
        offsets = measured[from_depth] - (hand.rel_z_px[from_depth] - rel_anchor) * anchor / fx
        anchor = float(np.median(offsets))
        expected = predicted(anchor)
    z = np.where(from_depth, measured, expected)
    x = (hand.uv[:, 0] - K[0, 2]) * z / K[0, 0]
    y = (hand.uv[:, 1] - K[1, 2]) * z / K[1, 1]
    return LiftedHand(np.stack([x, y, z], axis=1), from_depth, anchor)


def skeleton_points(points: np.ndarray, per_bone: int = 6) -> np.ndarray:
    """Points along the hand's bones, a stand-in for its surface model."""
    t = np.linspace(0.0, 1.0, per_bone)[:, None]
    return np.concatenate([points[a] * (1 - t) + points[b] * t for a, b in BONES])


def _icp_point_to_point(source: np.ndarray, target: np.ndarray, max_distance: float,
                        iterations: int = 30) -> tuple[np.ndarray, float, float]:
    """(4x4 taking source onto target, inlier fraction, inlier RMSE): nearest neighbours + Kabsch.

    A small KD-tree ICP: the target is built once per frame and the source has ~100 points, which
    is several times cheaper than a general registration library call for this size.
    """
    from scipy.spatial import cKDTree

    tree = cKDTree(target)
    T = np.eye(4)
    moved = source.copy()
    fitness, rmse = 0.0, float("inf")
    for _ in range(iterations):
        distance, nearest = tree.query(moved, distance_upper_bound=max_distance)
        inliers = np.isfinite(distance)
        fitness = float(inliers.mean())
        if inliers.sum() < 3:
            return np.eye(4), 0.0, float("inf")
        rmse = float(np.sqrt(np.mean(distance[inliers] ** 2)))
        a, b = moved[inliers], target[nearest[inliers]]
        ca, cb = a.mean(axis=0), b.mean(axis=0)
        u, _, vt = np.linalg.svd((a - ca).T @ (b - cb))
        d = np.sign(np.linalg.det(vt.T @ u.T))
        R = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
        step = np.eye(4)
        step[:3, :3], step[:3, 3] = R, cb - R @ ca
        moved = moved @ R.T + step[:3, 3]
        T = step @ T
        if np.linalg.norm(step[:3, 3]) < 1e-5 and np.linalg.norm(R - np.eye(3)) < 1e-6:
            break
    distance, _ = tree.query(moved, distance_upper_bound=max_distance)
    inliers = np.isfinite(distance)
    if inliers.any():
        fitness, rmse = float(inliers.mean()), float(np.sqrt(np.mean(distance[inliers] ** 2)))
    return T, fitness, rmse


def refine_with_icp(lifted: LiftedHand, cloud_camera: np.ndarray, *, max_distance_m: float = 0.02,
                    surface_offset_m: float = 0.008, max_shift_m: float = 0.03,
                    max_rotation_deg: float = 15.0, min_fitness: float = 0.3,
                    max_points: int = 2000) -> LiftedHand:
    """Rigidly align the lifted skeleton with the hand's observed points (the paper's ICP step).

    The skeleton is moved toward the camera by the finger radius first, since depth sees the
    surface, not the bones. Corrections that are large or poorly supported are refused: the
    lifted landmarks are kept and the reason recorded in ``icp``.
    """
    if len(cloud_camera) < 30:
        return LiftedHand(lifted.points, lifted.from_depth, lifted.anchor_depth_m,
                          {"applied": False, "reason": "too few hand points", "fitness": 0.0})
    cloud_camera = np.asarray(cloud_camera, float)
    if len(cloud_camera) > max_points:      # an even subset keeps the fit and bounds the cost per frame
        cloud_camera = cloud_camera[np.linspace(0, len(cloud_camera) - 1, max_points).astype(int)]
    model = skeleton_points(lifted.points)
    model -= surface_offset_m * model / np.linalg.norm(model, axis=1, keepdims=True)
    T, fitness, rmse = _icp_point_to_point(model, cloud_camera, max_distance_m)
    centre = lifted.points.mean(axis=0)          # how far the hand moves, not the camera-origin lever
    shift = float(np.linalg.norm(T[:3, :3] @ centre + T[:3, 3] - centre))
    angle = float(np.degrees(np.linalg.norm(Rotation.from_matrix(T[:3, :3]).as_rotvec())))
    info = {"fitness": fitness, "rmse_m": rmse, "shift_m": shift, "rotation_deg": angle}
    if fitness < min_fitness or shift > max_shift_m or angle > max_rotation_deg:
        return LiftedHand(lifted.points, lifted.from_depth, lifted.anchor_depth_m,
                          {**info, "applied": False, "reason": "correction refused"})
    points = lifted.points @ T[:3, :3].T + T[:3, 3]
    return LiftedHand(points, lifted.from_depth, lifted.anchor_depth_m, {**info, "applied": True})


def hand_mask(hand: HandLandmarks2D, shape: tuple[int, int], depth_m: np.ndarray | None = None,
              points: np.ndarray | None = None, band_m: float = 0.03) -> np.ndarray:
    """The hand's pixels: bones drawn as thick lines and the palm filled, then gated by depth.

    Pixels whose valid depth lies outside the lifted hand's depth range (plus ``band_m``) are the
    background seen between fingers and are dropped, so the mask's points are the hand's points.
    """
    mask = np.zeros(shape, np.uint8)
    uv = np.round(hand.uv).astype(np.int32)
    thickness = max(3, int(round(0.16 * hand.scale_px)))
    for a, b in BONES:
        cv2.line(mask, tuple(int(c) for c in uv[a]), tuple(int(c) for c in uv[b]), 1, thickness)
    cv2.fillPoly(mask, [uv[list(PALM)]], 1)
    mask = mask.astype(bool)
    if depth_m is not None and points is not None:
        near, far = points[:, 2].min() - band_m, points[:, 2].max() + band_m
        valid = depth_m > 0
        mask &= ~valid | ((depth_m >= near) & (depth_m <= far))
    return mask


# -- retargeting to a parallel gripper ------------------------------------------------------------

@dataclass(frozen=True)
class RetargetConfig:
    finger_thickness_m: float = 0.012    # fingertip landmarks sit ~6 mm inside each pad
    max_aperture_m: float = 0.08         # the Panda gripper's full opening


def palm_normal(points: np.ndarray, handedness: str | None) -> np.ndarray:
    """Unit normal pointing out of the palm (the side the fingers close toward).

    (index knuckle - wrist) x (pinky knuckle - wrist) points out of a right hand's palm in a
    right-handed frame and out of the back of a left hand. Without handedness, the side the thumb
    and index tips lie on (a grasping hand curls them toward the palm) decides.
    """
    normal = np.cross(points[INDEX_MCP] - points[WRIST], points[PINKY_MCP] - points[WRIST])
    norm = np.linalg.norm(normal)
    if norm < 1e-9:
        raise HandGeometryError("degenerate palm: wrist and knuckles are collinear")
    normal /= norm
    if handedness == "left":
        normal = -normal
    elif handedness is None:
        centre = points[list(PALM)].mean(axis=0)
        curl = (points[THUMB_TIP] + points[INDEX_TIP]) / 2 - centre
        if np.dot(curl, normal) < 0:
            normal = -normal
    return normal


def grasp_from_landmarks(points: np.ndarray, handedness: str | None = None,
                         config: RetargetConfig = RetargetConfig()) -> tuple[np.ndarray, float]:
    """(4x4 TCP pose in the landmarks' frame, aperture in metres) of the equivalent parallel grasp.

    TCP at the midpoint of thumb and index tips; +y (closing axis) from thumb tip to index tip;
    +z (approach) the palm normal made orthogonal to +y; +x completes a right-handed frame.
    """
    points = np.asarray(points, float).reshape(LANDMARKS, 3)
    between = points[INDEX_TIP] - points[THUMB_TIP]
    distance = float(np.linalg.norm(between))
    if distance < 1e-6:
        raise HandGeometryError("thumb and index tips coincide; no closing axis")
    y = between / distance
    normal = palm_normal(points, handedness)
    z = normal - np.dot(normal, y) * y
    if np.linalg.norm(z) < 0.2:   # the palm faces along the closing axis: approach from the wrist instead
        z = (points[THUMB_TIP] + points[INDEX_TIP]) / 2 - points[WRIST]
        z -= np.dot(z, y) * y
    z /= np.linalg.norm(z)
    x = np.cross(y, z)
    pose = np.eye(4)
    pose[:3, :3] = np.stack([x, y, z], axis=1)
    pose[:3, 3] = (points[THUMB_TIP] + points[INDEX_TIP]) / 2
    aperture = float(np.clip(distance - config.finger_thickness_m, 0.0, config.max_aperture_m))
    return pose, aperture


class GraspSmoother:
    """Causal exponential smoothing of a grasp track: positions and aperture blend linearly,
    orientations by slerp. A gap of more than ``max_gap`` missing frames restarts it, so a hand
    that reappears elsewhere is not dragged from its old place.
    """

    def __init__(self, alpha: float = 0.5, max_gap: int = 2):
        if not 0 < alpha <= 1:
            raise ValueError(f"smoothing alpha must be in (0, 1], got {alpha}")
        self.alpha, self.max_gap = alpha, max_gap
        self._pose: np.ndarray | None = None
        self._aperture = 0.0
        self._missing = 0

    def update(self, pose: np.ndarray | None, aperture: float | None):
        if pose is None:
            self._missing += 1
            if self._missing > self.max_gap:
                self._pose = None
            return None
        self._missing = 0
        if self._pose is None:
            self._pose, self._aperture = pose.copy(), float(aperture)
            return self._pose.copy(), self._aperture
        a = self.alpha
        rotations = Rotation.from_matrix(np.stack([self._pose[:3, :3], pose[:3, :3]]))
        blended = np.eye(4)
        blended[:3, :3] = Slerp([0.0, 1.0], rotations)(a).as_matrix()
        blended[:3, 3] = (1 - a) * self._pose[:3, 3] + a * pose[:3, 3]
        self._pose = blended
        self._aperture = (1 - a) * self._aperture + a * float(aperture)
        return self._pose.copy(), self._aperture


def landmark_jitter_px(tracks: list[np.ndarray | None]) -> np.ndarray:
    """Mean landmark displacement in pixels between consecutive frames where both saw the hand."""
    out = [float(np.linalg.norm(b - a, axis=1).mean())
           for a, b in zip(tracks, tracks[1:]) if a is not None and b is not None]
    return np.asarray(out)
