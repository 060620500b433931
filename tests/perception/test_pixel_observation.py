"""observe_video with the "pixels" segmenter: labels come from pixels, privilege is reported truly."""

from __future__ import annotations

import pytest

from vlmimic_pipeline.grounding.observation import PerceptionConfig, observe_video
from vlmimic_pipeline.io.mcap_video import DemoVideo

RECORDED_NAMES = {"block", "plate", "cabinet", "drawer"}


@pytest.mark.parametrize("task, expected", [("put_block_on_plate", {"red_box", "blue_disc"}),
                                            ("open_drawer", {"brown_box", "tan_panel"})])
def test_pixel_labels_and_the_hand(tiny_demos, task, expected):
    video = DemoVideo(tiny_demos[task])
    observation = observe_video(video, PerceptionConfig(segmenter="pixels"))
    labels = set(observation.object_labels())
    assert expected <= labels
    assert not labels & RECORDED_NAMES
    assert "gripper" in observation.labels.values()
    assert observation.privileged and observation.perception == "privileged"   # recorded hand pose
    # the gripper's pixels (from its model at the recorded pose) are not an object
    assert not any(label.startswith(("white", "gray", "black")) for label in labels)


def test_unknown_tracker_is_refused(tiny_demos):
    with pytest.raises(ValueError, match="unknown hand tracker"):
        observe_video(DemoVideo(tiny_demos["open_drawer"]), PerceptionConfig(segmenter="pixels", hand_pose="nope"))
