"""Explicit Parquet schemas per asset and table (DESIGN §4.2).

Poses are ``xyz`` (3 x float64) + ``quat_xyzw`` (4 x float64); times are int64 nanoseconds.
The artifact IO manager refuses a table whose columns differ from its schema.
"""

from __future__ import annotations

import pyarrow as pa

XYZ = pa.list_(pa.float64(), 3)
QUAT = pa.list_(pa.float64(), 4)
POSES = pa.list_(pa.list_(pa.float64(), 7))

KEYFRAMES = pa.schema([("frame", pa.int64()), ("stamp_ns", pa.int64()), ("score", pa.float64()),
                       ("reason", pa.string()), ("jpeg", pa.binary())])
DETECTIONS = pa.schema([("keyframe", pa.int64()), ("label", pa.string()), ("pixels", pa.int64()),
                        ("min_xyz", XYZ), ("max_xyz", XYZ), ("centre_xyz", XYZ), ("hand_m", pa.float64())])
DISTANCES = pa.schema([("frame", pa.int64()), ("stamp_ns", pa.int64()), ("object", pa.string()),
                       ("distance_m", pa.float64())])
SEGMENTS = pa.schema([("segment", pa.int64()), ("object", pa.string()), ("start_frame", pa.int64()),
                      ("end_frame", pa.int64()), ("grasp_frame", pa.int64()), ("release_frame", pa.int64()),
                      ("hand_path_m", pa.float64()),
                      ("kept", pa.bool_()), ("touch", pa.bool_()), ("reason", pa.string())])
SUBTASKS = pa.schema([("subtask", pa.int64()), ("segment", pa.int64()), ("description", pa.string()),
                      ("phase", pa.string()), ("master", pa.string()), ("slave", pa.string()),
                      ("start_frame", pa.int64()), ("end_frame", pa.int64()), ("touch", pa.bool_())])
INTERACTIONS = pa.schema([
    ("subtask", pa.int64()), ("grasp_subtask", pa.int64()), ("slave", pa.string()), ("master", pa.string()),
    ("description", pa.string()), ("start_frame", pa.int64()), ("end_frame", pa.int64()),
    ("grasp_xyz", XYZ), ("grasp_quat_xyzw", QUAT), ("grasp_width_m", pa.float64()),
    ("slave_xyz", XYZ), ("slave_quat_xyzw", QUAT), ("slave_extents", XYZ),
    ("master_xyz", XYZ), ("master_quat_xyzw", QUAT), ("master_extents", XYZ),
    ("keypoints", POSES), ("track_fitness", pa.float64()), ("grasp_rigidity_m", pa.float64()),
    ("touch", pa.bool_())])
POSE_TRACKS = pa.schema([("subtask", pa.int64()), ("object", pa.string()), ("frame", pa.int64()),
                         ("xyz", XYZ), ("quat_xyzw", QUAT)])
HAND_TRACK = pa.schema([("frame", pa.int64()), ("xyz", XYZ), ("quat_xyzw", QUAT), ("aperture_m", pa.float64())])
GRASP_CONSTRAINTS = pa.schema([("object", pa.string()), ("description", pa.string()), ("semantic", pa.string()),
                               ("demos", pa.int64()), ("groups", pa.int64()), ("cone_deg", pa.float64())])
MANIPULATION_CONSTRAINTS = pa.schema([("slave", pa.string()), ("master", pa.string()), ("description", pa.string()),
                                      ("semantic", pa.string()), ("family", pa.string()), ("demos", pa.int64()),
                                      ("reproduction_error_m", pa.float64()), ("path_deviation_m", pa.float64())])
BANK_ENTRIES = pa.schema([("level", pa.string()), ("key", pa.string()), ("kind", pa.string()),
                          ("semantic", pa.string()), ("demos", pa.int64())])
BANK_INDEX = pa.schema([("key", pa.string()), ("level", pa.string()), ("kind", pa.string()), ("text", pa.string()),
                        ("embedding", pa.list_(pa.float32()))])
EPISODES = pa.schema([("task", pa.string()), ("env", pa.string()), ("variant", pa.string()), ("seed", pa.int64()),
                      ("success", pa.bool_()), ("failure_reason", pa.string()), ("planning_time_s", pa.float64()),
                      ("steps", pa.int64()), ("attempts", pa.int64()), ("reasoner", pa.string()),
                      ("perception", pa.string())])

SCHEMAS: dict[str, dict[str, pa.Schema]] = {
    "keyframes": {"keyframes": KEYFRAMES},
    "task_recognition": {"detections": DETECTIONS},
    "video_segments": {"distances": DISTANCES, "segments": SEGMENTS},
    "subtasks": {"subtasks": SUBTASKS},
    "interactions": {"interactions": INTERACTIONS, "pose_tracks": POSE_TRACKS, "hand_track": HAND_TRACK},
    "grasp_constraints": {"grasp_constraints": GRASP_CONSTRAINTS},
    "manipulation_constraints": {"manipulation_constraints": MANIPULATION_CONSTRAINTS},
    "knowledge_bank": {"entries": BANK_ENTRIES, "index": BANK_INDEX},
    "sim_evaluation": {"episodes": EPISODES},
}
