"""One pass of perception over a video, shared by the grounding stages."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel

from vlmimic_pipeline.perception.hand import hand_model_points
from vlmimic_pipeline.perception.segmentation import FrameObservation, make_segmenter, observe_frame


class PerceptionConfig(BaseModel):
    """Which perception components to use. `instances` reads the recorded masks (privileged)."""

    segmenter: str = "instances"
    hand_pose: str = "recorded"          # "recorded": the /hand/pose channel (privileged)
    stride: int = 1


@dataclass
class VideoObservation:
    frames: list[FrameObservation]
    hand_poses: list[np.ndarray | None]
    apertures: list[float | None]
    stamps_ns: np.ndarray
    labels: dict[int, str]
    privileged: bool

    @property
    def perception(self) -> str:
        return "privileged" if self.privileged else "pixels"

    def hand_cloud(self, index: int) -> np.ndarray:
        """The hand's points in frame ``index``: the posed gripper model if the pose is known, else pixels."""
        if self.hand_poses[index] is not None:
            return hand_model_points(self.hand_poses[index], self.apertures[index])
        return self.frames[index].hand_points()

    def object_labels(self) -> list[str]:
        labels = []
        for frame in self.frames:
            labels += [label for label in frame.object_labels() if label not in labels]
        return labels


def observe_video(video, config: PerceptionConfig, indices=None) -> VideoObservation:
    """Segment and back-project every frame (or ``indices``) of a `DemoVideo`."""
    segmenter = make_segmenter(config.segmenter)
    if config.hand_pose != "recorded":
        raise ValueError(f"hand pose source {config.hand_pose!r} is not available; use 'recorded'")
    if not video.info.has_hand_pose:
        raise ValueError(f"{video.info.path}: no /hand/pose channel, which hand_pose='recorded' needs")
    labels = video.instance_labels
    frames, hands, apertures = [], [], []
    for frame in video.frames(indices):
        frames.append(observe_frame(frame, segmenter, labels, config.stride))
        hands.append(frame.hand_pose)
        apertures.append(frame.hand_aperture_m)
    stamps = video.stamps_ns()
    if indices is not None:
        stamps = stamps[list(indices)]
    return VideoObservation(frames, hands, apertures, stamps, labels, privileged=segmenter.privileged or config.hand_pose == "recorded")
