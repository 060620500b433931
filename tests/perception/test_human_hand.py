"""The "human" hand tracker: MediaPipe on real frames, and a gripper track from an RGB-D recording.

The real video (a right hand, RGB only) lives in the shared folder beside the project; it is read
there, never copied. MediaPipe is installed by `make test` (the `hands` extra), so nothing skips.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vlmimic_pipeline.geometry import make_matrix, pose_to_matrix, transform_points
from vlmimic_pipeline.perception.hand import HAND_TRACKERS
from vlmimic_pipeline.perception.hand_retarget import INDEX_TIP, THUMB_TIP
from tests.shared_data import HAND_VIDEO

REAL_VIDEO = HAND_VIDEO
WIDTH, HEIGHT = 320, 180
FOCAL = 0.5 * WIDTH / math.tan(math.radians(65.0) / 2)
K = np.array([[FOCAL, 0.0, WIDTH / 2], [0.0, FOCAL, HEIGHT / 2], [0.0, 0.0, 1.0]])
PLANE_M = 0.45
# a camera looking straight down from 0.8 m: the depth plane is the world's z = 0.35 plane
T_WORLD_CAMERA = make_matrix(np.diag([1.0, -1.0, -1.0]), [0.2, -0.1, 0.8])


def real_frames(indices, width: int = WIDTH) -> list[np.ndarray]:
    """RGB frames of the shared real video, resized to ``width``; fails (not skips) without it."""
    import cv2

    if not REAL_VIDEO.is_file():
        pytest.fail(f"{REAL_VIDEO}: the shared real hand video is missing; the human-hand tests need it "
                    "(it lives in ../shared/videos beside the project)")
    capture = cv2.VideoCapture(str(REAL_VIDEO))
    frames, wanted, index = [], sorted(indices), 0
    while wanted and index <= wanted[-1]:
        ok, bgr = capture.read()
        if not ok:
            break
        if index in wanted:
            height = round(bgr.shape[0] * width / bgr.shape[1])
            frames.append(cv2.cvtColor(cv2.resize(bgr, (width, height), interpolation=cv2.INTER_AREA),
                                       cv2.COLOR_BGR2RGB))
        index += 1
    capture.release()
    assert len(frames) == len(indices), f"{REAL_VIDEO}: could only read {len(frames)} of frames {indices}"
    return frames


def test_package_imports_without_mediapipe():
    """The tracker's module loads and registers even where MediaPipe cannot be imported."""
    code = ("import sys; sys.modules['mediapipe'] = None\n"
            "from vlmimic_pipeline.perception import human_hand\n"
            "from vlmimic_pipeline.perception.hand import HAND_TRACKERS\n"
            "assert 'human' in HAND_TRACKERS\n"
            "try:\n    human_hand.MediapipeHandDetector()\n"
            "except human_hand.HandModelUnavailable as e:\n    print('unavailable', e)\n")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert "unavailable" in result.stdout and "mediapipe==0.10.14" in result.stdout


def test_tracker_is_registered_as_a_human_pixel_tracker():
    from vlmimic_pipeline.perception.human_hand import HumanHandTracker

    assert HAND_TRACKERS["human"] is HumanHandTracker
    assert HumanHandTracker.kind == "human" and HumanHandTracker.privileged is False


@pytest.fixture(scope="module")
def detector():
    from vlmimic_pipeline.perception.human_hand import MediapipeHandDetector

    with MediapipeHandDetector() as model:
        yield model


@pytest.mark.parametrize("index", [0, 150, 300, 450, 600])
def test_mediapipe_finds_the_right_hand_in_real_frames(index):
    from vlmimic_pipeline.perception.human_hand import MediapipeHandDetector

    (frame,) = real_frames([index], width=640)
    with MediapipeHandDetector(static_images=True) as model:
        hand = model.detect(frame)
    assert hand is not None, f"no hand found in frame {index} of {REAL_VIDEO}"
    assert hand.handedness == "right"           # the video's README: a right hand, not mirrored
    assert hand.score > 0.8
    height, width = frame.shape[:2]
    assert np.all((hand.uv >= -0.05 * width) & (hand.uv <= [1.05 * width, 1.05 * height]))
    assert 20 < hand.scale_px < height          # a real hand's size, not a degenerate point


def test_consecutive_real_frames_track_smoothly(detector):
    frames = real_frames(list(range(200, 212)), width=640)
    hands = [detector.detect(f) for f in frames]
    assert all(h is not None for h in hands)
    steps = [np.linalg.norm(b.uv - a.uv, axis=1).mean() for a, b in zip(hands, hands[1:])]
    assert np.median(steps) < 0.1 * np.median([h.scale_px for h in hands])


