import json

import numpy as np
import pandas as pd
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from vlmimic_pipeline.geometry import matrix_to_pose, pose_to_matrix
from vlmimic_pipeline.grounding.segments import SegmentsResult
from vlmimic_pipeline.io.artifacts import ArtifactBundle, load_bundle, save_bundle
from vlmimic_pipeline.io.foxglove_export import (
    TOPIC_CLOUD,
    TOPIC_DISTANCES,
    TOPIC_GRASPS,
    TOPIC_HAND,
    TOPIC_KEYPOINTS,
    TOPIC_MASK_LABELS,
    TOPIC_MASKS,
    TOPIC_OBJECT_TF,
    TOPIC_OBJECTS,
    TOPIC_SEGMENTS,
    TOPIC_TRAJECTORIES,
    export_grounding,
)
from vlmimic_pipeline.io.masks import mask_video_bytes
from vlmimic_pipeline.io.mcap_video import DemoVideoWriter, VideoFormatError
from vlmimic_pipeline.io.records import INTERACTION_COLUMNS

W, H, FRAMES = 16, 12, 4
K = np.array([[12.0, 0.0, 8.0], [0.0, 12.0, 6.0], [0.0, 0.0, 1.0]])
STAMPS = [10**9 + i * 10**8 for i in range(FRAMES)]
CAMERA = pose_to_matrix([0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0])       # looking down at the table
GRASP = pose_to_matrix([0.0, 0.0, 0.03, 0.0, 0.0, 0.0, 1.0])
KEYPOINTS = np.array([[0.0, 0.0, 0.1 + 0.02 * k, 0.0, 0.0, 0.0, 1.0] for k in range(3)])
MASTER = np.array([0.4, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])


def block_pose(i: int) -> np.ndarray:
    return np.array([0.1, 0.02 * i, 0.02, 0.0, 0.0, 0.0, 1.0])


def masks():
    out = []
    for i in range(FRAMES):
        mask = np.zeros((H, W), np.uint16)
        mask[2:5, 3 + i:6 + i] = 1       # block
        mask[8:11, 10:14] = 2            # plate
        out.append(mask)
    return out


