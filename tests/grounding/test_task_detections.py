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
