"""Video parsing into interaction segments (paper §3.1).

Per frame, the distance between the hand's and each object's point cloud; an interaction starts
when it falls below ε (``contact_threshold_m``) and ends when it rises above; a segment whose hand
path is shorter than γ (``min_hand_path_m``) is an incidental touch and is dropped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from pydantic import BaseModel
from scipy.spatial import cKDTree

from vlmimic_pipeline.grounding.observation import VideoObservation


class SegmentConfig(BaseModel):
    contact_threshold_m: float = 0.012      # ε
    min_hand_path_m: float = 0.05           # γ
    min_contact_frames: int = 2             # shorter dips below ε are noise
    max_gap_frames: int = 2                 # brief losses of contact (occlusion) are bridged
    min_visible_fraction: float = 0.3       # below this share of its best view, an object's distance is unknown


def cloud_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Smallest distance between two point clouds (nan when either is empty)."""
    if len(a) == 0 or len(b) == 0:
        return float("nan")
    small, large = (a, b) if len(a) < len(b) else (b, a)
    distances, _ = cKDTree(large).query(small, k=1)
    return float(distances.min())


def find_markers(distances: np.ndarray, eps: float, min_frames: int = 1, max_gap: int = 0) -> list[tuple[int, int]]:
    """(t_i, t_e) pairs: first frame below ε and last frame before it rises above ε again."""
    d = pd.Series(np.asarray(distances, dtype=float)).ffill().bfill().to_numpy()
    below = d < eps
    runs, start = [], None
    for i, flag in enumerate(below):
        if flag and start is None:
            start = i
        elif not flag and start is not None:
            runs.append([start, i - 1])
            start = None
    if start is not None:
        runs.append([start, len(below) - 1])
    merged: list[list[int]] = []
    for run in runs:
        if merged and run[0] - merged[-1][1] - 1 <= max_gap:
            merged[-1][1] = run[1]
        else:
            merged.append(run)
    return [(s, e) for s, e in merged if e - s + 1 >= min_frames]


def path_length(positions: np.ndarray) -> float:
    positions = np.asarray([p for p in positions if p is not None and np.all(np.isfinite(p))], float)
    if len(positions) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(positions, axis=0), axis=1).sum())


@dataclass
class SegmentsResult:
    distances: pd.DataFrame       # frame, stamp_ns, object, distance_m
    segments: pd.DataFrame        # segment, object, start_frame, end_frame, hand_path_m, kept, reason
    frames: int
    perception: str
    masks: list[np.ndarray]           # per-frame instance images (ids per `mask_labels`)
    mask_labels: dict[int, str]

    @property
    def kept(self) -> pd.DataFrame:
        return self.segments[self.segments["kept"].astype(bool)].reset_index(drop=True)


def hand_positions(observation: VideoObservation) -> list:
    """Hand positions per frame: the recorded pose, else the hand cloud's centroid."""
    out = []
    for pose, frame in zip(observation.hand_poses, observation.frames):
        if pose is not None:
            out.append(np.asarray(pose[:3], float))
        else:
            hand = frame.hand_points()
            out.append(hand.mean(axis=0) if len(hand) else None)
    return out


CLOSED_MARGIN_M = 0.002


def grasp_frame(apertures: list, start: int, end: int) -> int:
    """First frame of a contact at which the gripper has closed (opening near its minimum).

    Manipulation starts there: before it the hand is still closing in on the object. Without an
    opening channel, the contact's first frame.
    """
    span = apertures[start:end + 1]
    if not span or any(a is None for a in span):
        return start
    closed = min(span) + CLOSED_MARGIN_M
    return start + next(i for i, a in enumerate(span) if a <= closed)


def release_frame(apertures: list, grasp: int, end: int) -> int:
    """Last frame of a contact at which the gripper is still closed; the manipulation ends there."""
    span = apertures[grasp:end + 1]
    if not span or any(a is None for a in span):
        return end
    closed = min(span) + CLOSED_MARGIN_M
    return grasp + max(i for i, a in enumerate(span) if a <= closed)


def drop_nested_contacts(table: pd.DataFrame) -> None:
    """Unkeep (in place) a contact whose grasp-to-release span lies inside an earlier-starting kept
    contact with another object: one gripper holds one thing, so the fingers closed and opened for
    that other object (an object inside a drawer being pushed shut touches the hand too)."""
    for i, row in table.iterrows():
        for j, other in table.iterrows():
            if i == j or not other["kept"] or other["object"] == row["object"]:
                continue
            earlier = (other["start_frame"], -other["end_frame"]) < (row["start_frame"], -row["end_frame"])
            if earlier and other["start_frame"] <= row["grasp_frame"] and row["release_frame"] <= other["end_frame"]:
                table.loc[i, ["kept", "reason"]] = [False, f"within the contact with {other['object']}"]
                break


def parse_segments(observation: VideoObservation, config: SegmentConfig) -> SegmentsResult:
    objects = observation.object_labels()
    best_view = {label: max(f.pixels.get(label, 0) for f in observation.frames) for label in objects}
    rows = []
    last_points = {label: np.zeros((0, 3)) for label in objects}
    last_distance = {label: float("inf") for label in objects}
    for index, (frame, stamp) in enumerate(zip(observation.frames, observation.stamps_ns)):
        hand = observation.hand_cloud(index)
        for label in objects:
            # A mostly hidden object is measured where it was last seen while untouched (objects
            # do not move by themselves); once in contact, it stays in contact until seen again.
            if frame.pixels.get(label, 0) >= config.min_visible_fraction * best_view[label]:
                last_points[label] = frame.points[label]
                distance = cloud_distance(hand, last_points[label])
            elif last_distance[label] < config.contact_threshold_m:
                distance = float("nan")
            else:
                distance = cloud_distance(hand, last_points[label])
            if np.isfinite(distance):
                last_distance[label] = distance
            rows.append((frame.index, int(stamp), label, distance))
    distances = pd.DataFrame(rows, columns=["frame", "stamp_ns", "object", "distance_m"])
    hands = hand_positions(observation)
    segments = []
    for label in objects:
        d = distances[distances["object"] == label]["distance_m"].to_numpy()
        for start, end in find_markers(d, config.contact_threshold_m, config.min_contact_frames,
                                       config.max_gap_frames):
            hand_path = path_length(hands[start:end + 1])
            kept = hand_path >= config.min_hand_path_m
            grasp = grasp_frame(observation.apertures, start, end)
            segments.append({"object": label, "start_frame": start, "end_frame": end, "grasp_frame": grasp,
                             "release_frame": release_frame(observation.apertures, grasp, end),
                             "hand_path_m": hand_path, "kept": kept,
                             "reason": "" if kept else f"hand path {hand_path:.3f} m < γ"})
    table = pd.DataFrame(segments, columns=["object", "start_frame", "end_frame", "grasp_frame", "release_frame",
                                            "hand_path_m", "kept", "reason"])
    table = table.sort_values("start_frame").reset_index(drop=True)
    drop_nested_contacts(table)
    table.insert(0, "segment", np.arange(len(table)))
    first = observation.frames[0] if observation.frames else None
    mask_labels = {i: label for i, label in enumerate(first.pixels, start=1)} if first else {}
    return SegmentsResult(distances, table, len(observation.frames), observation.perception,
                          [f.instances for f in observation.frames], mask_labels)
