"""Demonstration videos as MCAP (DESIGN §4.1): protobuf messages with foxglove schemas.

The writer produces chunked, zstd-compressed, CRC-protected files atomically; the reader validates a
file on opening (McapScan: one bounded, CRC-enforcing pass over every record, then the §4.1 checks
on topics, encodings, sizes and timestamps) and decodes frames lazily, aligned by index:
the n-th colour message (in log-time order) is frame n, and the other per-frame topics are matched
to it by equal log_time.
"""

from __future__ import annotations

import bisect
import hashlib
import io
import json
import math
import os
import struct
import tempfile
import zlib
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
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Message,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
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
_FOOTER_BYTES = 1 + 8 + 20          # opcode, length, summary_start, summary_offset_start, summary_crc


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
        # Data CRCs too (off by default): they cover the metadata records, which no chunk CRC does.
        self._writer = McapWriter(self._stream, compression=CompressionType.ZSTD, enable_crcs=True,
                                  enable_data_crcs=True)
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
# validated scan
#
# The mcap package's SeekingReader checks chunk CRCs only for files with chunk indexes; without them
# it falls back to a reader that checks nothing, it never checks the summary or attachment CRCs, and
# a corrupt length makes it try to allocate that many bytes. So opening a video makes one
# sequential pass of its own: every record length is bounded by the bytes left and by
# MAX_RECORD_BYTES, every CRC the format defines is present (REQUIRE_CRCS) and right, and every
# reference (message -> channel -> schema, chunk index -> chunk) resolves.

MAX_RECORD_BYTES = 1 << 28          # 256 MiB: far above a chunk or a 4K depth frame, far below RAM
MAX_IMAGE_PIXELS = 1 << 26          # 8192 x 8192: a larger claimed size is corruption, not a camera
REQUIRE_CRCS = True                 # our writer always writes them; a zeroed CRC hides corruption
_KNOWN_OPCODES = frozenset(int(op) for op in Opcode)
_DATA_OPCODES = frozenset({Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE, Opcode.CHUNK, Opcode.MESSAGE_INDEX,
                           Opcode.ATTACHMENT, Opcode.METADATA})
_SUMMARY_OPCODES = frozenset({Opcode.SCHEMA, Opcode.CHANNEL, Opcode.CHUNK_INDEX, Opcode.ATTACHMENT_INDEX,
                              Opcode.METADATA_INDEX, Opcode.STATISTICS, Opcode.SUMMARY_OFFSET})
_CHUNK_OPCODES = frozenset({Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE})
_RECORD_TYPES = {Opcode.HEADER: Header, Opcode.SCHEMA: Schema, Opcode.CHANNEL: Channel, Opcode.CHUNK: Chunk,
                 Opcode.MESSAGE_INDEX: MessageIndex, Opcode.ATTACHMENT: Attachment, Opcode.METADATA: Metadata,
                 Opcode.DATA_END: DataEnd, Opcode.CHUNK_INDEX: ChunkIndex, Opcode.ATTACHMENT_INDEX: AttachmentIndex,
                 Opcode.METADATA_INDEX: MetadataIndex, Opcode.STATISTICS: Statistics,
                 Opcode.SUMMARY_OFFSET: SummaryOffset, Opcode.FOOTER: Footer}


class _Malformed(Exception):
    """A record that does not parse; turned into a VideoFormatError with its offset."""


class _StrictStream(ReadDataStream):
    """A record body reader that refuses short reads (the base class returns them silently)."""

    def read(self, length: int) -> bytes:
        data = super().read(length)
        if len(data) != length:
            raise _Malformed(f"a field claims {length} bytes but only {len(data)} remain in the record")
        return data


def _parse(opcode: int, body: bytes):
    """Parse one record body; returns (record, bytes consumed)."""
    stream = _StrictStream(io.BytesIO(body))
    try:
        if opcode == Opcode.MESSAGE:
            record = Message.read(stream, len(body))
        else:
            record = _RECORD_TYPES[opcode].read(stream)
    except (_Malformed, EndOfFile, struct.error, UnicodeDecodeError, ValueError) as error:
        detail = "a field runs past the record's end" if isinstance(error, EndOfFile) else str(error)
        raise _Malformed(f"{Opcode(opcode).name.lower()} record is corrupt ({detail or type(error).__name__})") \
            from None
    return record, stream.count


@dataclass(frozen=True)
class ChunkSpan:
    """Where a validated chunk's body lies in the file, and the log times it covers."""

    body_offset: int
    body_length: int
    message_start_time: int
    message_end_time: int