@pytest.fixture(scope="module")
def grounded(tmp_path_factory):
    """A tiny demo MCAP (with ground truth, which must not be exported) and its grounding bundles."""
    import trimesh

    root = tmp_path_factory.mktemp("export")
    video = root / "demo.mcap"
    yy, xx = np.mgrid[0:H, 0:W]
    with DemoVideoWriter(video, width=W, height=H, K=K, fps=10.0, source="test", color_format="png") as writer:
        for i, stamp in enumerate(STAMPS):
            color = np.stack([xx * 15, yy * 20, np.full_like(xx, 60 * i)], -1).astype(np.uint8)
            depth = np.full((H, W), 0.9, np.float32)
            depth[0, :] = 0.0                                        # one invalid row
            writer.add_frame(stamp, color, depth, CAMERA, hand_pose=block_pose(i) + [0, 0, 0.03, 0, 0, 0, 0],
                             hand_aperture_m=0.04, instances=masks()[i])
        writer.set_instance_labels({1: "block", 2: "plate"})
        writer.set_ground_truth({"task": "secret", "segments": [], "objects": []})
    segments_table = pd.DataFrame([{"segment": 0, "object": "block", "start_frame": 1, "end_frame": 3, "grasp_frame": 1,
                                    "release_frame": 3, "hand_path_m": 0.06, "kept": True, "reason": ""},
                                   {"segment": 1, "object": "plate", "start_frame": 2, "end_frame": 2, "grasp_frame": 2,
                                    "release_frame": 2, "hand_path_m": 0.0, "kept": False,
                                    "reason": "hand path 0.000 m < γ"}])
    distances = pd.DataFrame([(i, STAMPS[i], label, d) for i in range(FRAMES)
                              for label, d in (("block", 0.05 - 0.02 * i), ("plate", float("nan")))],
                             columns=["frame", "stamp_ns", "object", "distance_m"])
    segments = save_bundle(ArtifactBundle(tables={"segments": segments_table, "distances": distances},
                                          files={"masks.mcap": mask_video_bytes(STAMPS, masks(), {1: "block", 2: "plate"})},
                                          doc={"perception": "privileged"}), root / "video_segments")
    grasp = matrix_to_pose(GRASP)
    interaction = {"subtask": 1, "grasp_subtask": 0, "slave": "block", "master": "plate",
                   "description": "put the block on the plate", "start_frame": 1, "end_frame": 3,
                   "grasp_xyz": grasp[:3].tolist(), "grasp_quat_xyzw": grasp[3:].tolist(), "grasp_width_m": 0.04,
                   "slave_xyz": block_pose(1)[:3].tolist(), "slave_quat_xyzw": block_pose(1)[3:].tolist(),
                   "slave_extents": [0.04, 0.04, 0.04], "master_xyz": MASTER[:3].tolist(),
                   "master_quat_xyzw": MASTER[3:].tolist(), "master_extents": [0.2, 0.2, 0.02],
                   "keypoints": KEYPOINTS.tolist(), "track_fitness": 0.9, "grasp_rigidity_m": 0.001}
    pose_tracks = pd.DataFrame([{"subtask": 1, "object": "block", "frame": i, "xyz": block_pose(i)[:3].tolist(),
                                 "quat_xyzw": block_pose(i)[3:].tolist()} for i in (1, 2, 3)]
                               + [{"subtask": 1, "object": "plate", "frame": i, "xyz": MASTER[:3].tolist(),
                                   "quat_xyzw": MASTER[3:].tolist()} for i in (1, 2, 3)])
    hand_track = pd.DataFrame([{"frame": i, "xyz": (block_pose(i)[:3] + [0, 0, 0.03]).tolist(),
                                "quat_xyzw": [0.0, 0.0, 0.0, 1.0], "aperture_m": 0.04} for i in range(FRAMES)])
    mesh = trimesh.creation.box(extents=[0.04, 0.04, 0.04]).export(file_type="ply")
    interactions = save_bundle(ArtifactBundle(
        tables={"interactions": pd.DataFrame([interaction], columns=INTERACTION_COLUMNS), "pose_tracks": pose_tracks,
                "hand_track": hand_track}, files={"models/block.ply": mesh}, doc={"perception": "privileged"}),
        root / "interactions")
    return video, load_bundle(segments), load_bundle(interactions)


def read_export(path):
    with open(path, "rb") as stream:
        reader = make_reader(stream, validate_crcs=True)
        summary = reader.get_summary()
        schemas = {c.topic: summary.schemas[c.schema_id].name if c.schema_id else "" for c in summary.channels.values()}
        protobuf, messages = DecoderFactory(), {}
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            if channel.message_encoding == "json":
                decoded = json.loads(message.data)
            else:
                decoded = protobuf.decoder_for(channel.message_encoding, schema)(message.data)
            messages.setdefault(channel.topic, []).append((message.log_time, decoded))
        metadata = {record.name: dict(record.metadata) for record in reader.iter_metadata()}
    return schemas, messages, metadata


EXPECTED_SCHEMAS = {
    "/camera/color": "foxglove.CompressedImage", "/camera/depth": "foxglove.RawImage",
    "/camera/calibration": "foxglove.CameraCalibration", "/tf": "foxglove.FrameTransforms",
    TOPIC_MASKS: "foxglove.RawImage", TOPIC_MASK_LABELS: "foxglove.ImageAnnotations",
    TOPIC_CLOUD: "foxglove.PointCloud", TOPIC_DISTANCES: "vlmimic.HandObjectDistances",
    TOPIC_HAND: "foxglove.PoseInFrame", TOPIC_OBJECT_TF: "foxglove.FrameTransforms",
    TOPIC_OBJECTS: "foxglove.SceneUpdate", TOPIC_TRAJECTORIES: "foxglove.SceneUpdate",
    TOPIC_KEYPOINTS: "foxglove.PosesInFrame", TOPIC_GRASPS: "foxglove.PosesInFrame", TOPIC_SEGMENTS: "foxglove.Log",
}


