"""Subtask recognition: each kept segment becomes a grasp phase and a manipulation phase."""

from __future__ import annotations

import numpy as np
import pandas as pd

from vlmimic_pipeline.geometry import interpolate_poses
from vlmimic_pipeline.grounding.observation import PIECE_MIN_POINTS, VideoObservation, static_labels
from vlmimic_pipeline.grounding.segments import cloud_distance, hand_positions
from vlmimic_pipeline.grounding.support import SUPPORT_LABEL, support_cloud
from vlmimic_pipeline.grounding.task import box_of
from vlmimic_pipeline.perception.objects import estimate_properties
from vlmimic_pipeline.perception.segmentation import HAND_LABELS
from vlmimic_pipeline.reasoning.queries import SubtaskRecognition
from vlmimic_pipeline.skills.families import motion_features

KEYPOINTS = 10
SUBTASK_COLUMNS = ["subtask", "segment", "description", "phase", "master", "slave", "start_frame", "end_frame",
                   "touch"]


def _centre(points: np.ndarray) -> np.ndarray | None:
    if len(points) < 12:
        return None
    low, high = box_of(points)
    return (low + high) / 2


def segment_numbers(observation: VideoObservation, start: int, end: int, slave: str) -> dict:
    """What the reasoner is told about one segment: the slave's motion and its final neighbours."""
    # while grasped, the object moves with the hand, and the hand is the best observed thing in view
    path = [p for p in hand_positions(observation)[start:end + 1] if p is not None]
    keypoints = [[*p, 0.0, 0.0, 0.0, 1.0] for p in path] or [[0, 0, 0, 0, 0, 0, 1]]
    # a few keypoints, as the trajectory is summarised downstream: per-frame noise would shorten the chord
    keypoints = interpolate_poses(np.asarray(keypoints, float), KEYPOINTS)
    centres = [c for c in (_centre(observation.frames[i].points.get(slave, np.zeros((0, 3)))) for i in (start, end))
               if c is not None]
    # where the slave was left: the first frame from the release on in which it is in view again, or,
    # if it never is (a door's handle turned away from the camera), the last one before in which it was
    in_view = [f for f in observation.frames if len(f.points.get(slave, ())) >= 12]
    last = next((f for f in in_view if f.index >= observation.frames[end].index),
                next((f for f in reversed(in_view) if f.index <= observation.frames[end].index),
                     observation.frames[end]))
    slave_points = last.points.get(slave, np.zeros((0, 3)))
    others = [label for label in last.object_labels() if label != slave]
    end_distances = {label: cloud_distance(slave_points, last.points[label]) for label in others}
    end_distances = {k: v for k, v in end_distances.items() if np.isfinite(v)}
    # the master stands still while the slave is manipulated: what moved meanwhile came along with the
    # slave (a knife's blade first seen once lifted by its handle, a toy's other colours, a cup's beads)
    during = observation.frames[start:end + 1]
    moved = {label for f in during for label in f.object_labels()
             if len(f.points[label]) >= PIECE_MIN_POINTS} - static_labels(during) - {slave}
    if set(end_distances) - moved:
        end_distances = {k: v for k, v in end_distances.items() if k not in moved}
    hand = next((label for label in HAND_LABELS if label in observation.labels.values()), "hand")
    moved_away = {}
    for label in end_distances:
        first_master = _centre(observation.frames[start].points.get(label, np.zeros((0, 3))))
        if first_master is not None and len(centres) >= 2:
            moved_away[label] = bool(np.linalg.norm(centres[-1] - first_master)
                                     > np.linalg.norm(centres[0] - first_master))
    master_guess = min(end_distances, key=end_distances.get) if end_distances else ""
    return {"hand": hand, "motion": motion_features(keypoints).as_dict(), "end_distances": end_distances,
            "moved_away_from_master": moved_away.get(master_guess, True)}


def add_support(observation: VideoObservation, slave: str, start: int, end: int) -> bool:
    """Put the support patch under ``slave`` (as seen least occluded in [start, end]) into every frame,
    as the object `SUPPORT_LABEL`, so the master of a lone object's motion can be tracked like any
    other (it does not move). False when the slave is never seen well enough to place it."""
    counts = [len(observation.frames[i].points.get(slave, ())) for i in range(start, end + 1)]
    if not counts or max(counts) < 12:
        return False
    points = observation.frames[start + int(np.argmax(counts))].points[slave]
    cloud = support_cloud(estimate_properties(slave, points))
    for frame in observation.frames:
        frame.points[SUPPORT_LABEL] = cloud
        frame.pixels[SUPPORT_LABEL] = len(cloud)
    return True


def recognize_subtasks(observation: VideoObservation, segments: pd.DataFrame, reasoner) -> pd.DataFrame:
    """Grasp and manipulation subtasks per kept segment. A segment with no other object in view gets
    the support under its slave as master (see grounding/support.py); ``observation`` then holds it."""
    rows = []
    previous_end = -1
    for seg in segments.itertuples():
        touch = bool(getattr(seg, "touch", False))
        numbers = segment_numbers(observation, seg.grasp_frame, seg.release_frame, seg.object)
        if not numbers["end_distances"] and add_support(observation, seg.object, previous_end + 1, seg.grasp_frame):
            numbers = segment_numbers(observation, seg.grasp_frame, seg.release_frame, seg.object)
        if not numbers["end_distances"]:
            raise ValueError(f"segment {seg.segment}: no other object visible to act as master")
        numbers["touch"] = touch          # the fingers never closed on the slave: it is touched, not held
        answer = reasoner.answer(SubtaskRecognition(numbers=numbers, start_frame=seg.grasp_frame,
                                                    end_frame=seg.release_frame, slave=seg.object))
        for subtask in answer.subtasks:
            if subtask.phase == "grasp":
                span = (previous_end + 1, seg.grasp_frame)
            else:
                span = (seg.grasp_frame, seg.release_frame)
            rows.append({"subtask": len(rows), "segment": seg.segment, **subtask.model_dump(),
                         "start_frame": span[0], "end_frame": span[1], "touch": touch})
        previous_end = seg.release_frame       # the next approach starts once the fingers have let go
    return pd.DataFrame(rows, columns=SUBTASK_COLUMNS)
