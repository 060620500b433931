"""Grounding error samples for the report, from grounded tables and a video's ground truth."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation

from vlmimic_pipeline.evaluation.grounding_errors import (
    MEASURES,
    boundary_errors,
    gripper_errors,
    grounding_error_samples,
    object_pose_errors,
)

TRUTH = {"segments": [{"start_frame": 0, "end_frame": 30}, {"start_frame": 30, "end_frame": 50}],
         "objects": [{"name": "block", "poses": [[0.5 + 0.01 * i, 0.0, 0.02, 0, 0, 0, 1] for i in range(5)]},
                     {"name": "plate", "poses": [[0.7, 0.1, 0.007, 0, 0, 0, 1]] * 5}]}


def test_boundary_errors_match_segments_by_order_in_frames():
    subtasks = pd.DataFrame({"subtask": [1, 0], "start_frame": [33, 1], "end_frame": [49, 30]})
    assert boundary_errors(subtasks, TRUTH) == [1.0, 0.0, 3.0, 1.0]


@pytest.mark.parametrize("label", ["block", "red_box"])      # by name, or the true object nearest the track
def test_object_errors_drop_the_fixed_offset_and_keep_every_drifted_frame(label):
    drift = [0.0, 0.0, 0.004, 0.0, 0.01]
    offset = [0.01, -0.015, 0.0]                     # the grounded frame's origin, not the URDF's
    tracks = pd.DataFrame([{"subtask": 1, "object": label, "frame": i, "xyz": [p[0] + offset[0] + d, p[1] + offset[1],
                                                                                p[2]], "quat_xyzw": [0, 0, 0, 1]}
                           for i, (p, d) in enumerate(zip(TRUTH["objects"][0]["poses"], drift))])
    translation, rotation = object_pose_errors(tracks, TRUTH)
    assert translation == pytest.approx(drift[1:], abs=1e-9) and rotation == pytest.approx([0.0] * 4, abs=1e-6)


def test_gripper_errors_forgive_the_half_turn_and_skip_frames_without_a_record():
    turned = Rotation.from_euler("z", 180, degrees=True).as_quat().tolist()
    tilted = Rotation.from_euler("x", 10, degrees=True).as_quat().tolist()
    hand = pd.DataFrame({"frame": [0, 1, 2], "xyz": [[0.3, 0.0, 0.2], [0.3, 0.0, 0.21], [0.0, 0.0, 0.0]],
                         "quat_xyzw": [turned, tilted, [0, 0, 0, 1]], "aperture_m": [0.05] * 3})
    recorded = {0: np.array([0.3, 0.0, 0.2, 0, 0, 0, 1.0]), 1: np.array([0.3, 0.0, 0.2, 0, 0, 0, 1.0])}
    translation, rotation = gripper_errors(hand, recorded)
    assert translation == pytest.approx([0.0, 0.01]) and rotation == pytest.approx([0.0, 10.0], abs=1e-6)


def test_a_grounded_demo_gives_samples_and_one_without_truth_is_listed(tiny_demos, tmp_path):
    from vlmimic_pipeline.grounding.observation import PerceptionConfig
    from vlmimic_pipeline.grounding.pipeline import ground
    from vlmimic_pipeline.io.mcap_video import DemoVideo, copy_without_ground_truth
    from vlmimic_pipeline.reasoning.protocol import make_reasoner

    path = tiny_demos["put_block_on_plate"]
    grounded = ground(DemoVideo(path), PerceptionConfig(), make_reasoner("geometric"))
    tables = (grounded.subtasks, grounded.interactions.pose_tracks, grounded.interactions.hand_track)
    bare = tmp_path / "bare.mcap"
    copy_without_ground_truth(path, bare)
    samples, without = grounding_error_samples({"with": (path, *tables), "bare": (bare, *tables)})
    assert without == ["bare"] and set(samples["video"]) == {"with"}
    assert set(samples["measure"]) == set(MEASURES)
    found = samples.groupby("measure")["value"]
    # privileged perception on a clean recording: boundaries within a few frames, poses within a few mm
    assert found.max()["segment boundary"] <= 3 and found.median()["object translation"] < 1.0
    assert found.max()["gripper translation"] == pytest.approx(0.0, abs=1e-6)     # the recorded pose was used
