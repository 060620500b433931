"""Back-projection of depth images and the recorded-instance segmenter, on hand-made images."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from vlmimic_pipeline.geometry import make_matrix
from vlmimic_pipeline.perception.pointcloud import backproject, backproject_world
from vlmimic_pipeline.perception.segmentation import (
    SEGMENTERS, FrameObservation, RecordedInstanceSegmenter, make_segmenter, observe_frame)

WIDTH, HEIGHT = 320, 240
FOCAL = 0.5 * HEIGHT / math.tan(math.radians(60.0) / 2)     # vertical FOV 60 deg
K = np.array([[FOCAL, 0.0, WIDTH / 2], [0.0, FOCAL, HEIGHT / 2], [0.0, 0.0, 1.0]])
# a camera 1 m above the table looking straight down: OpenCV x -> world x, y -> world -y, z -> world -z
T_WORLD_DOWNWARD_CAMERA = make_matrix(np.diag([1.0, -1.0, -1.0]), [0.5, 0.0, 1.0])


def flat_depth(depth_m: float) -> np.ndarray:
    return np.full((HEIGHT, WIDTH), depth_m, dtype=np.float32)


@pytest.mark.parametrize("depth_m", [0.3, 1.5])
def test_flat_depth_gives_every_pixel_at_that_depth(depth_m):
    points = backproject(flat_depth(depth_m), K)
    assert points.shape == (HEIGHT * WIDTH, 3)
    np.testing.assert_allclose(points[:, 2], depth_m, atol=1e-6)


@pytest.mark.parametrize("row, col", [(0, 0), (HEIGHT // 2, WIDTH // 2), (HEIGHT - 1, WIDTH - 1), (17, 250)])
def test_pixel_back_projects_through_the_pinhole(row, col):
    depth = flat_depth(2.0)
    points = backproject(depth, K)
    point = points[row * WIDTH + col]          # np.nonzero walks rows then columns
    expected = [(col - K[0, 2]) * 2.0 / FOCAL, (row - K[1, 2]) * 2.0 / FOCAL, 2.0]
    np.testing.assert_allclose(point, expected, atol=1e-6)


def test_zero_depth_pixels_are_dropped():
    depth = flat_depth(1.0)
    depth[:, :100] = 0.0
    points = backproject(depth, K)
    assert len(points) == HEIGHT * (WIDTH - 100)
    assert points[:, 0].min() == pytest.approx((100 - K[0, 2]) / FOCAL, abs=1e-9)


def test_mask_selects_only_its_pixels():
    mask = np.zeros((HEIGHT, WIDTH), bool)
    mask[10:20, 30:35] = True
    points = backproject(flat_depth(1.0), K, mask)
    assert len(points) == 50
    assert points[:, 0].min() == pytest.approx((30 - K[0, 2]) / FOCAL, abs=1e-9)
    assert points[:, 1].max() == pytest.approx((19 - K[1, 2]) / FOCAL, abs=1e-9)


@pytest.mark.parametrize("stride", [2, 3])
def test_stride_keeps_full_resolution_pixel_coordinates(stride):
    points = backproject(flat_depth(1.0), K, stride=stride)
    assert len(points) == math.ceil(HEIGHT / stride) * math.ceil(WIDTH / stride)
    # the second kept column is original column `stride`, not column 1
    xs = np.unique(points[:, 0])
    assert xs[1] - xs[0] == pytest.approx(stride / FOCAL, rel=1e-9)


def test_world_points_of_a_downward_camera_lie_on_the_table():
    points = backproject_world(flat_depth(1.0), K, T_WORLD_DOWNWARD_CAMERA)
    np.testing.assert_allclose(points[:, 2], 0.0, atol=1e-6)
    # the image centre lies under the camera; image right is world +x, image down is world -y
    centre = points[(HEIGHT // 2) * WIDTH + WIDTH // 2]
    np.testing.assert_allclose(centre, [0.5, 0.0, 0.0], atol=1e-9)
    right_edge = points[(HEIGHT // 2) * WIDTH + WIDTH - 1]
    assert right_edge[0] > 0.5
    bottom = points[(HEIGHT - 1) * WIDTH + WIDTH // 2]
    assert bottom[1] < 0.0


def test_world_points_without_a_camera_pose_stay_in_the_camera_frame():
    depth = flat_depth(0.8)
    np.testing.assert_array_equal(backproject_world(depth, K, None), backproject(depth, K))


# ---- segmentation ------------------------------------------------------------------------------
def instance_frame(instances: np.ndarray | None, depth_m: float = 1.0) -> SimpleNamespace:
    return SimpleNamespace(index=7, instances=instances, depth_m=flat_depth(depth_m), K=K,
                           T_world_camera=T_WORLD_DOWNWARD_CAMERA)


def two_object_instances() -> np.ndarray:
    ids = np.zeros((HEIGHT, WIDTH), np.int32)
    ids[0:10, 0:10] = 1        # block: 100 px
    ids[50:60, 50:54] = 2      # gripper: 40 px
    ids[100:102, 0:5] = 3      # robot: 10 px, ignored
    return ids


def test_instance_masks_skip_the_robot():
    masks = RecordedInstanceSegmenter().masks(instance_frame(two_object_instances()),
                                              {1: "block", 2: "gripper", 3: "robot"})
    assert sorted(masks) == ["block", "gripper"]
    assert masks["block"].sum() == 100
    assert masks["gripper"].sum() == 40


def test_instance_segmenter_without_the_channel_says_what_is_missing():
    with pytest.raises(ValueError, match="/camera/instances"):
        RecordedInstanceSegmenter().masks(instance_frame(None), {1: "block"})


def test_make_segmenter_rejects_unknown_names_listing_known_ones():
    assert "instances" in SEGMENTERS
    assert make_segmenter("instances").privileged is True
    with pytest.raises(ValueError, match="known: .*instances"):
        make_segmenter("sam-9000")


def test_observe_frame_back_projects_each_mask_into_the_world():
    observation = observe_frame(instance_frame(two_object_instances()), make_segmenter("instances"),
                                {1: "block", 2: "gripper", 3: "robot"})
    assert observation.index == 7
    assert observation.pixels == {"block": 100, "gripper": 40}
    assert observation.points["block"].shape == (100, 3)
    np.testing.assert_allclose(observation.points["block"][:, 2], 0.0, atol=1e-6)
    assert observation.object_labels() == ["block"]
    assert len(observation.hand_points()) == 40


@pytest.mark.parametrize("labels, hand_count", [
    (("hand", "block"), 3),
    (("gripper", "block"), 3),
    (("block", "plate"), 0),
])
def test_frame_observation_finds_the_hand_under_either_name(labels, hand_count):
    points = {label: np.zeros((3, 3)) for label in labels}
    frame = FrameObservation(0, points, {label: 3 for label in labels})
    assert len(frame.hand_points()) == hand_count
    assert frame.hand_points().shape[1] == 3
    assert "block" in frame.object_labels()
    assert not set(frame.object_labels()) & {"hand", "gripper"}
