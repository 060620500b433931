"""Stage results <-> artifact bundles: the one place that knows how each artifact is laid out."""

from __future__ import annotations

import numpy as np
import pandas as pd

from vlmimic_pipeline.geometry import matrix_to_pose, pose_to_matrix
from vlmimic_pipeline.io.artifacts import ArtifactBundle
from vlmimic_pipeline.io.mcap_video import DemoVideo

VIDEO_FILE = "video.mcap"


def open_video(raw_video: ArtifactBundle) -> DemoVideo:
    return DemoVideo(raw_video.file_path(VIDEO_FILE))


def interactions_table(result) -> pd.DataFrame:
    rows = []
    for i in result.interactions:
        grasp = matrix_to_pose(i.T_slave_tcp)
        slave = matrix_to_pose(i.slave_props.T_world_object)
        master = matrix_to_pose(i.master_props.T_world_object)
        rows.append({
            "subtask": i.subtask, "grasp_subtask": i.grasp_subtask, "slave": i.slave, "master": i.master,
            "description": i.description, "start_frame": i.start_frame, "end_frame": i.end_frame,
            "grasp_xyz": grasp[:3].tolist(), "grasp_quat_xyzw": grasp[3:].tolist(),
            "grasp_width_m": i.grasp_width_m,
            "slave_xyz": slave[:3].tolist(), "slave_quat_xyzw": slave[3:].tolist(),
            "slave_extents": i.slave_props.extents.tolist(),
            "master_xyz": master[:3].tolist(), "master_quat_xyzw": master[3:].tolist(),
            "master_extents": i.master_props.extents.tolist(),
            "keypoints": np.asarray(i.keypoints).tolist(),
            "track_fitness": i.track_fitness, "grasp_rigidity_m": i.grasp_rigidity_m, "touch": i.touch})
    return pd.DataFrame(rows, columns=INTERACTION_COLUMNS)


INTERACTION_COLUMNS = ["subtask", "grasp_subtask", "slave", "master", "description", "start_frame", "end_frame",
                       "grasp_xyz", "grasp_quat_xyzw", "grasp_width_m", "slave_xyz", "slave_quat_xyzw",
                       "slave_extents", "master_xyz", "master_quat_xyzw", "master_extents", "keypoints",
                       "track_fitness", "grasp_rigidity_m", "touch"]


def grasp_transform(row) -> np.ndarray:
    return pose_to_matrix(np.concatenate([np.asarray(row.grasp_xyz), np.asarray(row.grasp_quat_xyzw)]))


def interactions_bundle(result) -> ArtifactBundle:
    files = {f"models/{label}.ply": data for label, data in result.meshes.items()}
    return ArtifactBundle(
        tables={"interactions": interactions_table(result), "pose_tracks": result.pose_tracks,
                "hand_track": result.hand_track},
        files=files, doc={"perception": result.perception, "models": sorted(files)})


def bank_index_table(bank) -> pd.DataFrame:
    """The bank's retrieval index as a table (its encoder name travels in the bundle's doc)."""
    return bank.index.to_arrow().to_pandas()


def bank_from_bundle(bundle: ArtifactBundle):
    """The knowledge bank of a `knowledge_bank` bundle, with its retrieval index."""
    from vlmimic_pipeline.skills.bank import KnowledgeBank
    from vlmimic_pipeline.skills.retrieval import BankIndex

    table = bundle.tables["index"]
    index = BankIndex(table[["key", "level", "kind", "text"]].to_dict("records"),
                      np.stack([np.asarray(e, np.float32) for e in table["embedding"]]), bundle.doc["encoder"])
    return KnowledgeBank.from_doc(bundle.doc, index)


def object_descriptors(keyframes: ArtifactBundle, segments: ArtifactBundle) -> dict[str, list[float]]:
    """Image descriptor of each object as the first keyframe shows it (colour and shape of its mask)."""
    import cv2

    from vlmimic_pipeline.io.masks import read_mask_video
    from vlmimic_pipeline.perception.segmentation import HAND_LABELS
    from vlmimic_pipeline.skills.retrieval import describe_image

    first = keyframes.tables["keyframes"].iloc[0]
    rgb = cv2.cvtColor(cv2.imdecode(np.frombuffer(first["jpeg"], np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    masks, labels = read_mask_video(segments.file_path("masks.mcap"))
    mask = masks[int(first["frame"])]
    return {label: describe_image(rgb, mask == instance).round(6).tolist() for instance, label in labels.items()
            if label not in HAND_LABELS and (mask == instance).any()}
