"""Which frame an object's model is taken from, when pixel tracks leave it hidden."""

from __future__ import annotations

import numpy as np
import pytest

from vlmimic_pipeline.grounding.interactions import _reference_frame
from vlmimic_pipeline.grounding.observation import VideoObservation
from vlmimic_pipeline.perception.segmentation import FrameObservation


def _observation(pixel_counts: list[int]) -> VideoObservation:
    frames = [FrameObservation(i, {"lid": np.zeros((n, 3))} if n else {}, {"lid": n} if n else {})
              for i, n in enumerate(pixel_counts)]
    return VideoObservation(frames, [None] * len(frames), [None] * len(frames),
                            np.arange(len(frames), dtype=np.int64), {}, privileged=False)


@pytest.mark.parametrize("counts, start, end, expected", [
    ([5, 9, 7, 0, 0], 0, 2, 1),          # least occluded in the window
    ([5, 8, 0, 0, 0], 2, 4, 1),          # hidden in the window: the last earlier sighting
])
def test_reference_frame(counts, start, end, expected):
    assert _reference_frame(_observation(counts), "lid", start, end) == expected


def test_an_object_never_seen_before_its_grasp_is_refused_with_its_name():
    with pytest.raises(ValueError, match="'lid'"):
        _reference_frame(_observation([0, 0, 0, 4]), "lid", 1, 2)


def test_a_slave_first_seen_in_the_hand_is_tracked_from_then_and_moved_back_with_the_hand():
    # a small toy hidden by the fingers until lifted: seen from frame 5, grasped at frame 2; before it is
    # seen it moved with the hand (a rigid grasp), so its pose at the grasp is the hand's motion undone
    import pandas as pd

    from vlmimic_pipeline.grounding.interactions import InteractionConfig, extract_interactions

    rng = np.random.default_rng(0)
    toy = rng.uniform(-0.02, 0.02, (200, 3))
    drawer = rng.uniform([-0.3, 0.2, 0.0], [0.0, 0.5, 0.2], (600, 3))
    frames, hands = [], []
    for i in range(10):
        lift = 0.02 * max(i - 2, 0)
        hand = np.array([0.4, 0.0, 0.1 + lift, 0, 0, 0, 1.0])
        points = {"drawer": drawer}
        if i >= 5:
            points["toy"] = toy + [0.4, 0.0, 0.05 + lift]
        frames.append(FrameObservation(i, points, {k: len(v) for k, v in points.items()}))
        hands.append(hand)
    observation = VideoObservation(frames, hands, [0.01] * 10, np.arange(10, dtype=np.int64), {}, privileged=False)
    subtasks = pd.DataFrame([
        {"subtask": 0, "segment": 0, "description": "grasp the toy", "phase": "grasp", "master": "toy",
         "slave": "gripper", "start_frame": 0, "end_frame": 2},
        {"subtask": 1, "segment": 0, "description": "put the toy in the drawer", "phase": "manipulation",
         "master": "drawer", "slave": "toy", "start_frame": 2, "end_frame": 9}])
    result = extract_interactions(observation, subtasks, InteractionConfig())
    interaction = result.interactions[0]
    np.testing.assert_allclose(interaction.slave_props.T_world_object[:3, 3], [0.4, 0.0, 0.05], atol=2e-3)
    np.testing.assert_allclose(interaction.T_slave_tcp[:3, 3], [0.0, 0.0, 0.05], atol=2e-3)
    toy_rows = result.pose_tracks[result.pose_tracks["object"] == "toy"]
    assert toy_rows["frame"].min() == 2
