"""Lifting, ICP refinement and gripper retargeting on constructed hands with known geometry.

A right hand is built in a frame where its equivalent parallel grasp is known exactly: palm flat
in z = 0, thumb and index tips level at z = -5 cm, so the approach is -z, the closing axis runs
from thumb tip to index tip and the aperture is their distance less the pad thickness. The hand is
posed in front of a camera, rendered as spheres along its bones into a depth image (z-buffer), and
the functions must recover that grasp within 5 mm / 5 degrees, also with holes and edge bleeding.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vlmimic_pipeline.geometry import make_matrix, rotation_angle, transform_points
from vlmimic_pipeline.perception.hand_retarget import (
    BONES, INDEX_TIP, PALM, THUMB_TIP, GraspSmoother, HandGeometryError, HandLandmarks2D, LiftConfig,
    RetargetConfig, grasp_from_landmarks, hand_mask, landmark_jitter_px, lift_landmarks, refine_with_icp)
from vlmimic_pipeline.perception.pointcloud import backproject

WIDTH, HEIGHT = 320, 240
FOCAL = 0.5 * HEIGHT / math.tan(math.radians(55.0) / 2)
K = np.array([[FOCAL, 0.0, WIDTH / 2], [0.0, FOCAL, HEIGHT / 2], [0.0, 0.0, 1.0]])
FINGER_RADIUS_M = 0.008
BACKGROUND_M = 0.9

# right hand, palm down in its own frame (z up): wrist at the origin, fingers along +y, thumb at -x
RIGHT_HAND = np.array([
    [0.0, 0.0, 0.0],
    [-0.025, 0.02, -0.01], [-0.045, 0.045, -0.02], [-0.05, 0.07, -0.035], [-0.045, 0.09, -0.05],
    [-0.025, 0.09, 0.0], [-0.03, 0.125, -0.015], [-0.03, 0.14, -0.035], [-0.025, 0.145, -0.05],
    [0.0, 0.095, 0.0], [0.0, 0.13, -0.02], [0.0, 0.145, -0.045], [0.0, 0.14, -0.065],
    [0.02, 0.09, 0.0], [0.022, 0.12, -0.02], [0.024, 0.13, -0.045], [0.024, 0.125, -0.06],
    [0.038, 0.078, 0.0], [0.042, 0.1, -0.02], [0.044, 0.11, -0.035], [0.044, 0.108, -0.05],
])


def known_grasp(points: np.ndarray, thickness: float = RetargetConfig().finger_thickness_m):
    """The grasp this construction was made to have: approach -z, closing thumb tip -> index tip."""
    y = points[INDEX_TIP] - points[THUMB_TIP]
    distance = np.linalg.norm(y)
    y /= distance
    z = np.array([0.0, 0.0, -1.0])
    pose = make_matrix(np.stack([np.cross(y, z), y, z], axis=1), (points[INDEX_TIP] + points[THUMB_TIP]) / 2)
    return pose, distance - thickness


def hand_in_camera(tilt_deg=(0.0, 0.0, 0.0), distance_m: float = 0.4, mirror: bool = False) -> np.ndarray:
    """The hand posed with its palm facing the camera (fingertips curl toward it), tilted a little."""
    points = RIGHT_HAND * ([-1, 1, 1] if mirror else [1, 1, 1])
    # hand z (out of the back) -> camera +z, hand y (fingers) -> camera -y (up in the image)
    base = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, 1.0]])
    R = Rotation.from_euler("xyz", tilt_deg, degrees=True).as_matrix() @ base
    return transform_points(make_matrix(R, [0.0, 0.07, distance_m]), points)


def project(points: np.ndarray) -> np.ndarray:
    return np.stack([K[0, 0] * points[:, 0] / points[:, 2] + K[0, 2],
                     K[1, 1] * points[:, 1] / points[:, 2] + K[1, 2]], axis=1)


def landmarks_2d(points: np.ndarray, handedness="right") -> HandLandmarks2D:
    """What a landmark model reports: pixels and relative depth in pixels at the palm's distance."""
    reference = points[list(PALM), 2].mean()
    return HandLandmarks2D(project(points), (points[:, 2] - points[0, 2]) * FOCAL / reference, handedness)


def render_depth(points: np.ndarray) -> np.ndarray:
    """Depth image of spheres along the bones and over the palm, nearest surface wins."""
    depth = np.full((HEIGHT, WIDTH), BACKGROUND_M, np.float32)
    t = np.linspace(0, 1, 25)[:, None]
    centres = [points[a] * (1 - t) + points[b] * t for a, b in BONES]
    palm = points[list(PALM)]
    w = np.random.default_rng(0).dirichlet(np.ones(len(palm)), 400)
    centres = np.concatenate(centres + [w @ palm])
    rows, cols = np.mgrid[0:HEIGHT, 0:WIDTH]
    for (u, v), c in zip(project(centres), centres):
        r_px = FINGER_RADIUS_M * FOCAL / c[2]
        r0, r1 = int(max(v - r_px - 1, 0)), int(min(v + r_px + 2, HEIGHT))
        c0, c1 = int(max(u - r_px - 1, 0)), int(min(u + r_px + 2, WIDTH))
        d2 = ((rows[r0:r1, c0:c1] - v) ** 2 + (cols[r0:r1, c0:c1] - u) ** 2) * (c[2] / FOCAL) ** 2
        inside = d2 < FINGER_RADIUS_M ** 2
        surface = c[2] - np.sqrt(np.clip(FINGER_RADIUS_M ** 2 - d2, 0, None))
        patch = depth[r0:r1, c0:c1]
        patch[inside] = np.minimum(patch[inside], surface[inside])
    return depth