@pytest.fixture(scope="module")
def rgbd_recording(tmp_path_factory) -> Path:
    """Ten real frames over a synthetic depth plane, with a camera pose and no /hand/pose channel."""
    from vlmimic_pipeline.io.mcap_video import DemoVideoWriter

    path = tmp_path_factory.mktemp("human") / "human_hand_plane.mcap"
    depth = np.full((HEIGHT, WIDTH), PLANE_M, np.float32)
    depth[:, :12] = 0.0                                  # a strip the sensor missed
    with DemoVideoWriter(path, width=WIDTH, height=HEIGHT, K=K, fps=30.0, source="test") as writer:
        for i, rgb in enumerate(real_frames(list(range(300, 310)))):
            writer.add_frame(i * 33_333_333, rgb, depth, T_WORLD_CAMERA)
    return path


@pytest.fixture(scope="module")
def tracked(rgbd_recording):
    from vlmimic_pipeline.io.mcap_video import DemoVideo
    from vlmimic_pipeline.perception.hand import make_hand_tracker

    video = DemoVideo(rgbd_recording)
    assert not video.info.has_hand_pose
    frames = list(video.frames())
    return frames, make_hand_tracker("human").track(frames)


def test_rgbd_recording_yields_a_gripper_trajectory(tracked):
    frames, estimates = tracked
    assert len(estimates) == len(frames) and all(e is not None for e in estimates)
    poses = np.array([e.pose7 for e in estimates])
    assert np.all(np.isfinite(poses))
    np.testing.assert_allclose(np.linalg.norm(poses[:, 3:], axis=1), 1.0, atol=1e-9)
    # every TCP lies on the world plane the depth shows (z = 0.8 - 0.45), a finger radius behind it
    np.testing.assert_allclose(poses[:, 2], 0.8 - PLANE_M - 0.008, atol=0.01)
    assert all(0.0 <= e.aperture_m <= 0.08 for e in estimates)


def test_estimate_tcp_projects_between_thumb_and_index(tracked):
    frames, estimates = tracked
    for frame, estimate in zip(frames, estimates):
        tcp_camera = transform_points(np.linalg.inv(T_WORLD_CAMERA), pose_to_matrix(estimate.pose7)[:3, 3])[0]
        pixel = K[:2, :2] @ (tcp_camera[:2] / tcp_camera[2]) + K[:2, 2]
        tips = estimate.details["landmarks_px"][[THUMB_TIP, INDEX_TIP]]
        # smoothing lags a little behind the raw landmarks; a hand's width is ~40 px here
        assert np.linalg.norm(pixel - tips.mean(axis=0)) < 0.25 * np.linalg.norm(
            estimate.details["landmarks_px"][9] - estimate.details["landmarks_px"][0]) + 3


def test_estimate_mask_gives_hand_points_on_the_plane(tracked):
    from vlmimic_pipeline.perception.pointcloud import backproject_world

    frames, estimates = tracked
    frame, estimate = frames[0], estimates[0]
    assert estimate.mask.shape == (HEIGHT, WIDTH) and estimate.mask.dtype == bool
    assert 200 < estimate.mask.sum() < 0.5 * WIDTH * HEIGHT
    points = backproject_world(frame.depth_m, frame.K, frame.T_world_camera, estimate.mask)
    assert len(points) > 100
    np.testing.assert_allclose(points[:, 2], 0.8 - PLANE_M, atol=1e-3)


# -- the inspection report (`vlmimic hands`) -------------------------------------------------------

def _check_report(summary: dict, out: Path, frames: int, gripper: str) -> None:
    import cv2

    assert summary["frames"] == frames and summary["detected"] == frames
    assert summary["gripper"] == gripper
    assert summary["jitter_px"]["median"] is not None and summary["jitter_px"]["p95"] >= summary["jitter_px"]["median"]
    sheet = cv2.imread(str(out / "contact_sheet.png"))
    assert sheet is not None and sheet.shape[0] > 100
    document = json.loads((out / "hands.json").read_text())
    assert len(document["per_frame"]) == frames
    assert all(r["mode"] == gripper for r in document["per_frame"])


def test_report_on_an_rgbd_recording_is_3d(rgbd_recording, tmp_path):
    from vlmimic_pipeline.perception.hand_report import hand_report

    summary = hand_report(rgbd_recording, tmp_path)
    _check_report(summary, tmp_path, 10, "3d")
    per_frame = json.loads((tmp_path / "hands.json").read_text())["per_frame"]
    assert all(len(r["pose7"]) == 7 and r["depth_landmarks"] > 10 for r in per_frame)


def test_report_on_an_rgb_mp4_is_2d(tmp_path):
    import cv2

    from vlmimic_pipeline.perception.hand_report import hand_report

    path = tmp_path / "clip.mp4"
    frames = real_frames(list(range(400, 406)), width=480)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, frames[0].shape[1::-1])
    for rgb in frames:
        writer.write(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    writer.release()
    summary = hand_report(path, tmp_path / "out")
    _check_report(summary, tmp_path / "out", 6, "2d")


def test_report_names_a_file_it_cannot_read(tmp_path):
    from vlmimic_pipeline.perception.hand_report import HandReportError, hand_report

    bad = tmp_path / "not_a_video.mp4"
    bad.write_bytes(b"hello")
    with pytest.raises(HandReportError, match="not_a_video.mp4"):
        hand_report(bad, tmp_path / "out")
