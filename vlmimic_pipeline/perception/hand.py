"""The demonstrator's hand as a model posed in the scene.

As the paper measures hand-object distance against a full hand model (not only the pixels the hand
shows, which the object itself hides at contact), the gripper is represented by points on its two
finger pads, placed at the hand pose and opening. With `/hand/pose` this is privileged perception.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from vlmimic_pipeline.geometry import pose_to_matrix, transform_points
from vlmimic_pipeline.registry import Registry

# the inner faces of a parallel-jaw gripper in its TCP frame (+z approach, +y closing axis)
PAD_HALF_WIDTH_M = 0.01
PAD_Z_RANGE_M = (-0.035, 0.007)


def finger_pad_points(aperture_m: float, rows: int = 8, cols: int = 5) -> np.ndarray:
    """Points on both inner finger faces, TCP frame."""
    x, z = np.meshgrid(np.linspace(-PAD_HALF_WIDTH_M, PAD_HALF_WIDTH_M, cols),
                       np.linspace(*PAD_Z_RANGE_M, rows))
    x, z = x.ravel(), z.ravel()
    half = max(aperture_m, 0.0) / 2
    return np.concatenate([np.stack([x, np.full_like(x, side * half), z], axis=1) for side in (-1, 1)])


def hand_model_points(hand_pose7, aperture_m: float | None, default_aperture_m: float = 0.08) -> np.ndarray:
    """World-frame finger-pad points of the gripper at ``hand_pose7``."""
    opening = default_aperture_m if aperture_m is None or not np.isfinite(aperture_m) else aperture_m
    return transform_points(pose_to_matrix(hand_pose7), finger_pad_points(opening))


# -- hand trackers: where the hand's pose comes from, selected by name ------------------------------

@dataclass
class HandEstimate:
    """The demonstrator's hand in one frame, as a parallel gripper.

    ``pose7`` is the TCP pose in the world frame (+z approach, +y closing axis), ``aperture_m`` the
    opening; ``mask`` (H, W bool) the hand's pixels when the tracker knows them, so hand-object
    distances can use the observed hand points; ``details`` anything tracker-specific (landmarks,
    ICP fitness) for reports.
    """

    pose7: np.ndarray
    aperture_m: float
    mask: np.ndarray | None = None
    details: dict = field(default_factory=dict)


class HandTracker(Protocol):
    """Estimates the hand per frame of a video; ``kind`` is "gripper" or "human" (for metadata)."""

    name: str
    privileged: bool
    kind: str

    def track(self, frames) -> list[HandEstimate | None]: ...


HAND_TRACKERS = Registry("hand tracker")
register_hand_tracker = HAND_TRACKERS.register


def make_hand_tracker(name: str, **config) -> HandTracker:
    return HAND_TRACKERS.make(name, **config)


@register_hand_tracker("recorded")
class RecordedHandTracker:
    """The recording's /hand/pose and /hand/aperture channels (privileged: a simulator or mocap)."""

    privileged = True
    kind = "gripper"

    def track(self, frames) -> list[HandEstimate | None]:
        return [None if f.hand_pose is None else
                HandEstimate(np.asarray(f.hand_pose, float),
                             float(f.hand_aperture_m) if f.hand_aperture_m is not None else float("nan"))
                for f in frames]


# Trackers in modules of their own register on import; they import this module, so this comes last.
from vlmimic_pipeline.perception import human_hand as _human_hand  # noqa: E402,F401