_MESSAGE_HEAD = struct.Struct("<HIQQ")     # channel_id, sequence, log_time, publish_time
_RECORD_HEAD = struct.Struct("<BQ")        # opcode, length


@dataclass(frozen=True)
class ScannedMessage:
    schema: Schema | None
    channel: Channel
    message: Message


class McapScan:
    """One sequential pass over an MCAP file that enforces its structure and CRCs.

    Iterating yields ScannedMessage and Metadata records in file order; afterwards ``sha256`` holds
    the digest of the whole file and ``chunk_indexed`` says whether the summary indexes the chunks.
    Every problem raises VideoFormatError naming the file, the byte offset and what is wrong.
    """

    def __init__(self, path, *, require_crcs: bool = REQUIRE_CRCS, max_record_bytes: int = MAX_RECORD_BYTES):
        self.path = Path(path)
        self.require_crcs = require_crcs
        self.max_record_bytes = int(max_record_bytes)
        self.sha256: str | None = None
        self.chunk_indexed = False
        self.messages = 0
        self.chunks: list[ChunkSpan] = []          # every chunk, in file order
        self.unchunked_messages = False            # some messages lie outside chunks
        self.channels: dict[int, Channel] = {}

    def _fail(self, reason: str):
        raise VideoFormatError(self.path, reason)

    def _footer(self, stream, size: int) -> Footer:
        stream.seek(size - len(MCAP_MAGIC) - _FOOTER_BYTES)
        raw = stream.read(_FOOTER_BYTES)
        opcode, length = struct.unpack("<BQ", raw[:9])
        if opcode != Opcode.FOOTER or length != _FOOTER_BYTES - 9:
            self._fail(f"no footer record before the closing magic (found opcode 0x{opcode:02x}, length {length}); "
                       "the file is truncated or its end is corrupt")
        footer, _ = _parse(Opcode.FOOTER, raw[9:])
        data_end = size - len(MCAP_MAGIC) - _FOOTER_BYTES
        if footer.summary_start and not len(MCAP_MAGIC) < footer.summary_start <= data_end:
            self._fail(f"footer summary_start {footer.summary_start} lies outside the file ({size} bytes)")
        if footer.summary_offset_start and not footer.summary_start <= footer.summary_offset_start <= data_end:
            self._fail(f"footer summary_offset_start {footer.summary_offset_start} lies outside the summary")
        if footer.summary_start and footer.summary_crc == 0 and self.require_crcs:
            self._fail("the footer carries no summary CRC (0); refusing a summary that cannot be checked")
        if footer.summary_start and footer.summary_crc:
            # checked before anything is parsed, so a corrupt summary is named as such
            if data_end - footer.summary_start > self.max_record_bytes:
                self._fail(f"summary of {data_end - footer.summary_start} bytes is over the "
                           f"{self.max_record_bytes}-byte limit")
            stream.seek(footer.summary_start)
            crc = zlib.crc32(stream.read(data_end - footer.summary_start + _FOOTER_BYTES - 4))
            if crc != footer.summary_crc:
                self._fail(f"summary CRC mismatch (stored {footer.summary_crc:#010x}, computed {crc:#010x}): "
                           "the summary or footer is corrupt")
        return footer

    def __iter__(self) -> Iterator[ScannedMessage | Metadata]:
        path = self.path
        if not path.is_file():
            self._fail("no such file")
        size = path.stat().st_size
        if size == 0:
            self._fail("empty file")
        digest = hashlib.sha256()
        with open(path, "rb") as stream:
            head = stream.read(len(MCAP_MAGIC))
            if head != MCAP_MAGIC:
                self._fail("not an MCAP file (bad magic at start)")
            stream.seek(max(size - len(MCAP_MAGIC), 0))
            if stream.read(len(MCAP_MAGIC)) != MCAP_MAGIC or size < 2 * len(MCAP_MAGIC) + _FOOTER_BYTES:
                self._fail(f"truncated MCAP file: no footer magic at the end ({size} bytes); was the writer killed?")
            footer = self._footer(stream, size)
            stream.seek(0)
            digest.update(stream.read(len(MCAP_MAGIC)))
            yield from self._records(stream, size, footer, digest)
            digest.update(stream.read())       # the footer's closing magic
        self.sha256 = digest.hexdigest()

    def _records(self, stream, size: int, footer: Footer, digest) -> Iterator[ScannedMessage | Metadata]:
        footer_at = size - len(MCAP_MAGIC) - _FOOTER_BYTES
        offset = len(MCAP_MAGIC)
        data_crc = zlib.crc32(MCAP_MAGIC)
        section = "header"                       # header -> data -> summary -> footer
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        chunk_offsets: set[int] = set()
        self.channels = channels
        statistics: Statistics | None = None
        unchunked = ""                           # messages only the data-section CRC protects
        while True:
            if section in ("data", "summary") and offset == footer_at:
                if section == "data":
                    self._fail(f"the data section ends without a DataEnd record (byte {offset})")
                break
            if footer.summary_start and offset == footer.summary_start and section != "summary":
                self._fail(f"footer summary_start {offset} points into the data section")
            if offset + 9 > footer_at:
                self._fail(f"record at byte {offset} runs into the footer")
            header = stream.read(9)
            opcode, length = struct.unpack("<BQ", header)
            where = f"byte {offset}"
            if opcode not in _KNOWN_OPCODES and opcode < 0x80:
                self._fail(f"unknown record opcode 0x{opcode:02x} at {where} (corrupt or not MCAP)")
            if length > footer_at - offset - 9:
                self._fail(f"record at {where} claims {length} bytes but only {footer_at - offset - 9} remain "
                           "before the footer (truncated or corrupt length)")
            if length > self.max_record_bytes:
                self._fail(f"record at {where} claims {length} bytes, over the {self.max_record_bytes}-byte limit")
            body = stream.read(length)
            if len(body) != length:
                self._fail(f"truncated MCAP file: record at {where} is cut short")
            digest.update(header)
            digest.update(body)
            if section != "summary" and opcode != Opcode.DATA_END:
                data_crc = zlib.crc32(body, zlib.crc32(header, data_crc))
            start, offset = offset, offset + 9 + length
            if opcode >= 0x80:
                continue                          # a private record: skipped, as the format says
            if opcode == Opcode.MESSAGE_INDEX and section == "data":
                # nothing reads them (frames come from the chunks): check the layout, skip the
                # per-entry parse (a fifth of the scan's time)
                if length < 6 or struct.unpack_from("<I", body, 2)[0] != length - 6 or (length - 6) % 16:
                    self._fail(f"at {where}: message_index record is corrupt (its entries do not fill it)")
                continue
            try:
                record, used = _parse(opcode, body)
            except _Malformed as error:
                self._fail(f"at {where}: {error}")
            if section == "header":
                if opcode != Opcode.HEADER:
                    self._fail(f"the file does not start with a Header record (found {Opcode(opcode).name})")
                section = "data"
                continue
            if section == "data":
                if opcode == Opcode.DATA_END:
                    # Writers may omit it (the Python mcap writer does by default, and DemoVideoWriter did
                    # before it switched data CRCs on: older demos must still open). It is required only
                    # for messages outside chunks; metadata of a file without it goes unchecked.
                    if record.data_section_crc == 0 and self.require_crcs and unchunked:
                        self._fail(f"DataEnd carries no data-section CRC (0) but {unchunked} lie outside chunks; "
                                   "refusing data that cannot be checked")
                    if record.data_section_crc not in (0, data_crc):
                        self._fail(f"data section CRC mismatch (stored {record.data_section_crc:#010x}, computed "
                                   f"{data_crc:#010x}): the file is corrupt")
                    section = "summary"
                    if footer.summary_start and offset != footer.summary_start and offset != footer_at:
                        self._fail(f"footer summary_start {footer.summary_start} is not where the summary starts "
                                   f"(byte {offset})")
                    continue
                if opcode not in _DATA_OPCODES:
                    self._fail(f"{Opcode(opcode).name} record at {where} does not belong in the data section")
            elif opcode not in _SUMMARY_OPCODES:
                self._fail(f"{Opcode(opcode).name} record at {where} does not belong in the summary section")

            if opcode == Opcode.CHUNK:
                chunk_offsets.add(start)
                self.chunks.append(ChunkSpan(start + 9, length, record.message_start_time, record.message_end_time))
                yield from self._chunk(record, where, schemas, channels)
            elif opcode == Opcode.SCHEMA:
                self._define(schemas, record.id, record, "schema", where)
            elif opcode == Opcode.CHANNEL:
                self._define_channel(channels, schemas, record, where)
            elif opcode == Opcode.MESSAGE:
                unchunked = unchunked or "messages"
                self.unchunked_messages = True
                yield self._message(record, where, schemas, channels)
            elif opcode == Opcode.METADATA:
                yield record
            elif opcode == Opcode.ATTACHMENT:
                stored = struct.unpack("<I", body[used - 4:used])[0]
                computed = zlib.crc32(body[:used - 4])
                if stored == 0 and self.require_crcs:
                    self._fail(f"attachment {record.name!r} at {where} carries no CRC (0)")
                if stored not in (0, computed):
                    self._fail(f"attachment {record.name!r} at {where}: CRC mismatch, the file is corrupt")
            elif opcode == Opcode.CHUNK_INDEX:
                if record.chunk_start_offset not in chunk_offsets:
                    self._fail(f"chunk index at {where} points at byte {record.chunk_start_offset}, where no chunk is")
                self.chunk_indexed = True
            elif opcode == Opcode.STATISTICS:
                statistics = record

        digest.update(stream.read(_FOOTER_BYTES))
        if statistics is not None and statistics.message_count != self.messages:
            self._fail(f"summary statistics count {statistics.message_count} messages, the file holds {self.messages}")

    def _define(self, table: dict, key: int, record, what: str, where: str) -> None:
        if key in table and table[key] != record:
            self._fail(f"{what} id {key} at {where} is redefined with different content")
        table[key] = record

    def _define_channel(self, channels: dict, schemas: dict, channel: Channel, where: str) -> None:
        if channel.schema_id != 0 and channel.schema_id not in schemas:
            self._fail(f"channel {channel.topic!r} at {where} refers to unknown schema id {channel.schema_id}")
        self._define(channels, channel.id, channel, "channel", where)

    def _message(self, message: Message, where: str, schemas: dict, channels: dict) -> ScannedMessage:
        channel = channels.get(message.channel_id)
        if channel is None:
            self._fail(f"message at {where} is on channel id {message.channel_id}, which was never defined")
        self.messages += 1
        return ScannedMessage(schemas.get(channel.schema_id), channel, message)

    def _chunk(self, chunk: Chunk, where: str, schemas: dict, channels: dict) -> Iterator[ScannedMessage]:
        if chunk.uncompressed_size > self.max_record_bytes:
            self._fail(f"chunk at {where} claims {chunk.uncompressed_size} uncompressed bytes, over the "
                       f"{self.max_record_bytes}-byte limit")
        data = self._decompress(chunk, where)
        if chunk.uncompressed_crc == 0 and self.require_crcs:
            self._fail(f"chunk at {where} carries no CRC (0); refusing data that cannot be checked")
        if chunk.uncompressed_crc not in (0, zlib.crc32(data)):
            self._fail(f"chunk at {where}: CRC mismatch, the chunk is corrupt")
        offset = 0
        while offset < len(data):
            if offset + 9 > len(data):
                self._fail(f"chunk at {where} ends inside a record header")
            opcode, length = struct.unpack_from("<BQ", data, offset)
            inner = f"{where} (+{offset} in the chunk)"
            if length > len(data) - offset - 9:
                self._fail(f"record at {inner} claims {length} bytes, more than the chunk holds")
            body_at = offset + 9
            offset += 9 + length
            if opcode not in _CHUNK_OPCODES:
                if opcode in _KNOWN_OPCODES or opcode == 0:
                    self._fail(f"opcode 0x{opcode:02x} at {inner} does not belong inside a chunk")
                continue
            if opcode == Opcode.MESSAGE:
                # the bulk of every file: parsed in place (the generic parser costs ~4x as much)
                if length < _MESSAGE_HEAD.size:
                    self._fail(f"at {inner}: message record is corrupt (a field runs past the record's end)")
                channel_id, sequence, log_time, publish_time = _MESSAGE_HEAD.unpack_from(data, body_at)
                record = Message(channel_id=channel_id, sequence=sequence, log_time=log_time,
                                 publish_time=publish_time, data=data[body_at + _MESSAGE_HEAD.size: offset])
            else:
                try:
                    record, _ = _parse(opcode, data[body_at: offset])
                except _Malformed as error:
                    self._fail(f"at {inner}: {error}")
            if opcode == Opcode.SCHEMA:
                self._define(schemas, record.id, record, "schema", inner)
            elif opcode == Opcode.CHANNEL:
                self._define_channel(channels, schemas, record, inner)
            else:
                if not chunk.message_start_time <= record.log_time <= chunk.message_end_time:
                    self._fail(f"message at {inner} has log_time {record.log_time} outside its chunk's range "
                               f"[{chunk.message_start_time}, {chunk.message_end_time}]")
                yield self._message(record, inner, schemas, channels)

    def _decompress(self, chunk: Chunk, where: str) -> bytes:
        """The chunk's records, never producing more than its declared size (no decompression bomb)."""
        expected = chunk.uncompressed_size
        try:
            if chunk.compression == "":
                data = chunk.data
            elif chunk.compression == "zstd":
                import zstandard

                # One shot when the frame header bounds the output (4x faster than streaming);
                # decompress() trusts a declared content size over max_output_size, so check it first.
                declared = zstandard.frame_content_size(chunk.data)
                if declared > expected:
                    self._fail(f"chunk at {where} decompresses to more than the {expected} bytes it declares")
                data = zstandard.ZstdDecompressor().decompress(chunk.data, max_output_size=expected + 1)
                if len(data) == expected:
                    return data
                # other sizes (several frames, a short frame): the bounded stream below decides
                reader = zstandard.ZstdDecompressor().stream_reader(chunk.data)
                parts, total = [], 0
                while total <= expected:
                    part = reader.read(min(1 << 20, expected + 1 - total))
                    if not part:
                        break
                    parts.append(part)
                    total += len(part)
                data = b"".join(parts)
            elif chunk.compression == "lz4":
                import lz4.frame

                data = lz4.frame.LZ4FrameDecompressor().decompress(chunk.data, max_length=expected + 1)
            else:
                self._fail(f"chunk at {where} uses unknown compression {chunk.compression!r}")
        except VideoFormatError:
            raise
        except Exception as error:  # zstd/lz4 raise their own types on corrupt frames
            self._fail(f"chunk at {where} does not decompress ({chunk.compression}: {error}); the chunk is corrupt")
        if len(data) > expected:
            self._fail(f"chunk at {where} decompresses to more than the {expected} bytes it declares")
        if len(data) < expected:
            self._fail(f"chunk at {where} decompresses to {len(data)} bytes, not the {expected} it declares")
        return data


