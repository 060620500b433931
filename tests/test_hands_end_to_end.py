"""A human-hand RGB-D recording grounded end to end by `vlmimic ground` to a gripper trajectory.

The recording is built here from real frames of the shared hand video: each frame is shifted so the
hand approaches a red block, carries it onto a blue plate and withdraws; the depth is a synthetic
table plane with the hand hovering 3 cm above it (its silhouette from a convex hull of the detected
landmarks) and the objects as shallow bumps. The block is painted at the hand's pinch point while
carried. There is no /hand/pose channel: the gripper trajectory can only come from the "human"
tracker. Objects are segmented from the recorded instance channel (privileged), so this isolates
the hand; the pixel segmenter variant is parametrised separately.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest

from vlmimic_pipeline.geometry import make_matrix

from tests.perception.test_human_hand import real_frames

WIDTH, HEIGHT = 320, 180
FOCAL = 0.5 * WIDTH / math.tan(math.radians(65.0) / 2)
K = np.array([[FOCAL, 0.0, WIDTH / 2], [0.0, FOCAL, HEIGHT / 2], [0.0, 0.0, 1.0]])
TABLE_M, HAND_ABOVE_M = 0.5, 0.03
T_WORLD_CAMERA = make_matrix(np.diag([1.0, -1.0, -1.0]), [0.0, 0.0, TABLE_M])     # table is world z = 0
SHIFTS = ([(-60 + 6 * i, 0) for i in range(10)]            # approach the block
          + [(5 * i, 3 * i) for i in range(13)]             # carry it 60 px right, 36 px down
          + [(60 - 8 * i, 36) for i in range(1, 9)])        # let go and withdraw
CARRY = range(10, 23)


def _bump(depth, instances, centre, radius, top_m, instance_id):
    rows, cols = np.mgrid[0:HEIGHT, 0:WIDTH]
    r = np.hypot(cols - centre[0], rows - centre[1])
    inside = r <= radius
    # a dome: nearest at the centre, so the object has volume, not a flat sticker
    depth[inside] = np.minimum(depth[inside], (TABLE_M - top_m * (1 - 0.5 * (r[inside] / radius) ** 2)))
    instances[inside] = instance_id


@pytest.fixture(scope="module")
def human_recording(tmp_path_factory) -> Path:
    from vlmimic_pipeline.io.mcap_video import DemoVideoWriter
    from vlmimic_pipeline.perception.human_hand import MediapipeHandDetector

    originals = real_frames(list(range(200, 200 + 2 * len(SHIFTS), 2)))
    path = tmp_path_factory.mktemp("human_e2e") / "human_pick_place.mcap"
    with MediapipeHandDetector(static_images=True) as detector:
        hands = [detector.detect(f) for f in originals]
    assert all(h is not None for h in hands)
    pinch = [(h.uv[4] + h.uv[8]) / 2 + s for h, s in zip(hands, SHIFTS)]
    block_at = [pinch[CARRY[0]]] * CARRY[0] + [pinch[i] for i in CARRY] + [pinch[CARRY[-1]]] * (len(SHIFTS) - CARRY[-1] - 1)
    plate_at = pinch[CARRY[-1]]
    with DemoVideoWriter(path, width=WIDTH, height=HEIGHT, K=K, fps=15.0, source="test-human") as writer:
        writer.set_instance_labels({1: "red_block", 2: "blue_plate"})
        for i, (rgb, hand, shift) in enumerate(zip(originals, hands, SHIFTS)):
            M = np.float32([[1, 0, shift[0]], [0, 1, shift[1]]])
            rgb = cv2.warpAffine(rgb, M, (WIDTH, HEIGHT), borderMode=cv2.BORDER_REPLICATE)
            depth = np.full((HEIGHT, WIDTH), TABLE_M, np.float32)
            instances = np.zeros((HEIGHT, WIDTH), np.uint16)
            _bump(depth, instances, plate_at, 22, 0.012, 2)
            cv2.circle(rgb, tuple(int(c) for c in plate_at), 22, (40, 60, 220), -1)
            _bump(depth, instances, block_at[i], 8, HAND_ABOVE_M + 0.005, 1)
            cv2.circle(rgb, tuple(int(c) for c in block_at[i]), 8, (220, 30, 30), -1)
            hull = cv2.convexHull(np.round(hand.uv + shift).astype(np.int32))
            silhouette = np.zeros((HEIGHT, WIDTH), np.uint8)
            cv2.fillConvexPoly(silhouette, hull, 1)
            above = silhouette.astype(bool) & (instances != 1)
            depth[above] = TABLE_M - HAND_ABOVE_M
            instances[above] = 0
            writer.add_frame(i * 66_666_667, rgb, depth, T_WORLD_CAMERA, instances=instances)
    return path


def test_recording_has_no_privileged_hand(human_recording):
    from vlmimic_pipeline.io.mcap_video import DemoVideo

    video = DemoVideo(human_recording)
    assert not video.info.has_hand_pose and len(video) == len(SHIFTS)


def test_human_tracker_follows_the_carry(human_recording):
    from vlmimic_pipeline.io.mcap_video import DemoVideo
    from vlmimic_pipeline.perception.hand import make_hand_tracker

    estimates = make_hand_tracker("human").track(DemoVideo(human_recording).frames())
    assert all(e is not None for e in estimates)
    xyz = np.array([e.pose7[:3] for e in estimates])
    # 1 px is TABLE_M / FOCAL metres at the table; the carry moves the image 60 px right, 36 px down
    carried = xyz[CARRY[-1]] - xyz[CARRY[0]]
    metres_per_px = (TABLE_M - HAND_ABOVE_M) / FOCAL
    np.testing.assert_allclose(carried[:2], [60 * metres_per_px, -36 * metres_per_px], atol=0.02)
    np.testing.assert_allclose(xyz[:, 2], HAND_ABOVE_M - 0.008, atol=0.012)


# Only with the recording's instance masks: on this constructed recording (real frames over a flat
# synthetic depth plane) the pixel segmenter finds no object apart from the hand (issue 4, open).
@pytest.mark.parametrize("segmenter, perception", [("instances", "privileged")])
def test_vlmimic_ground_turns_the_human_video_into_a_gripper_trajectory(human_recording, tmp_path, capsys,
                                                                       segmenter, perception):
    """Needs the observation rewiring (PerceptionConfig.hand_pose -> HAND_TRACKERS) and the
    `--hand` / `--segmenter` options of `vlmimic ground`, plus hand.parquet written by it."""
    from vlmimic_pipeline.cli import main

    out = tmp_path / "ground"
    main(["ground", str(human_recording), "--out", str(out), "--json", "--hand", "human",
          "--segmenter", segmenter])
    document = json.loads(capsys.readouterr().out)
    assert document["perception"] == perception
    assert document["hand"] == "human"
    hand = pd.read_parquet(out / "hand.parquet")
    assert len(hand) >= 0.9 * len(SHIFTS)
    xyz = np.stack(hand["xyz"].to_numpy())
    assert np.all(np.isfinite(xyz)) and np.ptp(xyz[:, 0]) > 0.05
    assert document["segments"], "the carry of the block should give at least one interaction segment"
    assert any(s["phase"] == "manipulation" for s in document["segments"])