def punch_holes(depth: np.ndarray, uv: np.ndarray, indices, radius: int = 7) -> np.ndarray:
    out = depth.copy()
    rows, cols = np.mgrid[0:HEIGHT, 0:WIDTH]
    for i in indices:
        out[(rows - uv[i, 1]) ** 2 + (cols - uv[i, 0]) ** 2 <= radius ** 2] = 0
    return out


def bleed_edges(depth: np.ndarray, uv: np.ndarray, indices, radius: int = 3) -> np.ndarray:
    """Background (and flying pixels halfway) over the landmark pixel and one side of the finger."""
    out = depth.copy()
    rows, cols = np.mgrid[0:HEIGHT, 0:WIDTH]
    for i in indices:
        near = (rows - uv[i, 1]) ** 2 + (cols - uv[i, 0]) ** 2 <= radius ** 2
        side = near & (cols >= uv[i, 0] - 1)
        out[side] = BACKGROUND_M
        out[near & ~side] = (BACKGROUND_M + depth[near & ~side]) / 2
    return out


def frame_errors(pose_a, pose_b):
    return np.linalg.norm(pose_a[:3, 3] - pose_b[:3, 3]), math.degrees(rotation_angle(pose_a, pose_b))


# -- retargeting on exact 3-D landmarks ----------------------------------------------------------

@pytest.mark.parametrize("handedness", ["right", None])
def test_right_hand_grasp_frame_and_aperture_are_the_constructed_ones(handedness):
    pose, aperture = grasp_from_landmarks(RIGHT_HAND, handedness)
    expected, expected_aperture = known_grasp(RIGHT_HAND)
    shift, angle = frame_errors(pose, expected)
    assert shift < 1e-9 and angle < 1e-6
    assert aperture == pytest.approx(expected_aperture)
    np.testing.assert_allclose(np.linalg.det(pose[:3, :3]), 1.0)


def test_left_hand_mirror_keeps_approach_out_of_the_palm():
    left = RIGHT_HAND * [-1, 1, 1]
    pose, _ = grasp_from_landmarks(left, "left")
    np.testing.assert_allclose(pose[:3, 2], [0, 0, -1], atol=1e-9)
    wrong, _ = grasp_from_landmarks(left, "right")     # the wrong hand flips the approach
    np.testing.assert_allclose(wrong[:3, 2], [0, 0, 1], atol=1e-9)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_grasp_frame_moves_with_the_hand(seed):
    rng = np.random.default_rng(seed)
    T = make_matrix(Rotation.random(random_state=seed).as_matrix(), rng.uniform(-1, 1, 3))
    pose, aperture = grasp_from_landmarks(transform_points(T, RIGHT_HAND), "right")
    expected, expected_aperture = known_grasp(RIGHT_HAND)
    shift, angle = frame_errors(pose, T @ expected)
    assert shift < 1e-9 and angle < 1e-6 and aperture == pytest.approx(expected_aperture)


@pytest.mark.parametrize("gap_mm, expected_mm", [(5.0, 0.0), (60.0, 48.0), (200.0, 80.0)])
def test_aperture_is_tip_distance_less_pads_clipped_to_the_gripper(gap_mm, expected_mm):
    points = RIGHT_HAND.copy()
    points[THUMB_TIP] = [0.0, 0.1, -0.05]
    points[INDEX_TIP] = [0.0, 0.1 + gap_mm / 1000, -0.05]
    _, aperture = grasp_from_landmarks(points, "right")
    assert aperture * 1000 == pytest.approx(expected_mm, abs=1e-6)


def test_coincident_tips_are_refused():
    points = RIGHT_HAND.copy()
    points[INDEX_TIP] = points[THUMB_TIP]
    with pytest.raises(HandGeometryError, match="coincide"):
        grasp_from_landmarks(points)


# -- lifting with depth --------------------------------------------------------------------------

TILTS = [(0.0, 0.0, 0.0), (15.0, -10.0, 20.0), (-20.0, 15.0, -35.0)]