# ----------------------------------------------------------------------------------------------
# reading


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
        metres = image.astype(np.float32)
        metres /= np.float32(_MM_PER_M)      # in place: one array, not two
        return metres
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


# What each topic of §4.1 must carry: (message encoding, schema encoding, schema names).
_PROTOBUF = "protobuf"
EXPECTED_ENCODINGS = {
    TOPIC_COLOR: (_PROTOBUF, _PROTOBUF, ("foxglove.CompressedImage", "foxglove.RawImage")),
    TOPIC_DEPTH: (_PROTOBUF, _PROTOBUF, ("foxglove.RawImage",)),
    TOPIC_INSTANCES: (_PROTOBUF, _PROTOBUF, ("foxglove.RawImage",)),
    TOPIC_CALIBRATION: (_PROTOBUF, _PROTOBUF, ("foxglove.CameraCalibration",)),
    TOPIC_TF: (_PROTOBUF, _PROTOBUF, ("foxglove.FrameTransforms",)),
    TOPIC_HAND_POSE: (_PROTOBUF, _PROTOBUF, ("foxglove.PoseInFrame",)),
    TOPIC_HAND_APERTURE: ("json", "jsonschema", None),
}
# One message per frame: their log times must strictly increase in file order.
_PER_FRAME_TOPICS = (TOPIC_COLOR, TOPIC_DEPTH, TOPIC_INSTANCES, TOPIC_HAND_POSE, TOPIC_HAND_APERTURE)
_JPEG_SOF = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}


