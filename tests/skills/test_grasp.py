"""Grasp regions in the normalised object frame: features, fitting, sampling, containment, grouping."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vlmimic_pipeline.geometry import make_matrix
from vlmimic_pipeline.skills.grasp import (
    MIN_CONE_DEG, POSITION_MARGIN, GraspRegion, dbscan, direction_words, fit_region, grasp_features)

EXTENTS = np.array([0.06, 0.05, 0.04])
FROM_ABOVE = Rotation.from_euler("x", 180, degrees=True)          # TCP +z (approach) points down


def top_grasp(position, tilt_deg: float = 0.0, tilt_axis=(1.0, 0.0, 0.0)) -> np.ndarray:
    tilt = Rotation.from_rotvec(np.radians(tilt_deg) * np.asarray(tilt_axis, float))
    return make_matrix((tilt * FROM_ABOVE).as_matrix(), position)


DEMOS = [top_grasp([0.0, 0.0, 0.015]), top_grasp([0.006, -0.004, 0.016], 6.0, (1, 0, 0)),
         top_grasp([-0.003, 0.005, 0.014], 5.0, (0, 1, 0))]
WIDTHS = [0.030, 0.034, 0.032]


@pytest.fixture(scope="module")
def region() -> GraspRegion:
    return fit_region(DEMOS, [EXTENTS] * 3, WIDTHS)


# ---- features ----------------------------------------------------------------------------------
def test_grasp_features_normalise_position_and_keep_the_closing_axis_sign_free():
    T = top_grasp([0.03, -0.0125, 0.02])
    features = grasp_features(T, EXTENTS)
    assert features.shape == (12,)
    np.testing.assert_allclose(features[:3], [1.0, -0.5, 1.0])
    np.testing.assert_allclose(features[3:6], [0.0, 0.0, -1.0], atol=1e-12)
    flipped = T.copy()
    flipped[:3, :2] *= -1                    # the same grasp with the fingers swapped (yaw 180 deg)
    np.testing.assert_allclose(grasp_features(flipped, EXTENTS), features, atol=1e-12)


# ---- fit_region --------------------------------------------------------------------------------
def test_fit_region_spans_the_demonstrated_positions_with_a_margin(region):
    positions = np.array([T[:3, 3] / (EXTENTS / 2) for T in DEMOS])
    np.testing.assert_allclose(region.position_low, positions.min(axis=0) - POSITION_MARGIN, atol=1e-4)
    np.testing.assert_allclose(region.position_high, positions.max(axis=0) + POSITION_MARGIN, atol=1e-4)
    assert region.support == 3
    assert (region.width_low, region.width_high) == (0.030, 0.034)


def test_fit_region_approach_cone_and_closing_axis(region):
    approach = np.asarray(region.approach)
    assert approach @ [0, 0, -1] > np.cos(np.radians(5.0))
    angles = [np.degrees(np.arccos(np.clip(T[:3, 2] @ approach, -1, 1))) for T in DEMOS]
    assert max(angles) - 1e-6 <= region.cone_deg <= max(angles) + 0.011   # rounded up to 0.01 deg
    closing = np.asarray(region.closing_axis)
    assert np.linalg.norm(closing) == pytest.approx(1.0, abs=1e-4)
    assert closing @ approach == pytest.approx(0.0, abs=1e-4)
    assert abs(closing @ [0, 1, 0]) > 0.99                   # FROM_ABOVE closes along the object's y


def test_fit_region_of_identical_grasps_has_the_minimum_cone():
    region = fit_region([DEMOS[0]] * 2, [EXTENTS] * 2, [0.03, 0.03])
    assert region.cone_deg == MIN_CONE_DEG


@pytest.mark.parametrize("scale", [1.0, 2.0])
def test_demonstrated_grasps_lie_inside_their_region(region, scale):
    # the region is normalised: the same grasps on a scaled object stay inside
    assert all(region.contains(_scaled(T, scale), EXTENTS * scale) for T in DEMOS)


def test_the_widest_demonstrated_grasp_lies_inside_its_region_whatever_the_rounding():
    # symmetric tilts: the mean approach is exactly straight down and both grasps are 6.004 deg off it
    demos = [top_grasp([0.0, 0.0, 0.015], 6.004), top_grasp([0.0, 0.0, 0.015], -6.004)]
    region = fit_region(demos, [EXTENTS] * 2, [0.03, 0.03])
    assert all(region.contains(T, EXTENTS) for T in demos)


def _scaled(T: np.ndarray, scale: float) -> np.ndarray:
    out = T.copy()
    out[:3, 3] *= scale
    return out


# ---- contains ----------------------------------------------------------------------------------
@pytest.mark.parametrize("T, inside", [
    (top_grasp([0.0, 0.0, 0.015]), True),
    (top_grasp([0.02, 0.0, 0.015]), False),                  # outside the position box along x
    (top_grasp([0.0, 0.0, 0.015], 20.0), False),             # tilted beyond the cone
    (make_matrix(np.eye(3), [0.0, 0.0, 0.015]), False),      # approaching from below
])
def test_contains(region, T, inside):
    assert region.contains(T, EXTENTS) is inside


# ---- sample ------------------------------------------------------------------------------------
@pytest.mark.parametrize("extents", [EXTENTS, EXTENTS * 1.5])
def test_samples_lie_inside_the_region(region, extents):
    samples = region.sample(extents, np.random.default_rng(3), 200)
    assert len(samples) == 200
    low, high = np.asarray(region.position_low), np.asarray(region.position_high)
    for T in samples:
        position = T[:3, 3] / (extents / 2)
        assert np.all(position >= low - 1e-9) and np.all(position <= high + 1e-9)
        assert region.contains(T, extents)
        # a right-handed rotation
        np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-4)
        assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0, abs=1e-4)
        np.testing.assert_array_equal(T[3], [0.0, 0.0, 0.0, 1.0])


def test_sampled_rotations_are_orthonormal_to_float_precision(region):
    for T in region.sample(EXTENTS, np.random.default_rng(3), 20):
        np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-9)


def test_samples_fill_the_cone_and_the_box(region):
    samples = region.sample(EXTENTS, np.random.default_rng(4), 400)
    approach = np.asarray(region.approach)
    angles = np.degrees(np.arccos(np.clip([T[:3, 2] @ approach for T in samples], -1, 1)))
    assert angles.max() > 0.8 * region.cone_deg               # not all collapsed onto the mean
    positions = np.array([T[:3, 3] / (EXTENTS / 2) for T in samples])
    span = np.asarray(region.position_high) - np.asarray(region.position_low)
    assert np.all(positions.max(axis=0) - positions.min(axis=0) > 0.8 * span)


def test_sampling_is_reproducible_with_the_same_seed(region):
    a = region.sample(EXTENTS, np.random.default_rng(9), 5)
    b = region.sample(EXTENTS, np.random.default_rng(9), 5)
    np.testing.assert_array_equal(np.array(a), np.array(b))


def test_region_round_trips_through_a_dict(region):
    assert GraspRegion.from_dict(region.as_dict()) == region


# ---- dbscan ------------------------------------------------------------------------------------
@pytest.mark.parametrize("points, eps, min_samples, labels", [
    ([[0, 0], [0.1, 0], [0.2, 0.1], [5, 5], [5.1, 5]], 0.5, 1, [0, 0, 0, 1, 1]),
    ([[5, 5], [0, 0], [5.1, 5], [0.1, 0]], 0.5, 1, [0, 1, 0, 1]),              # labels follow first appearance
    ([[0, 0], [0.4, 0], [0.8, 0], [1.2, 0]], 0.5, 1, [0, 0, 0, 0]),            # chained through neighbours
    ([[0, 0], [0.1, 0], [0.2, 0], [3, 3]], 0.5, 2, [0, 0, 0, -1]),             # a lone point is noise
    ([[0, 0], [2, 0], [4, 0]], 0.5, 1, [0, 1, 2]),
])
def test_dbscan(points, eps, min_samples, labels):
    assert dbscan(np.asarray(points, float), eps, min_samples).tolist() == labels


def test_dbscan_of_nothing():
    assert dbscan(np.zeros((0, 3)), 0.5).tolist() == []


def test_dbscan_separates_top_and_side_grasp_features():
    side = Rotation.from_euler("y", -90, degrees=True)
    grasps = DEMOS + [make_matrix(side.as_matrix(), [0.03, 0.0, 0.0]),
                      make_matrix((Rotation.from_euler("z", 5, degrees=True) * side).as_matrix(), [0.03, 0.002, 0.0])]
    features = np.array([grasp_features(T, EXTENTS) for T in grasps])
    assert dbscan(features, 0.6).tolist() == [0, 0, 0, 1, 1]


# ---- words -------------------------------------------------------------------------------------
@pytest.mark.parametrize("vector, words", [
    ([0, 0, -1], "from above"),
    ([0.1, -0.2, -0.9], "from above"),
    ([0, 0, 1], "from below"),
    ([-1, 0, 0], "from the front (+x side)"),
    ([1, 0.1, 0], "from the back (-x side)"),
    ([0, -1, 0], "from the +y side"),
    ([0, 1, 0], "from the -y side"),
])
def test_direction_words(vector, words):
    assert direction_words(vector) == words
