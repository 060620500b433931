"""The "gripper_icp" tracker on synthetic depth frames rendered from the gripper's own URDF model."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vlmimic_pipeline.geometry import make_matrix, matrix_to_pose, pose_to_matrix, rotation_angle, transform_points
from vlmimic_pipeline.perception import gripper_tracking
from vlmimic_pipeline.perception.gripper_tracking import (
    GripperICPTracker, gripper_mask, icp, load_gripper_model, visible_points)
from vlmimic_pipeline.perception.hand import HAND_TRACKERS

W, H, F = 160, 120, 200.0
K = np.array([[F, 0, W / 2], [0, F, H / 2], [0, 0, 1.0]])
TABLE_Z = 1.0


def render(T_camera_tcp: np.ndarray, opening: float, index: int = 0):
    """Depth and colour of the gripper over a table (camera looking down), by z-buffered splats."""
    depth = np.full((H, W), TABLE_Z, np.float32)
    color = np.zeros((H, W, 3), np.uint8)
    color[:] = (184, 148, 107)
    points = transform_points(T_camera_tcp, load_gripper_model(spacing=0.0012).points(opening))
    u = np.round(points[:, 0] / points[:, 2] * F + W / 2).astype(int)
    v = np.round(points[:, 1] / points[:, 2] * F + H / 2).astype(int)
    inside = (u >= 0) & (u < W) & (v >= 0) & (v < H)
    for uu, vv, z in sorted(zip(u[inside], v[inside], points[inside, 2]), key=lambda t: -t[2]):
        if z < depth[vv, uu]:
            depth[vv, uu] = z
            color[vv, uu] = (235, 235, 235)
    return SimpleNamespace(index=index, color=color, depth_m=depth, K=K, T_world_camera=None, instances=None,
                           hand_pose=None, hand_aperture_m=None)


def pose_at(i: int) -> np.ndarray:
    """Fingers tilted 70 degrees off the viewing axis (so the camera sees them), turning and sliding per frame."""
    R = Rotation.from_euler("zx", [20 + 4 * i, 70], degrees=True).as_matrix()   # fingers in view
    return make_matrix(R, [-0.05 + 0.01 * i, 0.02, 0.78])


def test_gripper_icp_is_registered_and_not_privileged():
    assert "gripper_icp" in HAND_TRACKERS
    assert HAND_TRACKERS["gripper_icp"].privileged is False


def test_model_opening_moves_only_the_fingers():
    model = load_gripper_model()
    closed, open_ = model.points(0.0), model.points(0.08)
    moved = np.linalg.norm(open_ - closed, axis=1) > 1e-9
    assert 0 < moved.sum() < len(closed)
    assert np.allclose(np.abs((open_ - closed)[moved][:, 1]), 0.04)


@pytest.fixture(scope="module")
def tracked():
    openings = [0.07, 0.07, 0.05, 0.03]
    frames = [render(pose_at(i), o, i) for i, o in enumerate(openings)]
    # seeded 1 cm and a few degrees off the first pose: the test covers following, not the global search
    seed = pose_at(0) @ make_matrix(Rotation.from_euler("xyz", [3, -3, 4], degrees=True).as_matrix(), [0.01, 0, 0])
    return frames, openings, GripperICPTracker(initial_pose7=matrix_to_pose(seed)).track(frames)


def test_tracks_pose_and_opening(tracked):
    frames, openings, estimates = tracked
    for i, (estimate, opening) in enumerate(zip(estimates, openings)):
        assert estimate is not None, f"frame {i} lost"
        T = pose_to_matrix(estimate.pose7)
        truth = pose_at(i)
        assert np.linalg.norm(T[:3, 3] - truth[:3, 3]) < 0.008      # two 4 mm pixels
        half_turn = np.diag([-1.0, -1.0, 1.0, 1.0])          # the fingers are alike
        assert min(rotation_angle(truth, T), rotation_angle(truth, T @ half_turn)) < np.radians(6)
        assert abs(estimate.aperture_m - opening) <= 0.012     # 4 mm pixels at this range


def test_mask_covers_the_gripper_and_not_the_table(tracked):
    frames, _, estimates = tracked
    gripper = frames[0].depth_m < TABLE_Z - 0.01
    mask = estimates[0].mask
    assert (mask & gripper).sum() >= 0.9 * gripper.sum()
    assert (mask & ~gripper).sum() <= 0.05 * gripper.sum()


def test_recorded_pose_gives_the_same_mask():
    frame = render(pose_at(0), 0.07)
    mask = gripper_mask(frame, matrix_to_pose(pose_at(0)), 0.07)
    gripper = frame.depth_m < TABLE_Z - 0.01
    assert (mask & gripper).sum() >= 0.95 * gripper.sum()


def test_no_gripper_in_view_gives_none():
    empty = render(make_matrix(np.eye(3), [5.0, 5.0, 0.5]), 0.05)
    assert GripperICPTracker().track([empty]) == [None]


def test_visible_points_keep_the_camera_facing_layer():
    def layer(n, z):
        grid = np.stack(np.meshgrid(np.linspace(-0.05, 0.05, n), np.linspace(-0.05, 0.05, n)), -1).reshape(-1, 2)
        return np.c_[grid, np.full(len(grid), z)]

    near, far = layer(80, 0.50), layer(20, 0.55)          # a dense sheet, and one 5 cm behind it
    seen = visible_points(np.concatenate([near, far]), None, K, (H, W))
    assert set(seen) == set(range(len(near)))


@pytest.mark.parametrize("turn_deg", [70, 110, 150, 250])
def test_global_search_finds_a_gripper_seen_from_above(turn_deg):
    # approach axis 30 degrees off the view, as the demos' camera sees a top-down grasp: the palm's
    # back and the wrist, hardly a finger; ICP started at the model's centre (not its visible side) slid off
    R = Rotation.from_euler("zx", [turn_deg, 30], degrees=True).as_matrix()
    truth = make_matrix(R, [0.01, -0.02, 0.85])
    estimate = GripperICPTracker().track([render(truth, 0.06)])[0]
    assert estimate is not None
    assert np.linalg.norm(pose_to_matrix(estimate.pose7)[:3, 3] - truth[:3, 3]) < 0.008


@pytest.mark.parametrize("slide", [[0.0, 0.015, 0.0], [0.0, 0.0, 0.012], [0.008, -0.008, 0.0]])
def test_icp_recovers_a_slide_along_the_faces_the_camera_sees(slide):
    model = load_gripper_model()
    tree = model.tree(0.06)
    T_camera_tcp = pose_at(0)
    seen = visible_points(transform_points(T_camera_tcp, tree.data), None, K, (H, W))
    observed = tree.data[seen]                       # the camera-facing side, in the TCP frame
    start = make_matrix(np.eye(3), slide)            # a start that has slid along the faces
    T, fitness, _ = icp(observed, tree, start, distances=(0.02, 0.01, 0.005))
    assert fitness > 0.95
    assert np.linalg.norm(T[:3, 3]) < 0.001 and rotation_angle(T, np.eye(4)) < np.radians(0.5)


def test_a_still_gripper_is_followed_from_its_last_pose_alone(monkeypatch):
    # once a followed frame has set the bar, a first fit as good as it is kept: one start and the
    # opening refinement per frame, not all six starts
    frames = [render(pose_at(0), 0.06, i) for i in range(4)]
    tracker = GripperICPTracker(initial_pose7=matrix_to_pose(pose_at(0)))
    fits_per_frame, fit = [], GripperICPTracker._fit

    def counting_fit(self, *args, **kwargs):
        fits_per_frame[-1] += 1
        return fit(self, *args, **kwargs)

    monkeypatch.setattr(GripperICPTracker, "_fit", counting_fit)
    monkeypatch.setattr(gripper_tracking, "FOLLOW_GOOD", 1.01)     # only the last frame's score can stop early
    tracker.reset()
    for frame in frames:
        fits_per_frame.append(0)
        assert tracker.step(frame) is not None
    assert fits_per_frame[0] == 6         # no bar yet: the last pose and four shifts, then the refinement
    assert fits_per_frame[1:] == [2, 2, 2]


def test_the_opening_is_observed_only_with_the_fingers_in_view(tracked):
    _, _, estimates = tracked
    assert all(e.details["opening_observed"] for e in estimates)       # fingers tilted into view
    # seen from behind, the palm (6 x 20 cm) hides the fingers at any opening: the estimate is the last one
    behind = make_matrix(Rotation.from_euler("z", 30, degrees=True).as_matrix(), [0.0, 0.0, 0.75])
    frames = [render(behind, 0.07, 0), render(behind, 0.03, 1)]
    estimates = GripperICPTracker(initial_pose7=matrix_to_pose(behind)).track(frames)
    assert all(e is not None and not e.details["opening_observed"] for e in estimates)


@pytest.mark.parametrize("second_index, searched", [(20, True), (1, False)])
def test_a_poor_fit_frames_apart_is_checked_by_a_search(monkeypatch, second_index, searched):
    # keyframes: over skipped frames the last pose can be far off, and a fit of one face passed on
    # the suite's demos (scores 0.0-0.36); such a fit is searched again, the next frame's is not
    follow, search, calls = GripperICPTracker._follow, GripperICPTracker._search, []

    def poor_follow(self, *args, **kwargs):
        fit = follow(self, *args, **kwargs)
        self._last_score = 0.1
        return fit

    def counting_search(self, *args, **kwargs):
        calls.append(kwargs.get("rotations") is not None)
        return search(self, *args, **kwargs)

    monkeypatch.setattr(GripperICPTracker, "_follow", poor_follow)
    monkeypatch.setattr(GripperICPTracker, "_search", counting_search)
    frames = [render(pose_at(0), 0.07, 0), render(pose_at(1), 0.07, second_index)]
    estimates = GripperICPTracker(initial_pose7=matrix_to_pose(pose_at(0))).track(frames)
    assert calls[:1] == ([True] if searched else [])        # the last orientation first: one fit per cluster
    assert np.linalg.norm(pose_to_matrix(estimates[1].pose7)[:3, 3] - pose_at(1)[:3, 3]) < 0.008


@pytest.mark.parametrize("indices, found", [((0, 1, 2, 3), 3), ((0, 5, 6, 7), 2)])
def test_the_gripper_is_followed_back_in_time_from_a_later_pose(indices, found):
    # frames before the one the gripper was found in, newest first; a jump in the indices ends it
    frames = [render(pose_at(i), 0.07, index) for i, index in enumerate(indices)]
    tracker = GripperICPTracker(initial_pose7=matrix_to_pose(pose_at(3)))
    tracker.reset()
    later = tracker.step(frames[3])
    history = [T.copy() for T in tracker._history]
    back = tracker.track_back(frames[2::-1], later, indices[3])
    assert len(back) == found
    for estimate, i in zip(back, (2, 1, 0)):
        assert np.linalg.norm(pose_to_matrix(estimate.pose7)[:3, 3] - pose_at(i)[:3, 3]) < 0.008
    assert all(np.allclose(a, b) for a, b in zip(tracker._history, history))   # forward state untouched


class SyntheticVideo:
    """Rendered frames behind the `DemoVideo` calls observe_video makes (no recorded channels)."""

    info = SimpleNamespace(path="synthetic", has_hand_pose=False, has_instances=False)
    instance_labels: dict = {}

    def __init__(self, frames):
        self._frames = frames

    def frames(self, indices=None):
        return iter(self._frames if indices is None else [self._frames[i] for i in sorted(indices)])

    def stamps_ns(self):
        return np.arange(len(self._frames)) * 66_666_667


@pytest.mark.parametrize("backfill", [45, 0])
def test_frames_missed_before_the_gripper_is_found_are_filled_and_its_pixels_are_no_object(monkeypatch, backfill):
    from vlmimic_pipeline.grounding import observation as observation_module
    from vlmimic_pipeline.grounding.observation import PerceptionConfig, observe_video

    search = GripperICPTracker._search
    # the search misses the gripper in frame 0, then waits its cooldown (4 frames) and finds it in frame 5
    monkeypatch.setattr(GripperICPTracker, "_search", lambda self, world, candidates, frame, rotations=None:
                        None if frame.index == 0 else search(self, world, candidates, frame, rotations))
    monkeypatch.setattr(observation_module, "BACKFILL_FRAMES", backfill)
    video = SyntheticVideo([render(pose_at(i), 0.07, i) for i in range(7)])
    observation = observe_video(video, PerceptionConfig(segmenter="pixels", hand_pose="gripper_icp"))
    assert [f.index for f in observation.frames] == list(range(7))
    missing = [i for i, pose in enumerate(observation.hand_poses) if pose is None]
    if backfill:
        assert missing == [] and observation.object_labels() == []
        assert all(np.linalg.norm(pose[:3] - pose_at(i)[:3, 3]) < 0.008 for i, pose in enumerate(observation.hand_poses))
    else:
        assert missing == [0, 1, 2, 3, 4] and observation.object_labels()       # the gripper's pixels, as an object
