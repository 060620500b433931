"""Object frames, properties and ICP pose tracks, on synthetic box clouds with known poses."""

from __future__ import annotations

import numpy as np
import pytest

from vlmimic_pipeline.geometry import invert, rotation_angle, transform_points, yaw_matrix
from vlmimic_pipeline.perception.objects import (
    MIN_POINTS, estimate_properties, model_points_in_object, reach_down, relative_pose, track_object)

CAMERA_POSITION = (-0.20, -0.40, 1.00)     # the project's camera eye
BOX_EXTENTS = np.array([0.10, 0.06, 0.04])
BOX_CENTRE = np.array([0.50, 0.10, 0.02])


def box_volume_points(extents, count: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-0.5, 0.5, (count, 3)) * np.asarray(extents)


def box_surface_points(extents, count: int, seed: int = 0) -> np.ndarray:
    """Uniform-ish samples on the six faces (what a depth camera sees of a box, plus the hidden faces)."""
    rng = np.random.default_rng(seed)
    points = rng.uniform(-0.5, 0.5, (count, 3))
    face = rng.integers(0, 3, count)
    points[np.arange(count), face] = rng.choice([-0.5, 0.5], count)
    return points * np.asarray(extents)


def yaw_of(T: np.ndarray) -> float:
    return float(np.arctan2(T[1, 0], T[0, 0]))


def angle_between(a: float, b: float) -> float:
    return float(abs(np.angle(np.exp(1j * (a - b)))))


ROBOT_BASE = (0.0, 0.0, 0.0)


# Of the four yaws describing the box, the frame takes the one whose +x points most nearly at the
# facing point: from the box centre, the robot base lies at -168.7 deg and the camera at -144.5 deg.
@pytest.mark.parametrize("facing_point, true_yaw_deg, expected_yaw_deg, expected_extents", [
    (ROBOT_BASE, 0.0, 180.0, [0.10, 0.06]),
    (ROBOT_BASE, 17.0, 17.0 - 180.0, [0.10, 0.06]),
    (ROBOT_BASE, -40.0, -130.0, [0.06, 0.10]),      # the short side faces the base: extents swap
    (ROBOT_BASE, 60.0, 150.0, [0.06, 0.10]),
    (CAMERA_POSITION, 0.0, 180.0, [0.10, 0.06]),
    (CAMERA_POSITION, 143.0, 143.0 - 270.0, [0.06, 0.10]),
])
def test_estimate_properties_recovers_extents_and_a_yaw_facing_the_point(facing_point, true_yaw_deg,
                                                                          expected_yaw_deg, expected_extents):
    T_true = yaw_matrix(np.radians(true_yaw_deg), BOX_CENTRE)
    points = transform_points(T_true, box_volume_points(BOX_EXTENTS, 4000))
    props = estimate_properties("block", points, facing_point)

    assert props.label == "block"
    assert props.points == 4000
    assert np.degrees(angle_between(yaw_of(props.T_world_object), np.radians(expected_yaw_deg))) < 1.0
    np.testing.assert_allclose(props.extents[:2], expected_extents, atol=0.002)
    # z extent is the 1st..99th percentile span of the heights
    assert props.extents[2] == pytest.approx(0.98 * BOX_EXTENTS[2], abs=0.002)
    np.testing.assert_allclose(props.T_world_object[:3, 3], BOX_CENTRE, atol=0.002)
    # gravity aligned: the frame's z is world up
    np.testing.assert_allclose(props.T_world_object[:3, 2], [0, 0, 1], atol=1e-9)


def test_default_facing_point_is_the_robot_base():
    points = transform_points(yaw_matrix(-40.0 * np.pi / 180, BOX_CENTRE), box_volume_points(BOX_EXTENTS, 2000))
    np.testing.assert_allclose(estimate_properties("block", points).T_world_object,
                               estimate_properties("block", points, ROBOT_BASE).T_world_object)


@pytest.mark.parametrize("facing_point", [ROBOT_BASE, CAMERA_POSITION, (1.0, 0.5, 0.0)])
def test_frame_x_axis_points_towards_the_facing_point(facing_point):
    points = transform_points(yaw_matrix(0.6, BOX_CENTRE), box_volume_points(BOX_EXTENTS, 2000))
    T = estimate_properties("block", points, facing_point).T_world_object
    to_point = (np.asarray(facing_point, float) - T[:3, 3])[:2]
    cos_angle = T[:2, 0] @ to_point / np.linalg.norm(to_point)
    assert cos_angle >= np.cos(np.radians(45.0))


def test_estimate_properties_refuses_too_few_points():
    with pytest.raises(ValueError, match=f"need {MIN_POINTS}"):
        estimate_properties("crumb", box_volume_points(BOX_EXTENTS, MIN_POINTS - 1), CAMERA_POSITION)


def test_reach_down_keeps_the_top_and_footprint_and_moves_the_bottom():
    top_seen = estimate_properties("bottle top", transform_points(yaw_matrix(0.3, [0.5, 0.2, 0.16]),
                                                                  box_volume_points(BOX_EXTENTS, 500)), CAMERA_POSITION)
    whole = reach_down(top_seen, 0.0)
    top = top_seen.T_world_object[2, 3] + top_seen.extents[2] / 2
    assert whole.T_world_object[2, 3] - whole.extents[2] / 2 == pytest.approx(0.0)
    assert whole.T_world_object[2, 3] + whole.extents[2] / 2 == pytest.approx(top)
    np.testing.assert_allclose(whole.extents[:2], top_seen.extents[:2])
    np.testing.assert_allclose(whole.T_world_object[:3, :2], top_seen.T_world_object[:3, :2])
    assert top_seen.T_world_object[2, 3] == pytest.approx(0.16, abs=0.002)      # the original is left as it was


