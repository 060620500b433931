"""Task recognition's detections: a tracking segmenter sees the frames the segments stage sees."""

from __future__ import annotations

import numpy as np
import pytest

from vlmimic_pipeline.grounding import task
from vlmimic_pipeline.grounding.observation import PerceptionConfig, VideoObservation
from vlmimic_pipeline.perception.segmentation import FrameObservation


def _observation(indices) -> VideoObservation:
    cloud = np.random.default_rng(0).uniform(0, 0.05, (20, 3))
    frames = [FrameObservation(i, {"red_box": cloud}, {"red_box": 20}) for i in indices]
    return VideoObservation(frames, [None] * len(frames), [None] * len(frames),
                            np.arange(len(frames), dtype=np.int64), {}, privileged=False)


@pytest.mark.parametrize("segmenter, expected", [("pixels", list(range(8))), ("instances", [0, 4, 7])])
def test_a_tracking_segmenter_follows_every_frame_up_to_the_last_keyframe(monkeypatch, segmenter, expected):
    asked = []

    def observe(video, perception, indices=None):
        asked.append(list(indices))
        return _observation(indices)

    monkeypatch.setattr(task, "observe_video", observe)
    detections, _ = task.detect_objects(None, [7, 0, 4], PerceptionConfig(segmenter=segmenter))
    assert asked == [expected]
    assert sorted(detections["keyframe"]) == [0, 4, 7]        # rows for the keyframes only


def test_a_given_observation_is_reused():
    detections, _ = task.detect_objects(None, [2, 5], PerceptionConfig(segmenter="pixels"), _observation(range(9)))
    assert sorted(detections["keyframe"]) == [2, 5]


def _row(keyframe: int, label: str, low, high) -> dict:
    return {"keyframe": keyframe, "label": label, "pixels": 100, "min_xyz": list(low), "max_xyz": list(high),
            "centre_xyz": ((np.asarray(low) + np.asarray(high)) / 2).tolist()}


def test_an_objects_last_box_comes_with_the_others_boxes_on_that_keyframe():
    """The block is last seen on keyframe 4, in the open drawer; the drawer is seen closed on keyframe 8."""
    import pandas as pd

    open_drawer, closed_drawer = ([0.40, -0.1, 0.16], [0.70, 0.1, 0.29]), ([0.53, -0.1, 0.16], [0.60, 0.1, 0.29])
    block = ([0.45, -0.02, 0.18], [0.49, 0.02, 0.22])
    detections = pd.DataFrame([_row(0, "drawer", *open_drawer), _row(4, "drawer", *open_drawer),
                               _row(4, "block", *block), _row(8, "drawer", *closed_drawer)])
    objects = {o["label"]: o for o in task.task_numbers(detections)["objects"]}
    assert objects["block"]["others_at_last"] == {"drawer": {"min": open_drawer[0], "max": open_drawer[1]}}
    assert objects["drawer"]["last_min"] == closed_drawer[0]
    assert objects["drawer"]["others_at_last"] == {}


@pytest.mark.parametrize("hand, expected", [([0.45, 0.0, 0.30], 0.08), ([0.45, 0.0, 0.21], 0.0), (None, None)])
def test_detections_say_how_near_the_hand_came_to_each_box(hand, expected):
    cloud = np.array([[x, y, z] for x in (0.43, 0.47) for y in (-0.02, 0.02) for z in (0.18, 0.22)] * 3)
    frames = [FrameObservation(0, {"block": cloud}, {"block": len(cloud)})]
    observation = VideoObservation(frames, [None if hand is None else np.array([*hand, 0, 0, 0, 1.0])], [None],
                                   np.zeros(1, dtype=np.int64), {}, privileged=False)
    detections, _ = task.detect_objects(None, [0], PerceptionConfig(segmenter="pixels"), observation)
    numbers = task.task_numbers(detections)["objects"][0]
    if expected is None:
        assert "hand_nearest_m" not in numbers
    else:
        assert numbers["hand_nearest_m"] == pytest.approx(expected, abs=0.002)
