"""ROS 2 recordings (rosbag2, MCAP storage, ros2msg schemas, CDR) -> DESIGN §4.1 demonstration MCAP.

Reads `sensor_msgs/msg/Image` (rgb8, bgr8, rgba8, bgra8, mono8 colour; 16UC1/mono16 millimetre or
32FC1 metre depth), `sensor_msgs/msg/CompressedImage` (jpeg/png colour, `compressedDepth` png depth)
and `sensor_msgs/msg/CameraInfo` (K, size). Colour and depth are paired by header stamp (nearest
within a tolerance, each depth used once). The depth must already be aligned to colour (RealSense
`aligned_depth_to_color`): a depth image of another size is refused rather than silently resampled.

Two passes over the bag: the first reads only the header stamps (a fixed place at the start of every
one of these messages) to choose topics and pairs; the second decodes the paired images and writes.
"""

from __future__ import annotations

import logging
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from vlmimic_pipeline.io.convert import (
    DepthUnitsCheck,
    RecordingFormatError,
    check_intrinsics,
)
from vlmimic_pipeline.io.mcap_video import DemoVideoWriter

log = logging.getLogger(__name__)

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
_TYPES = (IMAGE, COMPRESSED, CAMERA_INFO)

COLOR_ENCODINGS = {"rgb8", "bgr8", "rgba8", "bgra8", "mono8", "8UC3"}
DEPTH_ENCODINGS = {"16UC1": "mm", "mono16": "mm", "32FC1": "m"}
MIN_PAIRED_FRACTION = 0.5   # fewer pairs than this means the streams are not of one camera or clock


class Ros2FormatError(RecordingFormatError):
    """A ROS 2 recording that cannot be converted (unsupported encoding, missing topic, bad units...)."""


@dataclass
class Ros2Conversion:
    path: Path
    frames: int
    color_topic: str
    depth_topic: str
    info_topic: str
    dropped_color: int            # colour frames with no depth within the tolerance
    depth_units: str
    median_depth_m: float
    topics: dict[str, str] = field(default_factory=dict)   # every topic of the bag -> its type


def _schema_type(name: str) -> str:
    """`sensor_msgs/Image` and `sensor_msgs/msg/Image` both name the same type."""
    parts = name.split("/")
    return f"{parts[0]}/msg/{parts[-1]}" if len(parts) == 2 else name


def _bag_files(path: Path) -> list[Path]:
    files = sorted(path.glob("*.mcap")) if path.is_dir() else [path]
    if not files:
        raise Ros2FormatError(path, "no *.mcap file in this ROS 2 bag folder")
    return files


def _header_stamp_ns(data: bytes) -> int:
    """std_msgs/Header.stamp of a CDR message whose first field is a Header (all three types here)."""
    if len(data) < 12:
        raise ValueError("message shorter than a CDR header and stamp")
    order = "<" if data[1] & 1 else ">"   # encapsulation kind: odd = little-endian
    sec, nanosec = struct.unpack_from(f"{order}iI", data, 4)
    return sec * 1_000_000_000 + nanosec


def _message_stamp(message) -> int:
    """The header stamp; an unset (zero) one falls back to the bag's log time."""
    stamp = _header_stamp_ns(message.data)
    return stamp if stamp > 0 else int(message.log_time)


def _iter_raw(files: list[Path], topics: list[str] | None = None) -> Iterator[tuple[Path, object, object, object]]:
    from mcap.reader import make_reader

    for file in files:
        with open(file, "rb") as stream:
            try:
                reader = make_reader(stream, validate_crcs=True)
                for schema, channel, message in reader.iter_messages(topics=topics, log_time_order=True):
                    yield file, schema, channel, message
            except Ros2FormatError:
                raise
            except Exception as error:
                raise Ros2FormatError(file, f"unreadable MCAP ({type(error).__name__}: {error})") from error


def _decoder():
    try:
        from mcap_ros2.decoder import DecoderFactory
    except ImportError as error:   # an optional dependency until the project pins it
        raise RuntimeError("reading ROS 2 bags needs the `mcap-ros2-support` package") from error
    return DecoderFactory()


