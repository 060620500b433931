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
