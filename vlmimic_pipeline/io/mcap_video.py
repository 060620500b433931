"""Demonstration videos as MCAP (DESIGN §4.1): protobuf messages with foxglove schemas.

The writer produces chunked, zstd-compressed, CRC-protected files atomically; the reader validates a
file on opening (CRC-checked pass over every message) and decodes frames lazily, aligned by index:
the n-th colour message (in log-time order) is frame n, and the other per-frame topics are matched
to it by equal log_time.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from google.protobuf.timestamp_pb2 import Timestamp
from mcap.reader import make_reader
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from mcap_protobuf.schema import build_file_descriptor_set

from vlmimic_pipeline.geometry import matrix_to_pose, pose_to_matrix
from vlmimic_pipeline.io.artifacts import atomic_stream, fsync_dir

TOPIC_COLOR = "/camera/color"
TOPIC_DEPTH = "/camera/depth"
TOPIC_CALIBRATION = "/camera/calibration"
TOPIC_TF = "/tf"
TOPIC_HAND_POSE = "/hand/pose"
TOPIC_HAND_APERTURE = "/hand/aperture"
TOPIC_INSTANCES = "/camera/instances"
REQUIRED_TOPICS = (TOPIC_COLOR, TOPIC_DEPTH, TOPIC_CALIBRATION)

CAMERA_FRAME = "camera"
WORLD_FRAME = "world"
METADATA_DEMO = "demo"
METADATA_INSTANCE_LABELS = "instance_labels"
METADATA_GROUND_TRUTH = "ground_truth"

_APERTURE_SCHEMA = json.dumps(
    {
        "title": "HandAperture",
        "type": "object",
        "properties": {"width_m": {"type": "number"}},
        "required": ["width_m"],
    }
).encode()
_MM_PER_M = 1000.0
MCAP_MAGIC = b"\x89MCAP0\r\n"


class VideoFormatError(ValueError):
    """A demonstration video that cannot be read or breaks the §4.1 contract."""

    def __init__(self, path, reason: str):
        self.path = str(path)
        self.reason = reason
        super().__init__(f"{self.path}: {reason}")


@dataclass(frozen=True)
class VideoInfo:
    path: str
    frames: int
    fps: float
    width: int
    height: int
    channels: tuple[str, ...]
    sha256: str
    source: str
    has_hand_pose: bool
    has_instances: bool


@dataclass
class VideoFrame:
    index: int
    stamp_ns: int
    color: np.ndarray  # (H, W, 3) uint8 RGB
    depth_m: np.ndarray  # (H, W) float32 metres, 0 = invalid
    K: np.ndarray  # (3, 3)
    T_world_camera: np.ndarray | None
    hand_pose: np.ndarray | None
    hand_aperture_m: float | None
    instances: np.ndarray | None


# ----------------------------------------------------------------------------------------------
# writing


def _timestamp(stamp_ns: int) -> Timestamp:
    stamp = Timestamp()
    stamp.FromNanoseconds(int(stamp_ns))
    return stamp


def depth_to_millimetres(depth_m: np.ndarray) -> np.ndarray:
    """Metres -> uint16 millimetres; non-finite or non-positive depth becomes 0 (invalid)."""
    depth = np.asarray(depth_m, dtype=np.float64)
    valid = np.isfinite(depth) & (depth > 0)
    millimetres = np.where(valid, np.round(depth * _MM_PER_M), 0.0)
    return np.clip(millimetres, 0, 65535).astype(np.uint16)


class DemoVideoWriter:
    """Writes one demonstration MCAP; the file appears at `path` only when `close()` succeeds."""

    def __init__(
        self,
        path,
        *,
        width: int,
        height: int,
        K,
        fps: float,
        source: str = "sim",
        color_format: str = "jpeg",
        jpeg_quality: int = 90,
    ):
        if color_format not in ("jpeg", "png"):
            raise ValueError(f"color_format must be 'jpeg' or 'png', not {color_format!r}")
        self.path = Path(path)
        self.width, self.height = int(width), int(height)
        self.K = np.asarray(K, dtype=np.float64).reshape(3, 3)
        self.fps = float(fps)
        self.source = source
        self.color_format = color_format
        self.jpeg_quality = int(jpeg_quality)
        self._instance_labels: dict[int, str] | None = None
        self._ground_truth: dict | None = None
        self._last_stamp: int | None = None
        self._frames = 0
        self._closed = False

        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, temp_name = tempfile.mkstemp(dir=self.path.parent, prefix=f".{self.path.name}.", suffix=".tmp")
        self._temp_path = Path(temp_name)
        self._stream = os.fdopen(fd, "wb")
        self._writer = McapWriter(self._stream, compression=CompressionType.ZSTD, enable_crcs=True)
        self._writer.start(profile="", library="vlmimic-pipeline")
        self._channels: dict[str, int] = {}

    # -- channels
    def _protobuf_channel(self, topic: str, message_class: Any) -> int:
        if topic not in self._channels:
            schema_id = self._writer.register_schema(
                name=message_class.DESCRIPTOR.full_name,
                encoding="protobuf",
                data=build_file_descriptor_set(message_class).SerializeToString(),
            )
            self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding="protobuf", schema_id=schema_id
            )
        return self._channels[topic]

    def _json_channel(self, topic: str) -> int:
        if topic not in self._channels:
            schema_id = self._writer.register_schema(
                name="vlmimic.HandAperture", encoding="jsonschema", data=_APERTURE_SCHEMA
            )
            self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding="json", schema_id=schema_id
            )
        return self._channels[topic]

    def _write(self, topic: str, message: Any, stamp_ns: int) -> None:
        channel = self._protobuf_channel(topic, type(message))
        self._writer.add_message(channel, log_time=stamp_ns, data=message.SerializeToString(), publish_time=stamp_ns)

    # -- frames
    def _check_image(self, name: str, image: np.ndarray, channels: int | None) -> None:
        expected = (self.height, self.width) if channels is None else (self.height, self.width, channels)
        if image.shape != expected:
            raise ValueError(f"{name} has shape {image.shape}, expected {expected}")

    def add_frame(
        self,
        stamp_ns: int,
        color,
        depth_m,
        T_world_camera,
        *,
        hand_pose=None,
        hand_aperture_m=None,
        instances=None,
    ) -> None:
        """Append one frame; every message of the frame is stamped `stamp_ns` (log and publish)."""
        if self._closed:
            raise ValueError("writer is closed")
        stamp_ns = int(stamp_ns)
        if stamp_ns < 0:
            raise ValueError(f"stamp_ns must be non-negative, got {stamp_ns}")
        if self._last_stamp is not None and stamp_ns <= self._last_stamp:
            raise ValueError(f"stamps must increase: {stamp_ns} after {self._last_stamp}")
        color = np.asarray(color)
        if color.dtype != np.uint8:
            raise ValueError(f"color must be uint8 RGB, got {color.dtype}")
        self._check_image("color", color, 3)
        depth_m = np.asarray(depth_m)
        self._check_image("depth_m", depth_m, None)
        stamp = _timestamp(stamp_ns)

        if self._frames == 0:
            self._write_calibration(stamp_ns)

        bgr = np.ascontiguousarray(color[:, :, ::-1])
        if self.color_format == "jpeg":
            ok, encoded = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        else:
            ok, encoded = cv2.imencode(".png", bgr)
        if not ok:
            raise ValueError(f"could not encode colour frame as {self.color_format}")
        self._write(
            TOPIC_COLOR,
            CompressedImage(timestamp=stamp, frame_id=CAMERA_FRAME, data=encoded.tobytes(), format=self.color_format),
            stamp_ns,
        )
        self._write(TOPIC_DEPTH, self._raw_image_16(stamp, depth_to_millimetres(depth_m)), stamp_ns)

        if T_world_camera is not None:
            pose = matrix_to_pose(np.asarray(T_world_camera, dtype=np.float64).reshape(4, 4))
            transform = FrameTransform(timestamp=stamp, parent_frame_id=WORLD_FRAME, child_frame_id=CAMERA_FRAME)
            transform.translation.x, transform.translation.y, transform.translation.z = (float(v) for v in pose[:3])
            rotation = transform.rotation
            rotation.x, rotation.y, rotation.z, rotation.w = (float(v) for v in pose[3:])
            self._write(TOPIC_TF, FrameTransforms(transforms=[transform]), stamp_ns)

        if hand_pose is not None:
            hand = np.asarray(hand_pose, dtype=np.float64).reshape(7)
            message = PoseInFrame(timestamp=stamp, frame_id=WORLD_FRAME)
            position, orientation = message.pose.position, message.pose.orientation
            position.x, position.y, position.z = (float(v) for v in hand[:3])
            orientation.x, orientation.y, orientation.z, orientation.w = (float(v) for v in hand[3:])
            self._write(TOPIC_HAND_POSE, message, stamp_ns)

        if hand_aperture_m is not None:
            data = json.dumps({"width_m": float(hand_aperture_m)}).encode()
            channel = self._json_channel(TOPIC_HAND_APERTURE)
            self._writer.add_message(channel, log_time=stamp_ns, data=data, publish_time=stamp_ns)

        if instances is not None:
            ids = np.asarray(instances)
            self._check_image("instances", ids, None)
            if ids.min(initial=0) < 0 or ids.max(initial=0) > 65535:
                raise ValueError("instance ids must fit in uint16")
            self._write(TOPIC_INSTANCES, self._raw_image_16(stamp, ids.astype(np.uint16)), stamp_ns)

        self._last_stamp = stamp_ns
        self._frames += 1

    def _raw_image_16(self, stamp: Timestamp, image: np.ndarray) -> RawImage:
        image = np.ascontiguousarray(image, dtype="<u2")
        return RawImage(
            timestamp=stamp,
            frame_id=CAMERA_FRAME,
            width=self.width,
            height=self.height,
            encoding="16UC1",
            step=self.width * 2,
            data=image.tobytes(),
        )

    def _write_calibration(self, stamp_ns: int) -> None:
        K = self.K
        P = np.zeros((3, 4))
        P[:, :3] = K
        message = CameraCalibration(
            timestamp=_timestamp(stamp_ns),
            frame_id=CAMERA_FRAME,
            width=self.width,
            height=self.height,
            distortion_model="plumb_bob",
            D=[0.0] * 5,
            K=K.reshape(-1).tolist(),
            R=np.eye(3).reshape(-1).tolist(),
            P=P.reshape(-1).tolist(),
        )
        self._write(TOPIC_CALIBRATION, message, stamp_ns)

    def set_instance_labels(self, labels: dict[int, str]) -> None:
        self._instance_labels = {int(k): str(v) for k, v in labels.items()}

    def set_ground_truth(self, document: dict) -> None:
        json.dumps(document)  # fail now, not at close, on a document that is not JSON
        self._ground_truth = document

    def close(self) -> None:
        """Finish the file, fsync it and move it into place."""
        if self._closed:
            return
        self._closed = True
        try:
            if self._frames == 0:
                raise ValueError(f"{self.path}: no frames were added")
            self._writer.add_metadata(
                METADATA_DEMO,
                {
                    "source": self.source,
                    "fps": repr(self.fps),
                    "units": "m",
                    "width": str(self.width),
                    "height": str(self.height),
                },
            )
            if self._instance_labels is not None:
                labels = {str(k): v for k, v in sorted(self._instance_labels.items())}
                self._writer.add_metadata(METADATA_INSTANCE_LABELS, labels)
            if self._ground_truth is not None:
                self._writer.add_metadata(METADATA_GROUND_TRUTH, {"json": json.dumps(self._ground_truth)})
            self._writer.finish()
            self._stream.flush()
            os.fsync(self._stream.fileno())
            self._stream.close()
            os.replace(self._temp_path, self.path)
            fsync_dir(self.path.parent)
        except BaseException:
            self._discard()
            raise

    def abort(self) -> None:
        """Drop the temporary file; an existing file at `path` is left as it was."""
        self._closed = True
        self._discard()

    def _discard(self) -> None:
        try:
            self._stream.close()
        except Exception:
            pass
        self._temp_path.unlink(missing_ok=True)

    def __enter__(self) -> "DemoVideoWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            self.abort()
        else:
            self.close()


# ----------------------------------------------------------------------------------------------
# reading


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as stream:
        for block in iter(lambda: stream.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _open_reader(stream):
    return make_reader(stream, validate_crcs=True)


def _decode_raw_image(message: RawImage, what: str) -> np.ndarray:
    """RawImage 16UC1 / mono16 / 32FC1 -> (H, W) array; raises ValueError on inconsistent sizes."""
    dtypes = {"16UC1": "u2", "mono16": "u2", "32FC1": "f4"}
    if message.encoding not in dtypes:
        raise ValueError(f"{what} has unsupported encoding {message.encoding!r}")
    dtype = np.dtype(dtypes[message.encoding]).newbyteorder("<")  # RawImage carries no endianness
    width, height = message.width, message.height
    step = message.step or width * dtype.itemsize
    if step % dtype.itemsize or step < width * dtype.itemsize or len(message.data) < step * height:
        raise ValueError(f"{what} holds {len(message.data)} bytes, inconsistent with {width}x{height} step {step}")
    rows = np.frombuffer(message.data, dtype=dtype, count=step * height // dtype.itemsize)
    image = rows.reshape(height, step // dtype.itemsize)[:, :width]
    return image


def _depth_metres(message: RawImage) -> np.ndarray:
    image = _decode_raw_image(message, "depth image")
    if image.dtype.kind == "u":
        return image.astype(np.float32) / np.float32(_MM_PER_M)
    depth = image.astype(np.float32)
    return np.where(np.isfinite(depth) & (depth > 0), depth, 0).astype(np.float32)


def _decode_color(schema_name: str, data: bytes) -> np.ndarray:
    if schema_name == "foxglove.RawImage":
        message = RawImage.FromString(data)
        channels = {"rgb8": 3, "bgr8": 3}
        if message.encoding not in channels:
            raise ValueError(f"colour RawImage has unsupported encoding {message.encoding!r}")
        step = message.step or message.width * 3
        if len(message.data) < step * message.height:
            raise ValueError("colour RawImage holds too few bytes")
        rows = np.frombuffer(message.data, dtype=np.uint8, count=step * message.height)
        image = rows.reshape(message.height, step)[:, : message.width * 3].reshape(message.height, message.width, 3)
        return image[:, :, ::-1].copy() if message.encoding == "bgr8" else image.copy()
    message = CompressedImage.FromString(data)
    bgr = cv2.imdecode(np.frombuffer(message.data, dtype=np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError(f"colour image ({message.format or 'unknown format'}) does not decode")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def _camera_in_world(message: FrameTransforms) -> np.ndarray | None:
    for transform in message.transforms:
        if transform.parent_frame_id == WORLD_FRAME and transform.child_frame_id == CAMERA_FRAME:
            t, r = transform.translation, transform.rotation
            return pose_to_matrix([t.x, t.y, t.z, r.x, r.y, r.z, r.w])
    return None


def _latest_at_or_before(stamps: list[int], values: list, stamp: int):
    """Value of the newest entry stamped <= stamp (static transforms/calibration), else the first."""
    if not stamps:
        return None
    position = int(np.searchsorted(stamps, stamp, side="right")) - 1
    return values[max(position, 0)]


class DemoVideo:
    """Reader of a demonstration MCAP; opening it validates the whole file."""

    def __init__(self, path):
        self.path = Path(path)
        try:
            self._index()
        except VideoFormatError:
            raise
        except Exception as error:  # any reader, decoder or CRC failure names the file
            raise VideoFormatError(self.path, f"not a readable demonstration MCAP ({type(error).__name__}: {error})") from error

    def _fail(self, reason: str):
        raise VideoFormatError(self.path, reason)

    def _index(self) -> None:
        if not self.path.is_file():
            self._fail("no such file")
        size = self.path.stat().st_size
        if size == 0:
            self._fail("empty file")
        with open(self.path, "rb") as stream:
            head = stream.read(len(MCAP_MAGIC))
            stream.seek(max(size - len(MCAP_MAGIC), 0))
            tail = stream.read(len(MCAP_MAGIC))
        if head != MCAP_MAGIC:
            self._fail("not an MCAP file (bad magic at start)")
        if tail != MCAP_MAGIC or size < 2 * len(MCAP_MAGIC):
            self._fail(f"truncated MCAP file: no footer magic at the end ({size} bytes); was the writer killed?")
        color_stamps: list[int] = []
        color_schemas: dict[int, str] = {}
        depth_stamps: set[int] = set()
        instance_stamps: set[int] = set()
        calibrations: list[tuple[int, CameraCalibration]] = []
        transforms: list[tuple[int, np.ndarray]] = []
        hand_poses: dict[int, np.ndarray] = {}
        apertures: dict[int, float] = {}
        depth_shapes: set[tuple[int, int]] = set()
        first_color: tuple[str, bytes] | None = None
        first_color_stamp: int | None = None
        topics: set[str] = set()

        with open(self.path, "rb") as stream:
            reader = _open_reader(stream)
            metadata = {record.name: dict(record.metadata) for record in reader.iter_metadata()}
            # File order keeps the pass cheap; it decompresses and CRC-checks every chunk.
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                topic, stamp = channel.topic, message.log_time
                topics.add(topic)
                schema_name = schema.name if schema is not None else ""
                if topic == TOPIC_COLOR:
                    color_stamps.append(stamp)
                    color_schemas[stamp] = schema_name
                    if first_color_stamp is None or stamp < first_color_stamp:
                        first_color, first_color_stamp = (schema_name, message.data), stamp
                elif topic in (TOPIC_DEPTH, TOPIC_INSTANCES):
                    raw = RawImage.FromString(message.data)
                    image = _decode_raw_image(raw, "depth image" if topic == TOPIC_DEPTH else "instance image")
                    if topic == TOPIC_DEPTH:
                        depth_stamps.add(stamp)
                        depth_shapes.add(image.shape)
                    else:
                        if image.dtype != np.uint16:
                            self._fail(f"{TOPIC_INSTANCES} must be 16UC1, got {raw.encoding}")
                        instance_stamps.add(stamp)
                        depth_shapes.add(image.shape)
                elif topic == TOPIC_CALIBRATION:
                    calibrations.append((stamp, CameraCalibration.FromString(message.data)))
                elif topic == TOPIC_TF:
                    matrix = _camera_in_world(FrameTransforms.FromString(message.data))
                    if matrix is not None:
                        transforms.append((stamp, matrix))
                elif topic == TOPIC_HAND_POSE:
                    pose = PoseInFrame.FromString(message.data).pose
                    p, q = pose.position, pose.orientation
                    hand_poses[stamp] = np.array([p.x, p.y, p.z, q.x, q.y, q.z, q.w])
                elif topic == TOPIC_HAND_APERTURE:
                    apertures[stamp] = float(json.loads(message.data)["width_m"])

        missing = [topic for topic in REQUIRED_TOPICS if topic not in topics]
        if missing:
            self._fail(f"missing required topic(s) {', '.join(missing)}")
        stamps = np.sort(np.array(color_stamps, dtype=np.int64))
        if len(stamps) > 1 and np.any(np.diff(stamps) <= 0):
            self._fail(f"{TOPIC_COLOR} stamps are not strictly increasing (duplicate log times)")
        unmatched = [int(s) for s in stamps if int(s) not in depth_stamps]
        if unmatched:
            self._fail(f"{len(unmatched)} colour frame(s) have no {TOPIC_DEPTH} with the same log_time "
                       f"(first at {unmatched[0]} ns)")

        calibrations.sort(key=lambda item: item[0])
        calibration = calibrations[0][1]
        if len(calibration.K) != 9:
            self._fail(f"{TOPIC_CALIBRATION} K has {len(calibration.K)} values, expected 9")
        width, height = int(calibration.width), int(calibration.height)
        demo = metadata.get(METADATA_DEMO, {})
        if "width" in demo and "height" in demo and (int(demo["width"]), int(demo["height"])) != (width, height):
            self._fail(f"metadata demo size {demo['width']}x{demo['height']} != calibration {width}x{height}")
        wrong = [shape for shape in depth_shapes if shape != (height, width)]
        if wrong:
            self._fail(f"depth/instance image size {wrong[0][1]}x{wrong[0][0]} != calibration {width}x{height}")
        first_image = _decode_color(*first_color)
        if first_image.shape[:2] != (height, width):
            self._fail(f"colour image size {first_image.shape[1]}x{first_image.shape[0]} != calibration {width}x{height}")

        self._stamps = stamps
        self._color_schemas = color_schemas
        self._instance_stamps = instance_stamps
        self._calibration_stamps = [s for s, _ in calibrations]
        self._calibration_K = [np.array(c.K, dtype=np.float64).reshape(3, 3) for _, c in calibrations]
        transforms.sort(key=lambda item: item[0])
        self._tf_stamps = [s for s, _ in transforms]
        self._tf_values = [m for _, m in transforms]
        self._hand_poses = hand_poses
        self._apertures = apertures
        self._metadata = {name: values for name, values in metadata.items() if name != METADATA_GROUND_TRUTH}
        self.K = self._calibration_K[0]
        labels = metadata.get(METADATA_INSTANCE_LABELS, {})
        try:
            self.instance_labels = {int(key): value for key, value in labels.items()}
        except ValueError:
            self._fail(f"metadata {METADATA_INSTANCE_LABELS} has a non-integer id")

        fps = _parse_float(demo.get("fps"))
        if fps is None:
            fps = float(1e9 / np.median(np.diff(stamps))) if len(stamps) > 1 else 0.0
        self.info = VideoInfo(
            path=str(self.path),
            frames=len(stamps),
            fps=fps,
            width=width,
            height=height,
            channels=tuple(sorted(topics)),
            sha256=_sha256(self.path),
            source=demo.get("source", "unknown"),
            has_hand_pose=bool(hand_poses),
            has_instances=bool(instance_stamps),
        )

    def __len__(self) -> int:
        return len(self._stamps)

    def __repr__(self) -> str:
        return f"DemoVideo({str(self.path)!r}, frames={len(self)})"

    def stamps_ns(self) -> np.ndarray:
        return self._stamps.copy()

    def metadata(self) -> dict[str, dict[str, str]]:
        """Every metadata record except ground_truth."""
        return {name: dict(values) for name, values in self._metadata.items()}

    def frame(self, index: int) -> VideoFrame:
        index = int(index)
        if not 0 <= index < len(self):
            raise IndexError(f"frame {index} out of range for {len(self)} frames")
        return next(self.frames([index]))

    def frames(self, indices: Iterable[int] | None = None) -> Iterator[VideoFrame]:
        """Decoded frames in index order (all frames, or the given indices); bad indices raise now."""
        if indices is None:
            wanted = list(range(len(self)))
        else:
            wanted = sorted({int(i) for i in indices})
            bad = [i for i in wanted if not 0 <= i < len(self)]
            if bad:
                raise IndexError(f"frame {bad[0]} out of range for {len(self)} frames")
        return self._iter_frames(wanted)

    def _iter_frames(self, wanted: list[int]) -> Iterator[VideoFrame]:
        if not wanted:
            return
        index_of = {int(self._stamps[i]): i for i in wanted}
        topics = [TOPIC_COLOR, TOPIC_DEPTH] + ([TOPIC_INSTANCES] if self._instance_stamps else [])
        try:
            with open(self.path, "rb") as stream:
                reader = _open_reader(stream)
                pending: dict[str, bytes] = {}
                pending_stamp: int | None = None
                for schema, channel, message in reader.iter_messages(
                    topics=topics,
                    starting_at=int(self._stamps[wanted[0]]),
                    ending_at=int(self._stamps[wanted[-1]]),
                ):
                    stamp = message.log_time
                    if stamp not in index_of:
                        continue
                    if pending_stamp is not None and stamp != pending_stamp:
                        yield self._build_frame(index_of[pending_stamp], pending_stamp, pending)
                        pending = {}
                    pending_stamp = stamp
                    pending[channel.topic] = message.data
                if pending_stamp is not None:
                    yield self._build_frame(index_of[pending_stamp], pending_stamp, pending)
        except VideoFormatError:
            raise
        except Exception as error:
            raise VideoFormatError(self.path, f"reading frames failed ({type(error).__name__}: {error})") from error

    def _build_frame(self, index: int, stamp: int, messages: dict[str, bytes]) -> VideoFrame:
        if TOPIC_COLOR not in messages or TOPIC_DEPTH not in messages:
            raise VideoFormatError(self.path, f"frame {index} lost its colour or depth message")
        instances = None
        if TOPIC_INSTANCES in messages:
            instances = _decode_raw_image(RawImage.FromString(messages[TOPIC_INSTANCES]), "instance image").astype(np.uint16)
        tf = _latest_at_or_before(self._tf_stamps, self._tf_values, stamp)
        aperture = self._apertures.get(stamp)
        hand = self._hand_poses.get(stamp)
        return VideoFrame(
            index=index,
            stamp_ns=stamp,
            color=_decode_color(self._color_schemas[stamp], messages[TOPIC_COLOR]),
            depth_m=_depth_metres(RawImage.FromString(messages[TOPIC_DEPTH])),
            K=_latest_at_or_before(self._calibration_stamps, self._calibration_K, stamp).copy(),
            T_world_camera=None if tf is None else tf.copy(),
            hand_pose=None if hand is None else hand.copy(),
            hand_aperture_m=aperture,
            instances=instances,
        )


def _parse_float(text: str | None) -> float | None:
    try:
        return float(text) if text is not None else None
    except ValueError:
        return None


# ----------------------------------------------------------------------------------------------
# ground truth


def read_ground_truth(path) -> dict | None:
    """The `ground_truth` document, or None. Only evaluation/ and tests may call this."""
    path = Path(path)
    try:
        with open(path, "rb") as stream:
            for record in _open_reader(stream).iter_metadata():
                if record.name == METADATA_GROUND_TRUTH:
                    return json.loads(record.metadata["json"])
    except Exception as error:
        raise VideoFormatError(path, f"cannot read ground truth ({type(error).__name__}: {error})") from error
    return None


def copy_without_ground_truth(src, dst) -> None:
    """Copy every schema, channel, message, attachment and metadata record except `ground_truth`."""
    src, dst = Path(src), Path(dst)
    with atomic_stream(dst) as out, open(src, "rb") as stream:
        try:
            reader = _open_reader(stream)
            writer = McapWriter(out, compression=CompressionType.ZSTD, enable_crcs=True)
            header = reader.get_header()
            writer.start(profile=header.profile, library=header.library)
            schema_ids: dict[int, int] = {}
            channel_ids: dict[int, int] = {}
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                if channel.id not in channel_ids:
                    schema_id = 0
                    if schema is not None:
                        if schema.id not in schema_ids:
                            schema_ids[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
                        schema_id = schema_ids[schema.id]
                    channel_ids[channel.id] = writer.register_channel(
                        channel.topic, channel.message_encoding, schema_id, dict(channel.metadata)
                    )
                writer.add_message(channel_ids[channel.id], message.log_time, message.data,
                                   message.publish_time, message.sequence)
            for record in reader.iter_metadata():
                if record.name != METADATA_GROUND_TRUTH:
                    writer.add_metadata(record.name, dict(record.metadata))
            for attachment in reader.iter_attachments():
                writer.add_attachment(attachment.create_time, attachment.log_time, attachment.name,
                                      attachment.media_type, attachment.data)
            writer.finish()
        except Exception as error:
            raise VideoFormatError(src, f"cannot copy ({type(error).__name__}: {error})") from error