@dataclass
class _Stream:
    topic: str
    type: str
    stamps: list[int] = field(default_factory=list)
    first: object = None            # the first decoded message, to classify the topic


def _scan(files: list[Path]) -> tuple[dict[str, _Stream], dict[str, str]]:
    """Pass 1: every image/info topic with its stamps and first message, and all topics with types."""
    factory = _decoder()
    streams: dict[str, _Stream] = {}
    topics: dict[str, str] = {}
    for file, schema, channel, message in _iter_raw(files):
        type_name = _schema_type(schema.name) if schema is not None else ""
        topics[channel.topic] = type_name
        if type_name not in _TYPES:
            continue
        if channel.message_encoding != "cdr":
            raise Ros2FormatError(file, f"topic {channel.topic} has message encoding "
                                        f"{channel.message_encoding!r}, expected 'cdr'")
        if schema.encoding != "ros2msg":
            raise Ros2FormatError(file, f"topic {channel.topic} has a {schema.encoding!r} schema; "
                                        "only ros2msg schemas are supported")
        stream = streams.get(channel.topic)
        if stream is None:
            try:
                first = factory.decoder_for("cdr", schema)(message.data)
            except Exception as error:
                raise Ros2FormatError(file, f"topic {channel.topic}: cannot decode {type_name} "
                                            f"({type(error).__name__}: {error})") from error
            stream = streams[channel.topic] = _Stream(channel.topic, type_name, first=first)
        try:
            stream.stamps.append(_message_stamp(message))
        except (ValueError, struct.error) as error:
            raise Ros2FormatError(file, f"topic {channel.topic}: malformed CDR message ({error})") from error
    return streams, topics


def _image_role(stream: _Stream) -> str | None:
    """'color', 'depth' or None (another kind of image) from the first message's encoding/format."""
    message = stream.first
    if stream.type == IMAGE:
        if message.encoding in COLOR_ENCODINGS:
            return "color"
        if message.encoding in DEPTH_ENCODINGS:
            return "depth"
        return None
    if stream.type == COMPRESSED:
        fmt = message.format.lower()
        if "compresseddepth" in fmt:
            return "depth"
        if any(word in fmt for word in ("jpeg", "jpg", "png")):
            return "color"
    return None


def _choose(path: Path, candidates: list[str], hints: tuple[str, ...], what: str, option: str) -> str:
    if not candidates:
        raise Ros2FormatError(path, f"no {what} topic found")
    # image_transport republishes under the raw topic (".../image_raw/compressed"): keep the raw one
    candidates = [t for t in candidates if not any(t.startswith(other + "/") for other in candidates)]
    if len(candidates) == 1:
        return candidates[0]
    for hint in hints:   # RealSense-style names first, e.g. aligned depth over raw depth
        hinted = [topic for topic in candidates if hint in topic]
        if len(hinted) == 1:
            return hinted[0]
    raise Ros2FormatError(path, f"several {what} topics ({', '.join(sorted(candidates))}); choose one with {option}=")


def _select_topics(path: Path, streams: dict[str, _Stream], color_topic, depth_topic, info_topic):
    def given(topic, role, option):
        if topic not in streams:
            raise Ros2FormatError(path, f"{option}={topic!r} is not an image or camera-info topic of this bag")
        if role and _image_role(streams[topic]) != role:
            raise Ros2FormatError(path, f"{option}={topic!r} does not carry {role} images "
                                        f"({_describe(streams[topic])})")
        return topic

    roles = {topic: _image_role(s) for topic, s in streams.items() if s.type != CAMERA_INFO}
    unknown = [f"{t} ({_describe(streams[t])})" for t, r in roles.items() if r is None]
    detail = f"; unsupported image topics: {', '.join(unknown)}" if unknown else ""
    if color_topic is None:
        color = [t for t, r in roles.items() if r == "color"]
        if not color:
            raise Ros2FormatError(path, f"no colour image topic found{detail}")
        color_topic = _choose(path, color, ("/color/", "color", "rgb"), "colour image", "color_topic")
    else:
        color_topic = given(color_topic, "color", "color_topic")
    if depth_topic is None:
        depth = [t for t, r in roles.items() if r == "depth"]
        if not depth:
            raise Ros2FormatError(path, f"no depth image topic found{detail}")
        depth_topic = _choose(path, depth, ("aligned_depth_to_color", "aligned", "depth"), "depth image", "depth_topic")
    else:
        depth_topic = given(depth_topic, "depth", "depth_topic")
    infos = [t for t, s in streams.items() if s.type == CAMERA_INFO]
    if info_topic is None:
        sibling = color_topic.rsplit("/", 1)[0] + "/camera_info"
        if sibling in infos:
            info_topic = sibling
        elif len(infos) == 1:
            info_topic = infos[0]
        elif not infos:
            raise Ros2FormatError(path, f"no sensor_msgs/CameraInfo topic: the intrinsics K of {color_topic} are unknown")
        else:
            raise Ros2FormatError(path, f"several CameraInfo topics ({', '.join(sorted(infos))}) and none is "
                                        f"{sibling}; choose one with info_topic=")
    else:
        info_topic = given(info_topic, None, "info_topic")
        if streams[info_topic].type != CAMERA_INFO:
            raise Ros2FormatError(path, f"info_topic={info_topic!r} is a {streams[info_topic].type}, not CameraInfo")
    return color_topic, depth_topic, info_topic