@pytest.mark.parametrize("tilt", TILTS)
@pytest.mark.parametrize("damage", ["none", "holes", "bleeding"])
def test_lifted_grasp_within_5mm_and_5deg(tilt, damage):
    truth = hand_in_camera(tilt)
    hand = landmarks_2d(truth)
    depth = render_depth(truth)
    if damage == "holes":          # the sensor saw nothing at both grasping fingertips and the wrist
        depth = punch_holes(depth, hand.uv, [THUMB_TIP, INDEX_TIP, 0])
    elif damage == "bleeding":
        depth = bleed_edges(depth, hand.uv, [THUMB_TIP, INDEX_TIP, 3, 7, 12])
    lifted = lift_landmarks(hand, depth, K)
    assert lifted is not None
    pose, aperture = grasp_from_landmarks(lifted.points, "right")
    expected, expected_aperture = grasp_from_landmarks(truth, "right")
    shift, angle = frame_errors(pose, expected)
    assert shift < 0.005 and angle < 5.0
    assert abs(aperture - expected_aperture) < 0.005
    if damage == "holes":
        assert not lifted.from_depth[[THUMB_TIP, INDEX_TIP, 0]].any()
        assert lifted.from_depth.sum() >= 12


def test_naive_pixel_depth_fails_where_the_lifting_holds():
    """The bleeding case is a real test: the depth at the landmark's own pixel is background."""
    truth = hand_in_camera(TILTS[1])
    hand = landmarks_2d(truth)
    depth = bleed_edges(render_depth(truth), hand.uv, [THUMB_TIP, INDEX_TIP])
    u, v = np.round(hand.uv[INDEX_TIP]).astype(int)
    assert abs(depth[v, u] - truth[INDEX_TIP, 2]) > 0.3
    lifted = lift_landmarks(hand, depth, K)
    assert np.linalg.norm(lifted.points[INDEX_TIP] - truth[INDEX_TIP]) < 0.005


def test_no_depth_anywhere_gives_no_lift():
    truth = hand_in_camera()
    assert lift_landmarks(landmarks_2d(truth), np.zeros((HEIGHT, WIDTH), np.float32), K) is None


# -- mask and ICP --------------------------------------------------------------------------------

def test_mask_covers_the_hand_and_drops_background_between_fingers():
    truth = hand_in_camera(TILTS[1])
    hand = landmarks_2d(truth)
    depth = render_depth(truth)
    mask = hand_mask(hand, depth.shape, depth, truth)
    rendered_hand = depth < BACKGROUND_M - 0.1
    covered = (mask & rendered_hand).sum() / rendered_hand.sum()
    assert covered > 0.8
    assert not (mask & ~rendered_hand).any()           # every masked pixel with depth is the hand
    points = backproject(depth, K, mask)
    assert np.all(points[:, 2] < truth[:, 2].max() + 0.03)


@pytest.mark.parametrize("offset", [[0.012, 0.0, 0.0], [0.0, -0.01, 0.01], [0.0, 0.0, 0.015]])
def test_icp_pulls_a_displaced_skeleton_back_onto_the_hand_cloud(offset):
    truth = hand_in_camera(TILTS[2])
    hand = landmarks_2d(truth)
    depth = render_depth(truth)
    cloud = backproject(depth, K, hand_mask(hand, depth.shape, depth, truth))
    lifted = lift_landmarks(hand, depth, K)
    displaced = type(lifted)(lifted.points + offset, lifted.from_depth, lifted.anchor_depth_m)
    refined = refine_with_icp(displaced, cloud)
    assert refined.icp["applied"]
    before = np.linalg.norm(displaced.points - truth, axis=1).mean()
    after = np.linalg.norm(refined.points - truth, axis=1).mean()
    assert before > 0.01 and after < 0.006


def test_icp_refuses_a_correction_without_support():
    truth = hand_in_camera()
    lifted = lift_landmarks(landmarks_2d(truth), render_depth(truth), K)
    far_cloud = np.random.default_rng(0).normal([0.3, 0.3, 0.8], 0.01, (500, 3))
    refined = refine_with_icp(lifted, far_cloud)
    assert not refined.icp["applied"]
    np.testing.assert_array_equal(refined.points, lifted.points)


# -- smoothing and jitter ------------------------------------------------------------------------

def test_smoother_damps_noise_and_restarts_after_a_gap():
    rng = np.random.default_rng(3)
    smoother = GraspSmoother(alpha=0.4, max_gap=1)
    raw, smoothed = [], []
    for _ in range(60):
        pose = make_matrix(Rotation.from_rotvec(rng.normal(0, 0.05, 3)).as_matrix(), rng.normal(0, 0.005, 3))
        raw.append(pose)
        smoothed.append(smoother.update(pose, 0.05 + rng.normal(0, 0.003))[0])
    step = lambda poses: np.mean([np.linalg.norm(b[:3, 3] - a[:3, 3]) for a, b in zip(poses, poses[1:])])
    assert step(smoothed) < 0.6 * step(raw)
    assert smoother.update(None, None) is None and smoother.update(None, None) is None
    jump = make_matrix(translation=[1.0, 0, 0])
    restarted, aperture = smoother.update(jump, 0.02)
    np.testing.assert_allclose(restarted, jump)
    assert aperture == 0.02


def test_jitter_skips_frames_without_a_hand():
    a = np.zeros((21, 2))
    jitter = landmark_jitter_px([a, a + [3, 4], None, a, a + [0, 1]])
    np.testing.assert_allclose(jitter, [5.0, 1.0])


def test_landmarks_must_be_21():
    with pytest.raises(HandGeometryError, match="21 landmarks"):
        HandLandmarks2D(np.zeros((20, 2)), np.zeros(20))