def test_as_dict_is_plain_data():
    props = estimate_properties("block", transform_points(yaw_matrix(0.0, BOX_CENTRE),
                                                          box_volume_points(BOX_EXTENTS, 500)), CAMERA_POSITION)
    doc = props.as_dict()
    assert doc["label"] == "block" and doc["points"] == 500
    assert isinstance(doc["extents"], list) and len(doc["T_world_object"]) == 4


def test_model_points_are_in_the_object_frame():
    T = yaw_matrix(0.4, BOX_CENTRE)
    model = model_points_in_object(transform_points(T, box_surface_points(BOX_EXTENTS, 3000)), T)
    # voxel downsampling thins the cloud but the points stay within the box's half extents
    assert 200 < len(model) < 3000
    assert np.all(np.abs(model) <= BOX_EXTENTS / 2 + 1e-9)
    np.testing.assert_allclose(model.min(axis=0), -BOX_EXTENTS / 2, atol=0.004)
    np.testing.assert_allclose(model.max(axis=0), BOX_EXTENTS / 2, atol=0.004)


def test_relative_pose_is_master_inverse_times_slave():
    master = yaw_matrix(0.5, [0.6, 0.1, 0.0])
    slave = yaw_matrix(0.8, [0.7, 0.1, 0.05])
    relative = relative_pose(master, slave)
    np.testing.assert_allclose(master @ relative, slave, atol=1e-12)
    assert yaw_of(relative) == pytest.approx(0.3)


# ---- tracking ----------------------------------------------------------------------------------
TRACK_EXTENTS = np.array([0.08, 0.05, 0.04])
START_YAW = 0.2
LOST_FRAME = 4


def true_pose(frame: int, step_m: float, step_deg: float) -> np.ndarray:
    return yaw_matrix(START_YAW + np.radians(step_deg) * frame, [0.50 + step_m * frame, 0.01 * frame, 0.02])


def tracking_case(step_m: float, step_deg: float, frames: int = 8):
    T_start = true_pose(0, step_m, step_deg)
    model = model_points_in_object(transform_points(T_start, box_surface_points(TRACK_EXTENTS, 3000, seed=1)),
                                   T_start)
    truth = [true_pose(k, step_m, step_deg) for k in range(frames)]
    # each frame is a fresh sample of the surface, as a new depth image would be
    clouds = [transform_points(T, box_surface_points(TRACK_EXTENTS, 2000, seed=10 + k)) for k, T in enumerate(truth)]
    return model, T_start, truth, clouds


@pytest.mark.parametrize("step_m, step_deg", [(0.03, 3.0), (0.02, -2.0), (0.0, 0.0)])
def test_track_object_follows_known_rigid_motion(step_m, step_deg):
    model, T_start, truth, clouds = tracking_case(step_m, step_deg)
    track = track_object(model, clouds, T_start)
    assert len(track.poses) == len(clouds)
    for pose, T in zip(track.poses, truth):
        assert np.linalg.norm(pose[:3, 3] - T[:3, 3]) < 0.003
        assert np.degrees(rotation_angle(pose, T)) < 1.5
    assert np.all(track.fitness > 0.9)
    assert np.all(track.rmse < 0.004)


@pytest.mark.parametrize("lost_points", [0, MIN_POINTS - 1])
def test_track_object_holds_the_pose_through_frames_with_too_few_points(lost_points):
    model, T_start, truth, clouds = tracking_case(0.03, 3.0)
    clouds[LOST_FRAME] = clouds[LOST_FRAME][:lost_points]
    track = track_object(model, clouds, T_start)
    np.testing.assert_array_equal(track.poses[LOST_FRAME], track.poses[LOST_FRAME - 1])
    assert track.fitness[LOST_FRAME] == 0.0
    assert np.isnan(track.rmse[LOST_FRAME])
    # the track picks the object up again on the next frame
    for k in (LOST_FRAME + 1, len(clouds) - 1):
        assert np.linalg.norm(track.poses[k][:3, 3] - truth[k][:3, 3]) < 0.003
        assert track.fitness[k] > 0.9


def test_track_object_returns_copies_not_the_start_pose_itself():
    model, T_start, _, clouds = tracking_case(0.0, 0.0, frames=2)
    track = track_object(model, [np.zeros((0, 3))] + clouds[1:], T_start)
    assert track.poses[0] is not T_start
    np.testing.assert_array_equal(track.poses[0], T_start)


def test_track_object_reports_invert_consistent_poses():
    model, T_start, truth, clouds = tracking_case(0.01, 1.0, frames=3)
    track = track_object(model, clouds, T_start)
    # the model transformed by the tracked pose lands on the observed cloud
    placed = transform_points(track.poses[-1], model)
    observed_local = transform_points(invert(truth[-1]), placed)
    assert np.all(np.abs(observed_local) <= TRACK_EXTENTS / 2 + 0.004)
    np.testing.assert_array_equal(track.poses[-1][3], [0.0, 0.0, 0.0, 1.0])