def _describe(stream: _Stream) -> str:
    message = stream.first
    return f"encoding {message.encoding!r}" if stream.type == IMAGE else f"format {message.format!r}"


def pair_stamps(color: list[int], depth: list[int], tolerance_ns: int) -> list[tuple[int, int]]:
    """(colour index, depth index) pairs: each colour frame with its nearest depth frame within the
    tolerance; a depth frame claimed by several colour frames goes to the nearest one. Colour order."""
    depth_arr = np.asarray(depth, dtype=np.int64)
    order = np.argsort(depth_arr, kind="stable")
    sorted_depth = depth_arr[order]
    best: dict[int, tuple[int, int]] = {}   # depth index -> (|dt|, colour index)
    for ci, stamp in enumerate(color):
        if not len(sorted_depth):
            break
        pos = int(np.searchsorted(sorted_depth, stamp))
        near = [p for p in (pos - 1, pos) if 0 <= p < len(sorted_depth)]
        p = min(near, key=lambda q: abs(int(sorted_depth[q]) - stamp))
        dt = abs(int(sorted_depth[p]) - stamp)
        if dt > tolerance_ns:
            continue
        di = int(order[p])
        if di not in best or dt < best[di][0]:
            best[di] = (dt, ci)
    return sorted(((ci, di) for di, (_, ci) in best.items()), key=lambda pair: color[pair[0]])


# ----------------------------------------------------------------------------------------------
# decoding


def _image_array(path: Path, message, dtype: np.dtype, channels: int, what: str) -> np.ndarray:
    width, height, step = int(message.width), int(message.height), int(message.step)
    dtype = np.dtype(dtype).newbyteorder(">" if message.is_bigendian else "<")
    row = width * channels * dtype.itemsize
    step = step or row
    data = bytes(message.data)
    if width <= 0 or height <= 0 or step < row or len(data) < step * height:
        raise Ros2FormatError(path, f"{what}: {len(data)} bytes do not hold a {width}x{height} "
                                    f"{message.encoding} image with step {step}")
    rows = np.frombuffer(data, dtype=np.uint8, count=step * height).reshape(height, step)[:, :row]
    image = np.ascontiguousarray(rows).view(dtype).reshape(height, width, channels)
    return image.astype(dtype.newbyteorder("="))


def decode_color(path: Path, type_name: str, message) -> np.ndarray:
    """(H, W, 3) uint8 RGB from an Image or CompressedImage."""
    if type_name == COMPRESSED:
        bgr = cv2.imdecode(np.frombuffer(bytes(message.data), np.uint8), cv2.IMREAD_COLOR)
        if bgr is None:
            raise Ros2FormatError(path, f"compressed colour image (format {message.format!r}) does not decode")
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    encoding = message.encoding
    if encoding not in COLOR_ENCODINGS:
        raise Ros2FormatError(path, f"colour image encoding {encoding!r} is not supported "
                                    f"(supported: {', '.join(sorted(COLOR_ENCODINGS))})")
    channels = {"mono8": 1, "rgba8": 4, "bgra8": 4}.get(encoding, 3)
    image = _image_array(path, message, np.uint8, channels, "colour image")
    if encoding == "mono8":
        return np.repeat(image, 3, axis=2)
    if encoding in ("bgr8", "bgra8", "8UC3"):   # 8UC3 is OpenCV's default order, BGR
        return np.ascontiguousarray(image[:, :, 2::-1])
    return np.ascontiguousarray(image[:, :, :3])