def compressed_image_size(data: bytes, declared_format: str = "") -> tuple[str, int, int]:
    """(format, width, height) from a PNG or JPEG header, without decoding; ValueError otherwise."""
    declared = declared_format.lower().removeprefix("image/")
    declared = {"jpg": "jpeg"}.get(declared, declared)
    if declared not in ("", "jpeg", "png"):
        raise ValueError(f"unknown colour encoding {declared_format!r} (expected jpeg or png)")
    if data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) >= 24 and data[12:16] == b"IHDR":
        found, (width, height) = "png", struct.unpack(">II", data[16:24])
    elif data[:2] == b"\xff\xd8":
        found, width, height = "jpeg", None, None
        position = 2
        while position + 4 <= len(data):
            if data[position] != 0xFF:
                raise ValueError("colour JPEG has a corrupt marker sequence")
            marker = data[position + 1]
            if marker == 0xFF:                          # fill byte
                position += 1
                continue
            if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
                position += 2
                continue
            (segment,) = struct.unpack(">H", data[position + 2: position + 4])
            if marker in _JPEG_SOF:
                if position + 9 > len(data):
                    break
                height, width = struct.unpack(">HH", data[position + 5: position + 9])
                break
            if marker == 0xDA or segment < 2:          # start of scan before a frame header: corrupt
                break
            position += 2 + segment
        if width is None:
            raise ValueError("colour JPEG has no frame header")
    else:
        raise ValueError(f"colour image data is neither PNG nor JPEG (format {declared_format!r})")
    if declared and declared != found:
        raise ValueError(f"colour image says format {declared_format!r} but holds {found} data")
    return found, int(width), int(height)


