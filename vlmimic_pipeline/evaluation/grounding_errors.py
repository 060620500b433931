"""Grounding error distributions for the report, from the artifacts the pipeline already grounded.

Evaluation code: it reads each video's `ground_truth` metadata and recorded /hand/pose, and compares
them with the grounded `subtasks` and `interactions` tables, so nothing is grounded again. The
conventions are those of `grounding_accuracy` (segments matched by their order; an object track's
fixed offset from the truth at its first frame taken out; the gripper's half-turn symmetry), but
every sample is kept, for distributions, not only the medians.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from vlmimic_pipeline.evaluation.grounding_accuracy import HALF_TURN_Z, pose_errors
from vlmimic_pipeline.geometry import pose_to_matrix, rotation_angle

MEASURES = {  # measure -> (unit, what it is)
    "segment boundary": ("frames", "|grounded - true| start and end frame of each ground-truth segment"),
    "object translation": ("cm", "object pose track against the true pose, per tracked frame"),
    "object rotation": ("deg", "object pose track against the true pose, per tracked frame"),
    "gripper translation": ("cm", "hand track against the recorded /hand/pose, per frame"),
    "gripper rotation": ("deg", "hand track against the recorded /hand/pose, per frame (mod the half turn)"),
}
SAMPLE_COLUMNS = ["video", "measure", "value"]


def _track_names(tracks: pd.DataFrame, truth: dict) -> dict[str, str]:
    """Grounded object label -> ground-truth object: the same name, else the true object nearest the
    track at its first frame (pixel segmentation names tracks by their look, e.g. `red_box`)."""
    poses = {o["name"]: o["poses"] for o in truth.get("objects", []) if o["poses"]}
    names = {}
    for label, rows in tracks.groupby("object", sort=False):
        if label in poses or not poses:
            names[label] = label
            continue
        first = rows.sort_values("frame").iloc[0]
        names[label] = min(poses, key=lambda n: float(np.linalg.norm(
            np.asarray(poses[n][int(first.frame)][:3], float) - np.asarray(first.xyz, float))))
    return names


def boundary_errors(subtasks: pd.DataFrame, truth: dict) -> list[float]:
    grounded = subtasks.sort_values(["start_frame", "subtask"]).reset_index(drop=True)
    errors = []
    for index, segment in enumerate(truth.get("segments", [])[:len(grounded)]):
        row = grounded.iloc[index]
        errors += [abs(int(row.start_frame) - segment["start_frame"]), abs(int(row.end_frame) - segment["end_frame"])]
    return [float(e) for e in errors]


def object_pose_errors(tracks: pd.DataFrame, truth: dict) -> tuple[list[float], list[float]]:
    """Per tracked frame after its track's first: (translation m, rotation deg)."""
    return pose_errors(tracks, truth, _track_names(tracks, truth) if len(tracks) else {})


def gripper_errors(hand_track: pd.DataFrame, recorded: dict[int, np.ndarray]) -> tuple[list[float], list[float]]:
    """Per frame with both a recorded and a tracked hand pose: (translation m, rotation deg)."""
    translation, rotation = [], []
    for row in hand_track.itertuples():
        truth = recorded.get(int(row.frame))
        if truth is None or not np.all(np.isfinite(row.xyz)):
            continue
        T_estimated, T_true = pose_to_matrix([*row.xyz, *row.quat_xyzw]), pose_to_matrix(truth)
        translation.append(float(np.linalg.norm(T_estimated[:3, 3] - T_true[:3, 3])))
        rotation.append(float(np.degrees(min(rotation_angle(T_true, T_estimated),
                                             rotation_angle(T_true, T_estimated @ HALF_TURN_Z)))))
    return translation, rotation


def video_errors(video_path, subtasks: pd.DataFrame, pose_tracks: pd.DataFrame,
                 hand_track: pd.DataFrame) -> pd.DataFrame | None:
    """Error samples of one grounded video (columns SAMPLE_COLUMNS); None without ground truth."""
    from vlmimic_pipeline.io.mcap_video import DemoVideo, read_ground_truth

    truth = read_ground_truth(video_path)
    if truth is None:
        return None
    recorded = {f.index: f.hand_pose for f in DemoVideo(video_path).frames() if f.hand_pose is not None}
    translation, rotation = object_pose_errors(pose_tracks, truth)
    hand_translation, hand_rotation = gripper_errors(hand_track, recorded)
    values = {"segment boundary": boundary_errors(subtasks, truth),
              "object translation": [100 * t for t in translation], "object rotation": rotation,
              "gripper translation": [100 * t for t in hand_translation], "gripper rotation": hand_rotation}
    name = Path(video_path).name
    return pd.DataFrame([(name, measure, value) for measure, found in values.items() for value in found],
                        columns=SAMPLE_COLUMNS)


def grounding_error_samples(videos: dict[str, tuple]) -> tuple[pd.DataFrame, list[str]]:
    """(samples of every video with ground truth, keys of the videos without) for
    ``videos``: key -> (video path, subtasks table, pose tracks, hand track)."""
    frames, without = [], []
    for key, (path, subtasks, pose_tracks, hand_track) in sorted(videos.items()):
        found = video_errors(path, subtasks, pose_tracks, hand_track)
        if found is None:
            without.append(key)
        else:
            frames.append(found.assign(video=key))
    samples = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=SAMPLE_COLUMNS)
    return samples, without