def decode_depth(path: Path, type_name: str, message) -> tuple[np.ndarray, str]:
    """(H, W) float32 metres (0 = invalid) and the source unit, from an Image or compressedDepth."""
    if type_name == COMPRESSED:
        return _decode_compressed_depth(path, message)
    unit = DEPTH_ENCODINGS.get(message.encoding)
    if unit is None:
        raise Ros2FormatError(path, f"depth image encoding {message.encoding!r} is not supported "
                                    f"(supported: {', '.join(DEPTH_ENCODINGS)})")
    if unit == "mm":
        raw = _image_array(path, message, np.uint16, 1, "depth image")[:, :, 0]
        return raw.astype(np.float32) / np.float32(1000.0), unit
    depth = _image_array(path, message, np.float32, 1, "depth image")[:, :, 0]
    return np.where(np.isfinite(depth) & (depth > 0), depth, 0).astype(np.float32), unit


_COMPRESSED_DEPTH_HEADER = struct.Struct("<iff")   # image_transport ConfigHeader: format, depthQuantA, depthQuantB


def _decode_compressed_depth(path: Path, message) -> tuple[np.ndarray, str]:
    fmt = message.format
    raw_type = fmt.split(";")[0].strip()
    if "rvl" in fmt.lower():
        raise Ros2FormatError(path, f"compressedDepth format {fmt!r}: RVL compression is not supported (use png)")
    if raw_type not in ("16UC1", "32FC1"):
        raise Ros2FormatError(path, f"compressedDepth format {fmt!r}: depth type {raw_type!r} is not supported")
    data = bytes(message.data)
    if len(data) <= _COMPRESSED_DEPTH_HEADER.size:
        raise Ros2FormatError(path, f"compressedDepth message of {len(data)} bytes has no image after its header")
    _, quant_a, quant_b = _COMPRESSED_DEPTH_HEADER.unpack_from(data)
    image = cv2.imdecode(np.frombuffer(data[_COMPRESSED_DEPTH_HEADER.size:], np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None or image.dtype != np.uint16 or image.ndim != 2:
        raise Ros2FormatError(path, f"compressedDepth ({fmt!r}) does not hold a 16-bit single-channel PNG")
    if raw_type == "16UC1":
        return image.astype(np.float32) / np.float32(1000.0), "mm"
    # 32FC1 is sent as quantised inverse depth: depth = A / (q - B), q = 0 invalid
    q = image.astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = np.where(q > 0, quant_a / (q - quant_b), 0.0)
    return np.where(np.isfinite(depth) & (depth > 0), depth, 0).astype(np.float32), "m"


# ----------------------------------------------------------------------------------------------
# conversion


def convert_ros2(path, out_path, *, color_topic: str | None = None, depth_topic: str | None = None,
                 info_topic: str | None = None, tolerance_ms: float | None = None,
                 color_format: str | None = None) -> Ros2Conversion:
    """Convert a ROS 2 bag (one .mcap file or a rosbag2 folder of them) to a demonstration MCAP.

    `tolerance_ms`: largest colour-depth stamp difference of a pair (default: half the colour frame
    period). `color_format`: 'jpeg' or 'png' in the output (default: jpeg for JPEG sources, else png).
    """
    path, out_path = Path(path), Path(out_path)
    files = _bag_files(path)
    streams, topics = _scan(files)
    color_topic, depth_topic, info_topic = _select_topics(path, streams, color_topic, depth_topic, info_topic)
    color, depth = streams[color_topic], streams[depth_topic]
    info = streams[info_topic].first
    color_stamps = color.stamps
    if len(set(color_stamps)) != len(color_stamps):
        raise Ros2FormatError(path, f"{color_topic} has repeated header stamps; frames cannot be ordered")
    period = float(np.median(np.diff(sorted(color_stamps)))) if len(color_stamps) > 1 else 1e8
    tolerance_ns = int(tolerance_ms * 1e6) if tolerance_ms is not None else int(period / 2)
    pairs = pair_stamps(color_stamps, depth.stamps, tolerance_ns)
    if len(pairs) < MIN_PAIRED_FRACTION * len(color_stamps) or not pairs:
        raise Ros2FormatError(path, f"only {len(pairs)} of {len(color_stamps)} colour frames on {color_topic} have a "
                                    f"depth frame on {depth_topic} within {tolerance_ns / 1e6:.1f} ms")

    width, height = int(info.width), int(info.height)
    first_color = color.first
    if width == 0 or height == 0:   # some drivers leave the size unset; the images have it
        height, width = decode_color(path, color.type, first_color).shape[:2]
    elif color.type == IMAGE and (width, height) != (int(first_color.width), int(first_color.height)):
        raise Ros2FormatError(path, f"CameraInfo on {info_topic} is {width}x{height} but {color_topic} images are "
                                    f"{first_color.width}x{first_color.height}")
    K = check_intrinsics(path, list(info.k), width, height, Ros2FormatError)
    if any(abs(float(d)) > 1e-9 for d in info.d):
        # The §4.1 writer stores a pinhole camera; a small lens distortion is dropped, and said so.
        log.warning("%s: %s has distortion %s (%s); it is not carried into the demonstration MCAP",
                    path, info_topic, info.distortion_model, list(info.d))
    if color_format is None:
        color_format = "jpeg" if color.type == COMPRESSED and "png" not in first_color.format.lower() else "png"

    color_wanted = {color_stamps[ci]: ci for ci, _ in pairs}
    depth_wanted = {depth.stamps[di]: ci for ci, di in pairs}
    fps = 1e9 / period if period > 0 else 0.0
    units = DepthUnitsCheck(path, "?", Ros2FormatError)
    pending: dict[int, dict[str, np.ndarray]] = {}
    order = [ci for ci, _ in pairs]
    next_pair = 0
    factory = _decoder()
    writer = DemoVideoWriter(out_path, width=width, height=height, K=K, fps=fps, source=f"ros2:{path.name}",
                             color_format=color_format)
    try:
        for file, schema, channel, message in _iter_raw(files, [color_topic, depth_topic]):
            topic = channel.topic
            stamp = _message_stamp(message)
            role = "color" if topic == color_topic else "depth"
            ci = (color_wanted if role == "color" else depth_wanted).get(stamp)
            if ci is None:
                continue
            decoded = factory.decoder_for("cdr", schema)(message.data)
            if role == "color":
                image = decode_color(file, streams[topic].type, decoded)
                if image.shape[:2] != (height, width):
                    raise Ros2FormatError(file, f"{color_topic} image at {stamp} ns is {image.shape[1]}x{image.shape[0]}, "
                                                f"CameraInfo says {width}x{height}")
            else:
                image, unit = decode_depth(file, streams[topic].type, decoded)
                units.unit = unit
                if image.shape != (height, width):
                    raise Ros2FormatError(file, f"{depth_topic} image is {image.shape[1]}x{image.shape[0]} but colour is "
                                                f"{width}x{height}; record depth aligned to colour "
                                                f"(e.g. /camera/aligned_depth_to_color/image_raw)")
                units.add(image)
            pending.setdefault(ci, {})[role] = image
            while next_pair < len(order) and len(pending.get(order[next_pair], {})) == 2:
                ci_done = order[next_pair]
                frame = pending.pop(ci_done)
                writer.add_frame(color_stamps[ci_done], frame["color"], frame["depth"], None)
                next_pair += 1
        if next_pair != len(order):
            raise Ros2FormatError(path, f"{len(order) - next_pair} paired frames went missing on the second pass")
        median = units.check()
        writer.close()
    except BaseException:
        writer.abort()
        raise
    return Ros2Conversion(out_path, len(order), color_topic, depth_topic, info_topic,
                          len(color_stamps) - len(order), units.unit, median, topics)