@pytest.fixture(scope="module")
def exported(grounded, tmp_path_factory):
    video, segments, interactions = grounded
    out = tmp_path_factory.mktemp("out") / "grounded.mcap"
    result = export_grounding(video, segments, interactions, out, cloud_stride=1)
    return result, read_export(out)


def test_export_has_expected_topics_and_schemas(exported):
    result, (schemas, messages, _) = exported
    assert {topic: schemas[topic] for topic in EXPECTED_SCHEMAS} == EXPECTED_SCHEMAS
    per_frame = ("/camera/color", "/camera/depth", TOPIC_MASKS, TOPIC_MASK_LABELS, TOPIC_CLOUD, TOPIC_DISTANCES,
                 TOPIC_HAND, TOPIC_OBJECT_TF)
    assert {topic: len(messages[topic]) for topic in per_frame} == {topic: FRAMES for topic in per_frame}
    assert [stamp for stamp, _ in messages[TOPIC_CLOUD]] == STAMPS            # grounding lines up with the frames
    assert len(messages[TOPIC_OBJECTS]) == 1 and len(messages[TOPIC_TRAJECTORIES]) == 1
    assert result.root_frame == "world" and result.frames == FRAMES
    assert result.topics[TOPIC_CLOUD] == FRAMES


def test_ground_truth_is_not_exported(exported):
    _, (_, _, metadata) = exported
    assert "ground_truth" not in metadata
    assert metadata["grounding_export"]["segments"] == "2" and metadata["grounding_export"]["kept"] == "1"
    assert json.loads(metadata["grounding_export"]["mask_labels"]) == {"1": "block", "2": "plate"}


def test_point_cloud_matches_depth(exported):
    _, (_, messages, _) = exported
    cloud = messages[TOPIC_CLOUD][0][1]
    assert cloud.frame_id == "camera" and [f.name for f in cloud.fields] == ["x", "y", "z", "red", "green", "blue", "alpha"]
    points = np.frombuffer(cloud.data, dtype=[("xyz", "<f4", 3), ("rgba", "u1", 4)])
    assert len(points) == (H - 1) * W                                          # the invalid row is left out
    np.testing.assert_allclose(points["xyz"][:, 2], 0.9, atol=1e-6)
    u = (points["xyz"][:, 0] * K[0, 0] / 0.9 + K[0, 2])
    np.testing.assert_allclose(u, np.tile(np.arange(W), H - 1), atol=1e-4)


def test_masks_and_labels(exported):
    _, (_, messages, _) = exported
    image = messages[TOPIC_MASKS][2][1]
    rgb = np.frombuffer(image.data, np.uint8).reshape(H, W, 3)
    ids = masks()[2]
    assert np.all(rgb[ids == 0] == 0) and np.all(rgb[ids == 1] == rgb[2, 5]) and np.any(rgb[ids == 1] != rgb[ids == 2][0])
    texts = {t.text: (t.position.x, t.position.y) for t in messages[TOPIC_MASK_LABELS][2][1].texts}
    assert texts == {"block": pytest.approx((6.0, 3.0)), "plate": pytest.approx((11.5, 9.0))}


