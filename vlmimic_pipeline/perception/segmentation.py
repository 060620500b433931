"""Instance segmentation components, selected by name.

`instances` reads the recording's `/camera/instances` channel: privileged perception (the simulator's
masks), which reports say they used. Pixel-only segmenters register here under their own names:
`pixels` (perception/pixel_segmentation.py, colour and depth alone) is imported at the end of this
module so that every `make_segmenter` caller can name it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from vlmimic_pipeline.perception.pointcloud import backproject_world
from vlmimic_pipeline.registry import Registry

HAND_LABELS = ("gripper", "hand")
IGNORED_LABELS = ("robot",)


class Segmenter(Protocol):
    name: str
    privileged: bool

    def masks(self, frame, labels: dict[int, str]) -> dict[str, np.ndarray]: ...


SEGMENTERS = Registry("segmenter")
register_segmenter = SEGMENTERS.register


def make_segmenter(name: str, **config) -> Segmenter:
    return SEGMENTERS.make(name, **config)


@register_segmenter("instances")
class RecordedInstanceSegmenter:
    """Masks from the recorded instance-id image (privileged channel)."""

    privileged = True

    def masks(self, frame, labels: dict[int, str], exclude: np.ndarray | None = None) -> dict[str, np.ndarray]:
        if frame.instances is None:
            raise ValueError(f"frame {frame.index} has no /camera/instances image; "
                             "the 'instances' segmenter needs that privileged channel")
        keep = True if exclude is None else ~exclude
        return {label: (frame.instances == instance_id) & keep for instance_id, label in labels.items()
                if label not in IGNORED_LABELS}


@dataclass
class FrameObservation:
    """Segmented world-frame point clouds of one frame, by label."""

    index: int
    points: dict[str, np.ndarray]
    pixels: dict[str, int]
    instances: np.ndarray | None = None     # (H, W) uint16: 1 + the label's index in `labels`, 0 elsewhere
    K: np.ndarray | None = None             # the camera it was seen with (TSDF object models fuse views)
    T_world_camera: np.ndarray | None = None

    def hand_points(self) -> np.ndarray:
        for label in HAND_LABELS:
            if label in self.points:
                return self.points[label]
        return np.zeros((0, 3))

    def object_labels(self) -> list[str]:
        return [label for label in self.points if label not in HAND_LABELS]


def observe_frame(frame, segmenter: Segmenter, labels: dict[int, str], stride: int = 1,
                  exclude: np.ndarray | None = None) -> FrameObservation:
    """The frame's objects; ``exclude`` marks pixels that are no object (the robot's or the hand's own)."""
    masks = segmenter.masks(frame, labels) if exclude is None else segmenter.masks(frame, labels, exclude=exclude)
    return observation_from_masks(frame, masks, stride)


def observation_from_masks(frame, masks: dict[str, np.ndarray], stride: int = 1) -> FrameObservation:
    """Back-project each labelled mask of ``frame`` into its world-frame (or camera-frame) cloud."""
    points = {label: backproject_world(frame.depth_m, frame.K, frame.T_world_camera, mask, stride)
              for label, mask in masks.items()}
    instances = np.zeros(frame.depth_m.shape, np.uint16)
    for instance_id, label in enumerate(masks, start=1):
        instances[masks[label]] = instance_id
    return FrameObservation(frame.index, points, {label: int(m.sum()) for label, m in masks.items()}, instances,
                            K=frame.K, T_world_camera=frame.T_world_camera)


# registers "pixels"; imported last because it uses `register_segmenter` above
from vlmimic_pipeline.perception import pixel_segmentation  # noqa: E402,F401
