"""A grounded video as one MCAP that Foxglove opens: the recording plus what grounding made of it.

The source channels (colour, depth, calibration, /tf, hand) are copied as they are; the grounding
adds, per frame at the frame's stamp (so the timeline lines up):

| topic | schema | what |
| --- | --- | --- |
| `/grounding/masks` | foxglove.RawImage rgb8 | instance masks, one colour per object |
| `/grounding/mask_labels` | foxglove.ImageAnnotations | object names at mask centroids |
| `/grounding/cloud` | foxglove.PointCloud | back-projected depth (camera frame), tinted by mask |
| `/grounding/distances` | JSON | hand-to-object distance per object (Plot panel) |
| `/grounding/hand` | foxglove.PoseInFrame | hand track used by grounding |
| `/grounding/object_tf` | foxglove.FrameTransforms | `<root>` -> `object/<name>` from the pose tracks |
| `/grounding/objects` | foxglove.SceneUpdate | object models (mesh or box), locked to their frames |
| `/grounding/trajectories` | foxglove.SceneUpdate | each slave-in-master keypoint path, in the root frame |
| `/grounding/keypoints`, `/grounding/grasps` | foxglove.PosesInFrame | keypoint poses, grasp poses |
| `/grounding/segments` | foxglove.Log | contact start/end of each segment, kept or dropped by γ |

`<root>` is `world` when the recording has camera poses, else `camera` (ROS / folder recordings).
An object is shown at its first tracked pose until its track starts and at its last after it ends:
grounding itself assumes untouched objects stay put. The `ground_truth` record is never copied.
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.CubePrimitive_pb2 import CubePrimitive
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
from foxglove_schemas_protobuf.Point2_pb2 import Point2
from foxglove_schemas_protobuf.Point3_pb2 import Point3
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.PosesInFrame_pb2 import PosesInFrame
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.SpherePrimitive_pb2 import SpherePrimitive
from foxglove_schemas_protobuf.TextAnnotation_pb2 import TextAnnotation
from foxglove_schemas_protobuf.TextPrimitive_pb2 import TextPrimitive
from foxglove_schemas_protobuf.TriangleListPrimitive_pb2 import TriangleListPrimitive
from google.protobuf.timestamp_pb2 import Timestamp
from mcap.reader import make_reader
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from mcap_protobuf.schema import build_file_descriptor_set

from vlmimic_pipeline.geometry import matrix_to_pose, pose_to_matrix
from vlmimic_pipeline.io.artifacts import ArtifactBundle, atomic_stream
from vlmimic_pipeline.io.mcap_video import (
    CAMERA_FRAME,
    METADATA_DEMO,
    METADATA_INSTANCE_LABELS,
    WORLD_FRAME,
    DemoVideo,
    VideoFormatError,
)
from vlmimic_pipeline.perception.pointcloud import backproject

TOPIC_MASKS = "/grounding/masks"
TOPIC_MASK_LABELS = "/grounding/mask_labels"
TOPIC_CLOUD = "/grounding/cloud"
TOPIC_DISTANCES = "/grounding/distances"
TOPIC_HAND = "/grounding/hand"
TOPIC_OBJECT_TF = "/grounding/object_tf"
TOPIC_OBJECTS = "/grounding/objects"
TOPIC_TRAJECTORIES = "/grounding/trajectories"
TOPIC_KEYPOINTS = "/grounding/keypoints"
TOPIC_GRASPS = "/grounding/grasps"
TOPIC_SEGMENTS = "/grounding/segments"
METADATA_EXPORT = "grounding_export"

# Tableau-like palette: distinct at a glance, id 0 (background) stays black.
PALETTE = np.array([[0, 0, 0], [31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189],
                    [140, 86, 75], [227, 119, 194], [127, 127, 127], [188, 189, 34], [23, 190, 207]], np.uint8)
_DISTANCE_SCHEMA = json.dumps({"title": "HandObjectDistances", "type": "object",
                               "additionalProperties": {"type": ["number", "null"]}}).encode()
_CLOUD_FIELDS = [("x", 0, PackedElementField.FLOAT32), ("y", 4, PackedElementField.FLOAT32),
                 ("z", 8, PackedElementField.FLOAT32), ("red", 12, PackedElementField.UINT8),
                 ("green", 13, PackedElementField.UINT8), ("blue", 14, PackedElementField.UINT8),
                 ("alpha", 15, PackedElementField.UINT8)]
_CLOUD_DTYPE = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("rgba", "u1", 4)])


@dataclass
class GroundingExport:
    path: Path
    frames: int
    topics: dict[str, int]        # messages written per topic (copied and new)
    root_frame: str


@dataclass
class _Segments:
    table: pd.DataFrame
    distances: pd.DataFrame
    masks: list[np.ndarray]
    labels: dict[int, str]
    perception: str


@dataclass
class _Interactions:
    table: pd.DataFrame
    pose_tracks: pd.DataFrame
    hand_track: pd.DataFrame
    meshes: dict[str, bytes]


def _segments_input(segments) -> _Segments:
    """A `video_segments` bundle or an in-memory `SegmentsResult`."""
    if isinstance(segments, ArtifactBundle):
        from vlmimic_pipeline.io.masks import read_mask_video

        masks, labels = read_mask_video(segments.file_path("masks.mcap")) if "masks.mcap" in segments.files else ([], {})
        return _Segments(segments.tables["segments"], segments.tables.get("distances", pd.DataFrame()), masks, labels,
                         str(segments.doc.get("perception", "unknown")))
    return _Segments(segments.segments, segments.distances, list(segments.masks), dict(segments.mask_labels),
                     segments.perception)


def _interactions_input(interactions) -> _Interactions | None:
    """An `interactions` bundle, an in-memory `InteractionsResult`, or None."""
    if interactions is None:
        return None
    if isinstance(interactions, ArtifactBundle):
        meshes = {Path(name).stem: interactions.read_file(name) for name in interactions.files
                  if name.startswith("models/") and name.endswith(".ply")}
        return _Interactions(interactions.tables["interactions"], interactions.tables.get("pose_tracks", pd.DataFrame()),
                             interactions.tables.get("hand_track", pd.DataFrame()), meshes)
    from vlmimic_pipeline.io.records import interactions_table

    return _Interactions(interactions_table(interactions), interactions.pose_tracks, interactions.hand_track,
                         dict(interactions.meshes))


# ----------------------------------------------------------------------------------------------
# message builders


def _stamp(stamp_ns: int) -> Timestamp:
    stamp = Timestamp()
    stamp.FromNanoseconds(int(stamp_ns))
    return stamp


def _pose(T: np.ndarray) -> Pose:
    p = matrix_to_pose(T)
    pose = Pose()
    pose.position.x, pose.position.y, pose.position.z = (float(v) for v in p[:3])
    pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w = (float(v) for v in p[3:])
    return pose


def _color(rgb, alpha: float = 1.0) -> Color:
    r, g, b = (float(v) / 255.0 for v in rgb)
    return Color(r=r, g=g, b=b, a=alpha)


def _palette(instance: int) -> np.ndarray:
    return PALETTE[1 + (int(instance) - 1) % (len(PALETTE) - 1)] if instance else PALETTE[0]


def mask_image(stamp_ns: int, mask: np.ndarray) -> RawImage:
    ids = np.asarray(mask).astype(np.int64)
    lut = np.stack([_palette(i) for i in range(int(ids.max(initial=0)) + 1)])
    rgb = np.ascontiguousarray(lut[ids])
    return RawImage(timestamp=_stamp(stamp_ns), frame_id=CAMERA_FRAME, width=rgb.shape[1], height=rgb.shape[0],
                    encoding="rgb8", step=rgb.shape[1] * 3, data=rgb.tobytes())


def mask_labels(stamp_ns: int, mask: np.ndarray, labels: dict[int, str]) -> ImageAnnotations:
    message = ImageAnnotations()
    for instance, label in sorted(labels.items()):
        rows, cols = np.nonzero(mask == instance)
        if len(rows):
            message.texts.append(TextAnnotation(
                timestamp=_stamp(stamp_ns), position=Point2(x=float(cols.mean()), y=float(rows.mean())), text=label,
                font_size=12.0, text_color=_color((255, 255, 255)), background_color=_color(_palette(instance), 0.8)))
    return message


def point_cloud(stamp_ns: int, color: np.ndarray, depth_m: np.ndarray, K: np.ndarray, mask: np.ndarray | None,
                stride: int) -> PointCloud:
    """Camera-frame points of the valid depth pixels (every `stride`-th), coloured, masks tinted in."""
    points = backproject(depth_m, K, None, stride)
    sub = depth_m[::stride, ::stride] > 0
    rgb = color[::stride, ::stride][sub].astype(np.float32)
    if mask is not None:
        ids = mask[::stride, ::stride][sub]
        tint = np.stack([_palette(i) for i in range(int(ids.max(initial=0)) + 1)])[ids].astype(np.float32)
        rgb = np.where(ids[:, None] > 0, 0.5 * rgb + 0.5 * tint, rgb)
    packed = np.zeros(len(points), _CLOUD_DTYPE)
    packed["x"], packed["y"], packed["z"] = points[:, 0], points[:, 1], points[:, 2]
    packed["rgba"][:, :3] = np.clip(np.round(rgb), 0, 255).astype(np.uint8)
    packed["rgba"][:, 3] = 255
    message = PointCloud(timestamp=_stamp(stamp_ns), frame_id=CAMERA_FRAME, point_stride=_CLOUD_DTYPE.itemsize,
                         data=packed.tobytes())
    message.pose.orientation.w = 1.0
    message.fields.extend(PackedElementField(name=n, offset=o, type=t) for n, o, t in _CLOUD_FIELDS)
    return message


def _mesh_triangles(data: bytes) -> np.ndarray | None:
    """(N*3, 3) triangle-list vertices of a PLY mesh, or None if it does not load."""
    try:
        import trimesh

        mesh = trimesh.load(io.BytesIO(data), file_type="ply", force="mesh")
        return np.asarray(mesh.vertices)[np.asarray(mesh.faces).reshape(-1)]
    except Exception:  # noqa: BLE001 - any unloadable model is drawn as its box instead
        return None


def object_models(stamp_ns: int, objects: dict[str, dict]) -> SceneUpdate:
    """One entity per object in its own frame (locked to `object/<name>`): the mesh, else a box."""
    update = SceneUpdate()
    for index, (label, info) in enumerate(sorted(objects.items()), start=1):
        entity = SceneEntity(timestamp=_stamp(stamp_ns), frame_id=f"object/{label}", id=f"object/{label}",
                             frame_locked=True)
        color = _color(_palette(index), 0.6)
        identity = Pose()
        identity.orientation.w = 1.0
        triangles = _mesh_triangles(info["mesh"]) if info.get("mesh") else None
        if triangles is not None and len(triangles):
            primitive = TriangleListPrimitive(pose=identity, color=color)
            primitive.points.extend(Point3(x=float(x), y=float(y), z=float(z)) for x, y, z in triangles)
            entity.triangles.append(primitive)
        elif info.get("extents") is not None:
            cube = CubePrimitive(pose=identity, color=color)
            cube.size.x, cube.size.y, cube.size.z = (float(v) for v in info["extents"])
            entity.cubes.append(cube)
        entity.texts.append(TextPrimitive(pose=identity, billboard=True, font_size=14.0, scale_invariant=True,
                                          color=_color((255, 255, 255)), text=label))
        update.entities.append(entity)
    return update


def _row_matrix(row, prefix: str) -> np.ndarray:
    return pose_to_matrix(np.concatenate([np.asarray(row[f"{prefix}_xyz"], float),
                                          np.asarray(row[f"{prefix}_quat_xyzw"], float)]))


def interaction_paths(stamp_ns: int, row, root: str) -> tuple[SceneUpdate, PosesInFrame, PosesInFrame]:
    """The keypoint path of one interaction in the root frame, its keypoint poses and its grasp pose."""
    T_root_master = _row_matrix(row, "master")
    # from Parquet a list of poses comes back as an object array of arrays
    keypoints = [T_root_master @ pose_to_matrix(np.asarray(k, float)) for k in row["keypoints"]]
    T_root_tcp = _row_matrix(row, "slave") @ _row_matrix(row, "grasp")
    entity = SceneEntity(timestamp=_stamp(stamp_ns), frame_id=root, id=f"interaction/{int(row['subtask'])}")
    color = _color(_palette(int(row["subtask"]) + 1))
    identity = Pose()
    identity.orientation.w = 1.0
    line = LinePrimitive(type=LinePrimitive.LINE_STRIP, pose=identity, thickness=4.0, scale_invariant=True, color=color)
    line.points.extend(Point3(x=float(T[0, 3]), y=float(T[1, 3]), z=float(T[2, 3])) for T in keypoints)
    entity.lines.append(line)
    for T in keypoints:
        sphere = SpherePrimitive(pose=_pose(T), color=color)
        sphere.size.x = sphere.size.y = sphere.size.z = 0.01
        entity.spheres.append(sphere)
    if keypoints:
        entity.texts.append(TextPrimitive(pose=_pose(keypoints[-1]), billboard=True, font_size=12.0,
                                          scale_invariant=True, color=color, text=str(row["description"])))
    update = SceneUpdate()
    update.entities.append(entity)
    poses = PosesInFrame(timestamp=_stamp(stamp_ns), frame_id=root)
    poses.poses.extend(_pose(T) for T in keypoints)
    grasp = PosesInFrame(timestamp=_stamp(stamp_ns), frame_id=root)
    grasp.poses.append(_pose(T_root_tcp))
    return update, poses, grasp


def _held_tracks(pose_tracks: pd.DataFrame, frames: int) -> dict[str, list[np.ndarray | None]]:
    """Per object a pose for every frame: tracked where tracked, else held at the nearest tracked pose."""
    out: dict[str, list[np.ndarray | None]] = {}
    if pose_tracks.empty:
        return out
    for label, rows in pose_tracks.groupby("object", sort=True):
        rows = rows.drop_duplicates("frame").sort_values("frame")   # overlapping subtasks: first track wins
        known = {int(r.frame): pose_to_matrix(np.r_[r.xyz, r.quat_xyzw]) for r in rows.itertuples()}
        order = sorted(known)
        track = []
        for frame in range(frames):
            position = int(np.searchsorted(order, frame, side="right")) - 1
            track.append(known[order[max(position, 0)]])
        out[str(label)] = track
    return out


class _Output:
    """A protobuf / JSON / copied-channel MCAP writer that counts messages per topic."""

    def __init__(self, stream):
        self.writer = McapWriter(stream, compression=CompressionType.ZSTD, enable_crcs=True)
        self.writer.start(profile="", library="vlmimic-pipeline grounding export")
        self.channels: dict[str, int] = {}
        self.schemas: dict[str, int] = {}
        self.counts: dict[str, int] = {}

    def _schema(self, name: str, encoding: str, data: bytes) -> int:
        if name not in self.schemas:
            self.schemas[name] = self.writer.register_schema(name=name, encoding=encoding, data=data)
        return self.schemas[name]

    def channel(self, topic: str, schema_name: str, schema_encoding: str, schema_data: bytes, message_encoding: str,
                metadata: dict | None = None) -> int:
        if topic not in self.channels:
            schema_id = self._schema(schema_name, schema_encoding, schema_data) if schema_name else 0
            self.channels[topic] = self.writer.register_channel(topic=topic, message_encoding=message_encoding,
                                                                schema_id=schema_id, metadata=metadata or {})
        return self.channels[topic]

    def raw(self, channel_id: int, topic: str, stamp_ns: int, data: bytes, publish_time: int | None = None) -> None:
        self.writer.add_message(channel_id, log_time=int(stamp_ns), data=data,
                                publish_time=int(stamp_ns if publish_time is None else publish_time))
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def protobuf(self, topic: str, message, stamp_ns: int) -> None:
        cls = type(message)
        channel = self.channel(topic, cls.DESCRIPTOR.full_name, "protobuf",
                               build_file_descriptor_set(cls).SerializeToString(), "protobuf")
        self.raw(channel, topic, stamp_ns, message.SerializeToString())

    def json(self, topic: str, document: dict, stamp_ns: int) -> None:
        channel = self.channel(topic, "vlmimic.HandObjectDistances", "jsonschema", _DISTANCE_SCHEMA, "json")
        self.raw(channel, topic, stamp_ns, json.dumps(document, allow_nan=False).encode())


def _finite_or_none(value) -> float | None:
    value = float(value)
    return value if np.isfinite(value) else None


# ----------------------------------------------------------------------------------------------
# export


def export_grounding(video_path, segments, interactions, out_path, *, cloud_stride: int = 2) -> GroundingExport:
    """Write `out_path`: the demonstration at `video_path` with its grounding on foxglove schemas.

    `segments`: the `video_segments` bundle (or a `SegmentsResult`); `interactions`: the
    `interactions` bundle (or an `InteractionsResult`), or None to show segmentation only.
    `cloud_stride`: keep every n-th pixel in both directions for the point clouds.
    """
    video_path, out_path = Path(video_path), Path(out_path)
    video = DemoVideo(video_path)            # validates, and decodes the frames we need
    seg = _segments_input(segments)
    inter = _interactions_input(interactions)
    frames = len(video)
    if seg.masks and len(seg.masks) != frames:
        raise VideoFormatError(video_path, f"segments hold {len(seg.masks)} mask frames, the video has {frames}")
    stamps = video.stamps_ns()
    stamp_index = {int(s): i for i, s in enumerate(stamps)}
    first = video.frame(0)
    root = WORLD_FRAME if first.T_world_camera is not None else CAMERA_FRAME

    distances = {}
    if not seg.distances.empty:
        for frame, rows in seg.distances.groupby("frame"):
            distances[int(frame)] = {str(r.object): _finite_or_none(r.distance_m) for r in rows.itertuples()}
    events: dict[int, list[str]] = {}
    for row in seg.table.itertuples():
        verdict = "kept" if bool(row.kept) else f"dropped: {row.reason}"
        events.setdefault(int(row.start_frame), []).append(f"segment {row.segment} (hand-{row.object}): contact starts, {verdict}")
        events.setdefault(int(row.end_frame), []).append(f"segment {row.segment} (hand-{row.object}): contact ends")
    hand = {}
    tracks: dict[str, list] = {}
    by_start: dict[int, list] = {}
    objects: dict[str, dict] = {}
    if inter is not None:
        if not inter.hand_track.empty:
            hand = {int(r.frame): np.r_[r.xyz, r.quat_xyzw] for r in inter.hand_track.itertuples()}
        tracks = _held_tracks(inter.pose_tracks, frames)
        for _, row in inter.table.iterrows():
            by_start.setdefault(int(row["start_frame"]), []).append(row)
            events.setdefault(int(row["start_frame"]), []).append(
                f"subtask {row['subtask']}: {row['description']} ({row['slave']} in {row['master']})")
            for role in ("slave", "master"):
                objects.setdefault(str(row[role]), {"extents": np.asarray(row[f"{role}_extents"], float)})
        for label, mesh in inter.meshes.items():
            objects.setdefault(label, {})["mesh"] = mesh
        objects = {label: info for label, info in objects.items() if label in tracks}

    with open(video_path, "rb") as source, atomic_stream(out_path) as stream:
        out = _Output(stream)
        reader = make_reader(source, validate_crcs=True)
        frame_iter = video.frames()
        copied: dict[int, int] = {}
        pending_stamp = None

        def grounding_for(index: int) -> None:
            frame = next(frame_iter)
            stamp = int(stamps[index])
            mask = seg.masks[index] if seg.masks else None
            if mask is not None:
                out.protobuf(TOPIC_MASKS, mask_image(stamp, mask), stamp)
                out.protobuf(TOPIC_MASK_LABELS, mask_labels(stamp, mask, seg.labels), stamp)
            out.protobuf(TOPIC_CLOUD, point_cloud(stamp, frame.color, frame.depth_m, frame.K, mask, cloud_stride), stamp)
            if index in distances:
                out.json(TOPIC_DISTANCES, distances[index], stamp)
            if index in hand:
                message = PoseInFrame(timestamp=_stamp(stamp), frame_id=root, pose=_pose(pose_to_matrix(hand[index])))
                out.protobuf(TOPIC_HAND, message, stamp)
            if tracks:
                transforms = FrameTransforms()
                for label, track in tracks.items():
                    pose = _pose(track[index])
                    transform = FrameTransform(timestamp=_stamp(stamp), parent_frame_id=root,
                                               child_frame_id=f"object/{label}")
                    transform.translation.x, transform.translation.y, transform.translation.z = (
                        pose.position.x, pose.position.y, pose.position.z)
                    transform.rotation.CopyFrom(pose.orientation)
                    transforms.transforms.append(transform)
                out.protobuf(TOPIC_OBJECT_TF, transforms, stamp)
            if index == 0 and objects:
                out.protobuf(TOPIC_OBJECTS, object_models(stamp, objects), stamp)
            for row in by_start.get(index, []):
                update, keypoints, grasp = interaction_paths(stamp, row, root)
                out.protobuf(TOPIC_TRAJECTORIES, update, stamp)
                out.protobuf(TOPIC_KEYPOINTS, keypoints, stamp)
                out.protobuf(TOPIC_GRASPS, grasp, stamp)
            for text in events.get(index, []):
                out.protobuf(TOPIC_SEGMENTS, Log(timestamp=_stamp(stamp), level=Log.INFO, message=text,
                                                 name="grounding"), stamp)

        # The source in log-time order; a frame's grounding follows the frame's own messages.
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            if pending_stamp is not None and message.log_time != pending_stamp:
                grounding_for(stamp_index[pending_stamp])
                pending_stamp = None
            if channel.id not in copied:
                copied[channel.id] = out.channel(
                    channel.topic, schema.name if schema else "", schema.encoding if schema else "",
                    schema.data if schema else b"", channel.message_encoding, dict(channel.metadata))
            out.raw(copied[channel.id], channel.topic, message.log_time, message.data, message.publish_time)
            if message.log_time in stamp_index:
                pending_stamp = message.log_time
        if pending_stamp is not None:
            grounding_for(stamp_index[pending_stamp])
        for record in reader.iter_metadata():
            if record.name in (METADATA_DEMO, METADATA_INSTANCE_LABELS):   # never METADATA_GROUND_TRUTH
                out.writer.add_metadata(record.name, dict(record.metadata))
        out.writer.add_metadata(METADATA_EXPORT, {
            "video": video_path.name, "perception": seg.perception, "root_frame": root,
            "segments": str(len(seg.table)), "kept": str(int(seg.table["kept"].astype(bool).sum()) if len(seg.table) else 0),
            "interactions": str(0 if inter is None else len(inter.table)),
            "mask_labels": json.dumps({str(k): v for k, v in sorted(seg.labels.items())})})
        out.writer.finish()
    return GroundingExport(out_path, frames, dict(out.counts), root)


# ----------------------------------------------------------------------------------------------
# Rerun (optional extra `rerun`): the same content as an .rrd recording


def export_grounding_rerun(video_path, segments, interactions, out_path, *, cloud_stride: int = 2) -> Path:
    """Write the grounding as a Rerun `.rrd` (needs `rerun-sdk`; imported only here).

    Entities: `world/camera` (pinhole, pose when recorded) with `image`, `depth`, `masks`;
    `world/objects/<name>` (pose track + mesh), `world/hand`, `world/trajectories/<subtask>`,
    `distances/<object>` scalars and `segments` text log; timelines `frame` and `time` (s).
    """
    try:
        import rerun as rr
    except ImportError as error:
        raise RuntimeError("the Rerun export needs the optional `rerun` extra (pip install rerun-sdk)") from error
    import os
    import tempfile

    video_path, out_path = Path(video_path), Path(out_path)
    video = DemoVideo(video_path)
    seg = _segments_input(segments)
    inter = _interactions_input(interactions)
    frames = len(video)
    if seg.masks and len(seg.masks) != frames:
        raise VideoFormatError(video_path, f"segments hold {len(seg.masks)} mask frames, the video has {frames}")
    stamps = video.stamps_ns()
    out_path.parent.mkdir(parents=True, exist_ok=True)
    fd, temp_name = tempfile.mkstemp(dir=out_path.parent, prefix=f".{out_path.name}.", suffix=".tmp")
    os.close(fd)
    rec = rr.RecordingStream("vlmimic_grounding", recording_id=video_path.stem)
    try:
        rec.save(temp_name)
        rec.log("world/camera", rr.AnnotationContext(
            [(i, label, tuple(int(c) for c in _palette(i))) for i, label in sorted(seg.labels.items())]), static=True)
        rec.log("world/camera", rr.Pinhole(image_from_camera=video.K, width=video.info.width,
                                           height=video.info.height, camera_xyz=rr.ViewCoordinates.RDF), static=True)
        tracks = _held_tracks(inter.pose_tracks, frames) if inter is not None else {}
        hand = ({int(r.frame): np.asarray(r.xyz, float) for r in inter.hand_track.itertuples()}
                if inter is not None and not inter.hand_track.empty else {})
        if inter is not None:
            for label, data in inter.meshes.items():
                triangles = _mesh_triangles(data)
                if triangles is not None and label in tracks:
                    rec.log(f"world/objects/{label}", rr.Mesh3D(vertex_positions=triangles,
                                                                triangle_indices=np.arange(len(triangles)).reshape(-1, 3)),
                            static=True)
        starts = {}
        if inter is not None:
            for _, row in inter.table.iterrows():
                starts.setdefault(int(row["start_frame"]), []).append(row)
        events: dict[int, list[str]] = {}
        for row in seg.table.itertuples():
            events.setdefault(int(row.start_frame), []).append(
                f"segment {row.segment} (hand-{row.object}) starts, {'kept' if bool(row.kept) else 'dropped'}")
            events.setdefault(int(row.end_frame), []).append(f"segment {row.segment} (hand-{row.object}) ends")
        distances = seg.distances
        for frame in video.frames():
            i = frame.index
            rec.set_time("frame", sequence=i)
            rec.set_time("time", duration=(int(stamps[i]) - int(stamps[0])) / 1e9)
            if frame.T_world_camera is not None:
                pose = matrix_to_pose(frame.T_world_camera)
                rec.log("world/camera", rr.Transform3D(translation=pose[:3], quaternion=rr.Quaternion(xyzw=pose[3:])))
            rec.log("world/camera/image", rr.Image(frame.color))
            rec.log("world/camera/depth", rr.DepthImage(frame.depth_m, meter=1.0))
            if seg.masks:
                rec.log("world/camera/masks", rr.SegmentationImage(seg.masks[i]))
            for label, track in tracks.items():
                pose = matrix_to_pose(track[i])
                rec.log(f"world/objects/{label}", rr.Transform3D(translation=pose[:3],
                                                                  quaternion=rr.Quaternion(xyzw=pose[3:])))
            if i in hand:
                rec.log("world/hand", rr.Points3D([hand[i]], radii=0.01))
            for row in starts.get(i, []):
                T_master = _row_matrix(row, "master")
                path = [(T_master @ pose_to_matrix(np.asarray(k, float)))[:3, 3] for k in row["keypoints"]]
                rec.log(f"world/trajectories/{int(row['subtask'])}", rr.LineStrips3D([path]))
            if not distances.empty:
                for r in distances[distances["frame"] == i].itertuples():
                    if np.isfinite(r.distance_m):
                        rec.log(f"distances/{r.object}", rr.Scalars(float(r.distance_m)))
            for text in events.get(i, []):
                rec.log("segments", rr.TextLog(text))
        rec.flush()
        rec.disconnect()
        os.replace(temp_name, out_path)
    except BaseException:
        Path(temp_name).unlink(missing_ok=True)
        raise
    return out_path
