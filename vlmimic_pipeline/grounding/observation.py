"""One pass of perception over a video, shared by the grounding stages.

Two components, each chosen by name: the segmenter (object masks) and the hand tracker (the
demonstrator's gripper or hand per frame). Either may be privileged (reading recorded simulator
channels) or pixel-based; the observation is privileged if any component is.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel

# gripper_tracking registers "gripper_icp" with the hand trackers; imported here, where trackers are made
from vlmimic_pipeline.perception import gripper_tracking  # noqa: F401
from vlmimic_pipeline.perception.hand import hand_model_points, make_hand_tracker
from vlmimic_pipeline.perception.segmentation import (
    FrameObservation, make_segmenter, observation_from_masks)


class PerceptionConfig(BaseModel):
    """Which perception components to use.

    ``segmenter``: "instances" reads the recorded masks (privileged), "pixels" segments colour and
    depth. ``hand_pose``: a registered hand tracker: "recorded" reads /hand/pose (privileged),
    "gripper_icp" registers the gripper's model against the pixels, others (e.g. "human") as registered.
    """

    segmenter: str = "instances"
    hand_pose: str = "recorded"
    stride: int = 1


@dataclass
class VideoObservation:
    frames: list[FrameObservation]
    hand_poses: list[np.ndarray | None]
    apertures: list[float | None]
    stamps_ns: np.ndarray
    labels: dict[int, str]
    privileged: bool
    hand_model: bool = True          # the tracker's hand is a posed gripper model (else: its mask's points)
    hand_kind: str = "gripper"       # whose hand the tracker follows: "gripper" or "human"
    # per frame, whether the opening was measured (else `apertures` holds the tracker's last measured
    # one: fingers hidden behind the palm); None: every known opening was measured (a recorded channel)
    aperture_observed: list[bool] | None = None

    @property
    def perception(self) -> str:
        return "privileged" if self.privileged else "pixels"

    def hand_cloud(self, index: int) -> np.ndarray:
        """The hand's points in frame ``index``: the posed gripper model when the tracker has one and
        the pose is known, else the pixels the tracker (or segmenter) gave the hand."""
        pose = self.hand_poses[index]
        if pose is not None and self.hand_model:
            return hand_model_points(pose, self.apertures[index])
        points = self.frames[index].hand_points()
        if len(points) == 0 and pose is not None:
            return hand_model_points(pose, self.apertures[index])
        return points

    def object_labels(self) -> list[str]:
        labels = []
        for frame in self.frames:
            labels += [label for label in frame.object_labels() if label not in labels]
        return labels


def _accepts_exclude(segmenter) -> bool:
    return "exclude" in inspect.signature(segmenter.masks).parameters


def observe_video(video, config: PerceptionConfig, indices=None) -> VideoObservation:
    """Segment, track the hand in and back-project every frame (or ``indices``) of a `DemoVideo`."""
    segmenter = make_segmenter(config.segmenter)
    tracker = make_hand_tracker(config.hand_pose)
    if config.hand_pose == "recorded" and not video.info.has_hand_pose:
        raise ValueError(f"{video.info.path}: no /hand/pose channel, which hand_pose='recorded' needs")
    if segmenter.privileged and not video.info.has_instances:
        raise ValueError(f"{video.info.path}: no /camera/instances channel, which segmenter="
                         f"{config.segmenter!r} needs")
    # the recording's instance names are privileged too: only a privileged segmenter sees them
    labels = video.instance_labels if segmenter.privileged else {}
    hand_label = "gripper" if getattr(tracker, "kind", "gripper") == "gripper" else "hand"
    exclude = _accepts_exclude(segmenter)
    stepping = hasattr(tracker, "step")
    if not stepping and config.hand_pose == "recorded":
        # frames are independent for the recorded channel: stream them instead of holding the video
        stepping = True
        tracker.step = lambda frame: tracker.track([frame])[0]
    if stepping:
        if hasattr(tracker, "reset"):
            tracker.reset()
        frames_in = video.frames(indices)
        estimates = None
    else:
        frames_in = list(video.frames(indices))
        estimates = tracker.track(frames_in)
    frames, hands, apertures, aperture_observed = [], [], [], []
    seen_labels: list[str] = []
    for k, frame in enumerate(frames_in):
        estimate = tracker.step(frame) if stepping else estimates[k]
        hand_mask = None if estimate is None else estimate.mask
        if hand_mask is None and estimate is not None and hand_label == "gripper" and not segmenter.privileged:
            # a gripper pose without pixels (the recorded channel): its pixels are where its model is
            hand_mask = gripper_tracking.gripper_mask(frame, estimate.pose7, estimate.aperture_m)
        if exclude and hand_mask is not None:
            masks = segmenter.masks(frame, labels, exclude=hand_mask)
        else:
            masks = segmenter.masks(frame, labels)
        if not segmenter.privileged and hand_mask is not None:
            masks[hand_label] = hand_mask
        observed = observation_from_masks(frame, masks, config.stride)
        frames.append(observed)
        seen_labels += [label for label in masks if label not in seen_labels]
        if estimate is None:
            hands.append(None)
            apertures.append(None)
        else:
            hands.append(np.asarray(estimate.pose7, float))
            apertures.append(float(estimate.aperture_m) if np.isfinite(estimate.aperture_m) else None)
        aperture_observed.append(estimate is not None and bool(estimate.details.get("opening_observed", True)))
    stamps = video.stamps_ns()
    if indices is not None:
        stamps = stamps[list(indices)]
    if not segmenter.privileged:
        if hand_label not in seen_labels:
            seen_labels.append(hand_label)
        labels = {i: label for i, label in enumerate(seen_labels, start=1)}
    hand_model = getattr(tracker, "kind", "gripper") == "gripper" or bool(getattr(tracker, "has_model", False))
    # (interpolating the unmeasured openings between measured ones was tried: a one-frame outlier then
    # spread over the frames before it and ended a pour's hold 46 frames early)
    observed = None if all(o for o, a in zip(aperture_observed, apertures) if a is not None) else aperture_observed
    return VideoObservation(frames, hands, apertures, stamps, labels,
                            privileged=bool(segmenter.privileged or tracker.privileged), hand_model=hand_model,
                            hand_kind=getattr(tracker, "kind", "gripper"), aperture_observed=observed)