def test_object_frames_follow_pose_tracks_and_hold_before(exported):
    _, (_, messages, _) = exported
    for index, (_, transforms) in enumerate(messages[TOPIC_OBJECT_TF]):
        block = next(t for t in transforms.transforms if t.child_frame_id == "object/block")
        assert block.parent_frame_id == "world"
        expected = block_pose(max(index, 1))                                  # frame 0: held at the first tracked pose
        np.testing.assert_allclose([block.translation.x, block.translation.y, block.translation.z], expected[:3])
    entities = {e.id: e for e in messages[TOPIC_OBJECTS][0][1].entities}
    assert len(entities["object/block"].triangles[0].points) == 12 * 3       # the box mesh: 12 triangles
    assert entities["object/plate"].cubes[0].size.z == pytest.approx(0.02)   # no mesh: a box of its extents
    assert entities["object/block"].frame_locked


def test_trajectory_keypoints_in_root_frame(exported):
    _, (_, messages, _) = exported
    stamp, poses = messages[TOPIC_KEYPOINTS][0]
    assert stamp == STAMPS[1] and poses.frame_id == "world"
    xyz = np.array([[p.position.x, p.position.y, p.position.z] for p in poses.poses])
    np.testing.assert_allclose(xyz, KEYPOINTS[:, :3] + MASTER[:3])          # slave-in-master, master at (0.4, 0, 0)
    grasp = messages[TOPIC_GRASPS][0][1].poses[0].position
    np.testing.assert_allclose([grasp.x, grasp.y, grasp.z], block_pose(1)[:3] + [0, 0, 0.03])
    line = messages[TOPIC_TRAJECTORIES][0][1].entities[0].lines[0]
    assert len(line.points) == len(KEYPOINTS)


def test_segment_events_and_distances(exported):
    _, (_, messages, _) = exported
    logs = [(stamp, log.message) for stamp, log in messages[TOPIC_SEGMENTS]]
    assert (STAMPS[1], "segment 0 (hand-block): contact starts, kept") in logs
    assert (STAMPS[2], "segment 1 (hand-plate): contact starts, dropped: hand path 0.000 m < γ") in logs
    assert any("subtask 1: put the block on the plate" in text for _, text in logs)
    assert messages[TOPIC_DISTANCES][1][1] == {"block": pytest.approx(0.03), "plate": None}   # NaN -> null


def test_in_memory_segments_without_interactions(grounded, tmp_path):
    video, segments, _ = grounded
    result = SegmentsResult(segments.tables["distances"], segments.tables["segments"], FRAMES, "privileged", masks(),
                            {1: "block", 2: "plate"})
    export = export_grounding(video, result, None, tmp_path / "seg.mcap")
    schemas, messages, _ = read_export(export.path)
    assert TOPIC_OBJECTS not in schemas and TOPIC_CLOUD in schemas and len(messages[TOPIC_MASKS]) == FRAMES
    cloud = messages[TOPIC_CLOUD][0][1]
    assert len(cloud.data) // cloud.point_stride == len(range(0, H, 2)[1:]) * len(range(0, W, 2))   # default stride 2


def test_mask_count_mismatch_is_refused(grounded, tmp_path):
    video, segments, _ = grounded
    short = SegmentsResult(segments.tables["distances"], segments.tables["segments"], 2, "privileged", masks()[:2], {})
    with pytest.raises(VideoFormatError, match="segments hold 2 mask frames, the video has 4"):
        export_grounding(video, short, None, tmp_path / "bad.mcap")
    assert not (tmp_path / "bad.mcap").exists()


def test_rerun_export(grounded, tmp_path):
    pytest.importorskip("rerun")
    from rerun.chunk import RrdReader

    from vlmimic_pipeline.io.foxglove_export import export_grounding_rerun

    video, segments, interactions = grounded
    path = export_grounding_rerun(video, segments, interactions, tmp_path / "grounded.rrd")
    entities = {chunk.entity_path for chunk in RrdReader(str(path)).store().stream()}
    assert {"/world/camera/image", "/world/camera/depth", "/world/camera/masks", "/world/objects/block",
            "/world/trajectories/1", "/distances/block", "/segments"} <= entities
    assert not list(tmp_path.glob(".grounded.rrd.*"))
