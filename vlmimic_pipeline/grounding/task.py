"""Task recognition: detections on the keyframes, then the reasoner's instruction and task objects."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from vlmimic_pipeline.grounding.observation import PerceptionConfig, VideoObservation, observe_video
from vlmimic_pipeline.perception.segmentation import make_segmenter
from vlmimic_pipeline.reasoning.queries import TaskRecognition, TaskRecognitionAnswer


def box_of(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Robust axis-aligned box (2nd..98th percentile) of a cloud."""
    return np.percentile(points, 2, axis=0), np.percentile(points, 98, axis=0)


@dataclass
class TaskResult:
    detections: pd.DataFrame       # keyframe, label, pixels, min_xyz, max_xyz, centre_xyz, hand_m
    answer: TaskRecognitionAnswer
    numbers: dict
    perception: str


def detect_objects(video, keyframe_indices: list[int], perception: PerceptionConfig,
                   observation: VideoObservation | None = None) -> tuple[pd.DataFrame, str]:
    """Boxes of the objects on the keyframes. A segmenter that tracks objects over time (not a recorded
    channel) names them by what it has followed, so it sees every frame up to the last keyframe, as
    the segments stage does (or its ``observation`` of the video is reused): fed the keyframes alone,
    it would follow other objects under other names."""
    keys = sorted(keyframe_indices)
    if observation is None:
        frames = keys if make_segmenter(perception.segmenter).privileged else range(keys[-1] + 1 if keys else 0)
        observation = observe_video(video, perception, indices=list(frames))
    wanted = set(keys)
    rows = []
    for frame, hand in ((f, h) for f, h in zip(observation.frames, observation.hand_poses) if f.index in wanted):
        for label in frame.object_labels():
            points = frame.points[label]
            if len(points) < 12:
                continue
            low, high = box_of(points)
            rows.append({"keyframe": frame.index, "label": label, "pixels": frame.pixels[label],
                         "min_xyz": low.tolist(), "max_xyz": high.tolist(),
                         "centre_xyz": ((low + high) / 2).tolist(), "hand_m": _hand_gap(hand, low, high)})
    return pd.DataFrame(rows, columns=["keyframe", "label", "pixels", "min_xyz", "max_xyz", "centre_xyz", "hand_m"]), \
        observation.perception


def _hand_gap(hand_pose, low: np.ndarray, high: np.ndarray) -> float:
    """How far the hand's position (its tool point) is from a box (0 inside it; nan where the hand is unknown)."""
    if hand_pose is None:
        return float("nan")
    pose = np.asarray(hand_pose, float)
    position = pose[:3, 3] if pose.shape == (4, 4) else pose.reshape(-1)[:3]
    return float(np.linalg.norm(np.maximum(0.0, np.maximum(low - position, position - high))))


def task_numbers(detections: pd.DataFrame) -> dict:
    """Per object: its box on the first and last keyframe it was seen in, how far it moved between them,
    and how far from its start it ever was (with the vertical part, and its box there): an object taken
    somewhere and put back, or pushed a little, has a small net motion but a telling peak. With the last
    box go the boxes of the others on that keyframe (``others_at_last``): an object last seen in an open
    drawer that was closed after is in the drawer as it was then, not in the closed drawer's box."""
    objects = []
    on_keyframe = {int(k): rows for k, rows in detections.groupby("keyframe")}
    for label, rows in detections.sort_values("keyframe").groupby("label", sort=False):
        first, last = rows.iloc[0], rows.iloc[-1]
        others = on_keyframe[int(last.keyframe)]
        offsets = np.asarray(rows["centre_xyz"].tolist(), float) - np.asarray(first.centre_xyz, float)
        peak = int(np.argmax(np.linalg.norm(offsets, axis=1)))
        objects.append({"label": label,
                        "first_min": first.min_xyz, "first_max": first.max_xyz, "first_centre": first.centre_xyz,
                        "last_min": last.min_xyz, "last_max": last.max_xyz, "last_centre": last.centre_xyz,
                        "moved_m": float(np.linalg.norm(np.subtract(last.centre_xyz, first.centre_xyz))),
                        "peak_moved_m": float(np.linalg.norm(offsets[peak])),
                        "peak_dz_m": float(offsets[peak][2]),
                        "peak_centre": rows.iloc[peak].centre_xyz,
                        "peak_min": rows.iloc[peak].min_xyz, "peak_max": rows.iloc[peak].max_xyz,
                        "others_at_last": {o.label: {"min": o.min_xyz, "max": o.max_xyz}
                                           for o in others.itertuples() if o.label != label},
                        **_nearest_hand(rows)})
    return {"objects": objects}


def _nearest_hand(rows: pd.DataFrame) -> dict:
    """{"hand_nearest_m": the hand's closest approach to the object over its keyframes}, or {} (no hand known)."""
    gaps = rows["hand_m"].to_numpy(float) if "hand_m" in rows else np.array([])
    gaps = gaps[np.isfinite(gaps)]
    return {"hand_nearest_m": float(gaps.min())} if len(gaps) else {}


def recognize_task(video, keyframes: pd.DataFrame, perception: PerceptionConfig, reasoner,
                   observation: VideoObservation | None = None) -> TaskResult:
    detections, mode = detect_objects(video, keyframes["frame"].tolist(), perception, observation)
    numbers = task_numbers(detections)
    query = TaskRecognition(numbers=numbers, images=list(keyframes["jpeg"].iloc[[0, -1]]))
    return TaskResult(detections, reasoner.answer(query), numbers, mode)
