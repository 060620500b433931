"""Task recognition: detections on the keyframes, then the reasoner's instruction and task objects."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from vlmimic_pipeline.grounding.observation import PerceptionConfig, observe_video
from vlmimic_pipeline.reasoning.queries import TaskRecognition, TaskRecognitionAnswer


def box_of(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Robust axis-aligned box (2nd..98th percentile) of a cloud."""
    return np.percentile(points, 2, axis=0), np.percentile(points, 98, axis=0)


@dataclass
class TaskResult:
    detections: pd.DataFrame       # keyframe, label, pixels, min_xyz, max_xyz, centre_xyz
    answer: TaskRecognitionAnswer
    numbers: dict
    perception: str


def detect_objects(video, keyframe_indices: list[int], perception: PerceptionConfig) -> tuple[pd.DataFrame, str]:
    observation = observe_video(video, perception, indices=sorted(keyframe_indices))
    rows = []
    for frame in observation.frames:
        for label in frame.object_labels():
            points = frame.points[label]
            if len(points) < 12:
                continue
            low, high = box_of(points)
            rows.append({"keyframe": frame.index, "label": label, "pixels": frame.pixels[label],
                         "min_xyz": low.tolist(), "max_xyz": high.tolist(),
                         "centre_xyz": ((low + high) / 2).tolist()})
    return pd.DataFrame(rows, columns=["keyframe", "label", "pixels", "min_xyz", "max_xyz", "centre_xyz"]), \
        observation.perception


def task_numbers(detections: pd.DataFrame) -> dict:
    """Per object: its box on the first and last keyframe it was seen in, how far it moved between them,
    and how far from its start it ever was (with the vertical part, and its box there): an object taken
    somewhere and put back, or pushed a little, has a small net motion but a telling peak."""
    objects = []
    for label, rows in detections.sort_values("keyframe").groupby("label", sort=False):
        first, last = rows.iloc[0], rows.iloc[-1]
        offsets = np.asarray(rows["centre_xyz"].tolist(), float) - np.asarray(first.centre_xyz, float)
        peak = int(np.argmax(np.linalg.norm(offsets, axis=1)))
        objects.append({"label": label,
                        "first_min": first.min_xyz, "first_max": first.max_xyz, "first_centre": first.centre_xyz,
                        "last_min": last.min_xyz, "last_max": last.max_xyz, "last_centre": last.centre_xyz,
                        "moved_m": float(np.linalg.norm(np.subtract(last.centre_xyz, first.centre_xyz))),
                        "peak_moved_m": float(np.linalg.norm(offsets[peak])),
                        "peak_dz_m": float(offsets[peak][2]),
                        "peak_centre": rows.iloc[peak].centre_xyz,
                        "peak_min": rows.iloc[peak].min_xyz, "peak_max": rows.iloc[peak].max_xyz})
    return {"objects": objects}


def recognize_task(video, keyframes: pd.DataFrame, perception: PerceptionConfig, reasoner) -> TaskResult:
    detections, mode = detect_objects(video, keyframes["frame"].tolist(), perception)
    numbers = task_numbers(detections)
    query = TaskRecognition(numbers=numbers, images=list(keyframes["jpeg"].iloc[[0, -1]]))
    return TaskResult(detections, reasoner.answer(query), numbers, mode)