def _check_pixels(what: str, width: int, height: int) -> None:
    if width <= 0 or height <= 0 or width * height > MAX_IMAGE_PIXELS:
        raise ValueError(f"{what} claims an absurd size {width}x{height}")


def _color_size(schema_name: str, data: bytes) -> tuple[int, int]:
    """(width, height) of a colour message, checked for encoding and byte count, without decoding."""
    if schema_name == "foxglove.RawImage":
        message = RawImage.FromString(data)
        if message.encoding not in ("rgb8", "bgr8"):
            raise ValueError(f"colour RawImage has unsupported encoding {message.encoding!r}")
        _check_pixels("colour RawImage", message.width, message.height)
        step = message.step or message.width * 3
        if step < message.width * 3 or len(message.data) < step * message.height:
            raise ValueError(f"colour RawImage holds {len(message.data)} bytes, inconsistent with "
                             f"{message.width}x{message.height} step {step}")
        return message.width, message.height
    message = CompressedImage.FromString(data)
    _, width, height = compressed_image_size(message.data, message.format)
    _check_pixels("colour image", width, height)
    return width, height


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
    position = bisect.bisect_right(stamps, stamp) - 1     # stamps are a sorted list: no array conversion
    return values[max(position, 0)]


class DemoVideo:
    """Reader of a demonstration MCAP; opening it validates the whole file (McapScan + §4.1 checks)."""

    def __init__(self, path):
        self.path = Path(path)
        try:
            self._index()
        except VideoFormatError:
            raise
        except MemoryError:  # the scan bounds every allocation; say so if something still slipped through
            raise VideoFormatError(self.path, "reading it ran out of memory (corrupt sizes?)") from None
        except Exception as error:  # any decoder failure names the file
            raise VideoFormatError(self.path, f"not a readable demonstration MCAP ({type(error).__name__}: {error})") from error

    def _fail(self, reason: str):
        raise VideoFormatError(self.path, reason)

    def _check_channel(self, item: ScannedMessage, checked: set[int]) -> None:
        channel, schema = item.channel, item.schema
        if channel.id in checked or channel.topic not in EXPECTED_ENCODINGS:
            return
        message_encoding, schema_encoding, names = EXPECTED_ENCODINGS[channel.topic]
        if channel.message_encoding != message_encoding:
            self._fail(f"{channel.topic} has message encoding {channel.message_encoding!r}, expected {message_encoding!r}")
        if schema is None or schema.encoding != schema_encoding:
            found = schema.encoding if schema is not None else None
            self._fail(f"{channel.topic} has schema encoding {found!r}, expected {schema_encoding!r}")
        if names is not None and schema.name not in names:
            self._fail(f"{channel.topic} has schema {schema.name!r}, expected {' or '.join(names)}")
        checked.add(channel.id)

    def _index(self) -> None:
        color_stamps: list[int] = []
        color_schemas: dict[int, str] = {}
        color_sizes: dict[tuple[int, int], int] = {}      # (width, height) -> first stamp with it
        image_sizes: dict[tuple[str, int, int], int] = {}  # (topic, width, height) -> first stamp
        depth_stamps: set[int] = set()
        instance_stamps: set[int] = set()
        calibrations: list[tuple[int, CameraCalibration]] = []
        transforms: list[tuple[int, np.ndarray]] = []
        hand_poses: dict[int, np.ndarray] = {}
        apertures: dict[int, float] = {}
        first_color: tuple[str, bytes] | None = None
        topics: set[str] = set()
        last_stamp: dict[str, int] = {}
        checked: set[int] = set()
        metadata: dict[str, dict[str, str]] = {}

        stat = self.path.stat() if self.path.is_file() else None
        scan = McapScan(self.path)
        for item in scan:
            if isinstance(item, Metadata):
                metadata[item.name] = dict(item.metadata)
                continue
            topic, stamp, data = item.channel.topic, item.message.log_time, item.message.data
            topics.add(topic)
            self._check_channel(item, checked)
            if topic in _PER_FRAME_TOPICS:
                if topic in last_stamp and stamp <= last_stamp[topic]:
                    self._fail(f"{topic} timestamps out of order: log_time {stamp} comes after {last_stamp[topic]} "
                               "in the file (each frame must be later than the one before)")
                last_stamp[topic] = stamp
            try:
                if topic == TOPIC_COLOR:
                    schema_name = item.schema.name
                    color_stamps.append(stamp)
                    color_schemas[stamp] = schema_name
                    color_sizes.setdefault(_color_size(schema_name, data), stamp)
                    if first_color is None:
                        first_color = (schema_name, data)
                elif topic in (TOPIC_DEPTH, TOPIC_INSTANCES):
                    raw = RawImage.FromString(data)
                    _check_pixels(topic, raw.width, raw.height)
                    image = _decode_raw_image(raw, "depth image" if topic == TOPIC_DEPTH else "instance image")
                    if topic == TOPIC_INSTANCES and image.dtype != np.uint16:
                        self._fail(f"{TOPIC_INSTANCES} must be 16UC1, got {raw.encoding}")
                    (depth_stamps if topic == TOPIC_DEPTH else instance_stamps).add(stamp)
                    image_sizes.setdefault((topic, image.shape[1], image.shape[0]), stamp)
                elif topic == TOPIC_CALIBRATION:
                    calibrations.append((stamp, CameraCalibration.FromString(data)))
                elif topic == TOPIC_TF:
                    matrix = _camera_in_world(FrameTransforms.FromString(data))
                    if matrix is not None:
                        transforms.append((stamp, matrix))
                elif topic == TOPIC_HAND_POSE:
                    pose = PoseInFrame.FromString(data).pose
                    p, q = pose.position, pose.orientation
                    hand_poses[stamp] = np.array([p.x, p.y, p.z, q.x, q.y, q.z, q.w])
                elif topic == TOPIC_HAND_APERTURE:
                    apertures[stamp] = float(json.loads(data)["width_m"])
            except VideoFormatError:
                raise
            except Exception as error:  # protobuf/JSON decode errors, bad sizes: name topic and time
                self._fail(f"{topic} message at log_time {stamp} is malformed ({type(error).__name__}: {error})")

        missing = [topic for topic in REQUIRED_TOPICS if topic not in topics]
        if missing:
            self._fail(f"missing required topic(s) {', '.join(missing)}")
        stamps = np.array(color_stamps, dtype=np.int64)      # strictly increasing: checked above
        unmatched = [int(s) for s in stamps if int(s) not in depth_stamps]
        if unmatched:
            self._fail(f"{len(unmatched)} colour frame(s) have no {TOPIC_DEPTH} with the same log_time "
                       f"(first at {unmatched[0]} ns)")

        calibrations.sort(key=lambda item: item[0])
        calibration = calibrations[0][1]
        if len(calibration.K) != 9 or not all(math.isfinite(v) for v in calibration.K):
            self._fail(f"{TOPIC_CALIBRATION} K has {len(calibration.K)} values, expected 9 finite ones")
        width, height = int(calibration.width), int(calibration.height)
        try:
            _check_pixels(TOPIC_CALIBRATION, width, height)
        except ValueError as error:
            self._fail(str(error))
        demo = metadata.get(METADATA_DEMO, {})
        if "width" in demo and "height" in demo and (demo["width"], demo["height"]) != (str(width), str(height)):
            self._fail(f"metadata demo size {demo['width']}x{demo['height']} != calibration {width}x{height}")
        for (w, h), stamp in color_sizes.items():
            if (w, h) != (width, height):
                self._fail(f"colour image size {w}x{h} (at log_time {stamp}) != calibration {width}x{height}")
        for (topic, w, h), stamp in image_sizes.items():
            if (w, h) != (width, height):
                what = "depth" if topic == TOPIC_DEPTH else "instance"
                self._fail(f"{what} image size {w}x{h} (at log_time {stamp}) != colour/calibration {width}x{height}")
        first_image = _decode_color(*first_color)
        if first_image.shape[:2] != (height, width):
            self._fail(f"colour image size {first_image.shape[1]}x{first_image.shape[0]} != calibration {width}x{height}")

        self._stat = (stat.st_size, stat.st_mtime_ns)
        # validated chunks, for frames() to read directly; None sends it through the mcap reader
        self._chunks = None if scan.unchunked_messages else scan.chunks
        self._topic_of = {channel_id: channel.topic for channel_id, channel in scan.channels.items()}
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
        if fps is None or not math.isfinite(fps) or fps <= 0:
            fps = float(1e9 / np.median(np.diff(stamps))) if len(stamps) > 1 else 0.0
        self.info = VideoInfo(
            path=str(self.path),
            frames=len(stamps),
            fps=fps,
            width=width,
            height=height,
            channels=tuple(sorted(topics)),
            sha256=scan.sha256,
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
        stat = self.path.stat() if self.path.is_file() else None
        if stat is None or (stat.st_size, stat.st_mtime_ns) != self._stat:
            raise VideoFormatError(self.path, "the file changed or vanished since it was opened and validated")
        index_of = {int(self._stamps[i]): i for i in wanted}
        topics = [TOPIC_COLOR, TOPIC_DEPTH] + ([TOPIC_INSTANCES] if self._instance_stamps else [])
        if self._chunks is not None:
            yield from self._iter_chunked_frames(wanted, index_of, topics)
            return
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

    def _iter_chunked_frames(self, wanted: list[int], index_of: dict[int, int], topics: list[str]):
        """Frames read straight from the chunks the opening scan validated.

        The scan checked every chunk's CRC and record structure and the file is unchanged since
        (size and mtime), so this pass only decompresses and slices; it reads only the chunks whose
        time range holds a wanted frame. About 1.6x faster than the mcap reader's iter_messages.
        """
        import zstandard

        wanted_channels = {cid for cid, topic in self._topic_of.items() if topic in topics}
        first, last = int(self._stamps[wanted[0]]), int(self._stamps[wanted[-1]])
        pending: dict[int, dict[str, bytes]] = {}
        order = iter(wanted)
        next_index = next(order, None)
        decompressor = zstandard.ZstdDecompressor()
        try:
            with open(self.path, "rb") as stream:
                for span in self._chunks:
                    if span.message_end_time < first or span.message_start_time > last:
                        continue
                    stream.seek(span.body_offset)
                    data = self._chunk_records(stream.read(span.body_length), decompressor)
                    offset, size = 0, len(data)
                    while offset < size:
                        opcode, length = _RECORD_HEAD.unpack_from(data, offset)
                        body_at, offset = offset + 9, offset + 9 + length
                        if opcode != Opcode.MESSAGE:
                            continue
                        channel_id, _, stamp, _ = _MESSAGE_HEAD.unpack_from(data, body_at)
                        if channel_id in wanted_channels and stamp in index_of:
                            pending.setdefault(stamp, {})[self._topic_of[channel_id]] = \
                                data[body_at + _MESSAGE_HEAD.size: offset]
                    # frames are yielded in index order as soon as every topic of theirs has been read
                    while next_index is not None:
                        stamp = int(self._stamps[next_index])
                        messages = pending.get(stamp, {})
                        needed = 3 if stamp in self._instance_stamps else 2
                        if len(messages) < needed:
                            break
                        yield self._build_frame(next_index, stamp, pending.pop(stamp))
                        next_index = next(order, None)
        except VideoFormatError:
            raise
        except Exception as error:
            raise VideoFormatError(self.path, f"reading frames failed ({type(error).__name__}: {error})") from error
        while next_index is not None:      # a frame whose messages never came: named by _build_frame
            stamp = int(self._stamps[next_index])
            yield self._build_frame(next_index, stamp, pending.pop(stamp, {}))
            next_index = next(order, None)

    @staticmethod
    def _chunk_records(body: bytes, decompressor) -> bytes:
        """The records of a chunk body (already validated by the scan), decompressed."""
        _, _, uncompressed_size, _, name_length = struct.unpack_from("<QQQII", body)
        compression = body[32: 32 + name_length].decode()
        records_at = 32 + name_length + 8
        records = body[records_at:]
        if compression == "zstd":
            return decompressor.decompress(records, max_output_size=uncompressed_size)
        if compression == "lz4":
            import lz4.frame

            return lz4.frame.decompress(records)
        return records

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
            writer = McapWriter(out, compression=CompressionType.ZSTD, enable_crcs=True, enable_data_crcs=True)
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
