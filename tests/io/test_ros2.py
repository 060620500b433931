"""Tiny ROS 2 bags (MCAP storage, ros2msg schemas, CDR) built in the test, as a RealSense would record them."""

from __future__ import annotations

import struct
from pathlib import Path

import cv2
import numpy as np
import pytest

from vlmimic_pipeline.io.convert import (
    RecordingFormatError,
    convert_recording,
    recording_kind,
)
from vlmimic_pipeline.io.mcap_video import DemoVideo, VideoFormatError
from vlmimic_pipeline.io.ros2 import Ros2FormatError, convert_ros2, pair_stamps

SEPARATOR = "=" * 80 + "\n"
HEADER = """builtin_interfaces/Time stamp
string frame_id
"""
TIME = """int32 sec
uint32 nanosec
"""
ROI = """uint32 x_offset
uint32 y_offset
uint32 height
uint32 width
bool do_rectify
"""


def _msgdef(main: str, deps: dict[str, str]) -> str:
    return main + "".join(f"{SEPARATOR}MSG: {name}\n{text}" for name, text in deps.items())


IMAGE_DEF = _msgdef("""std_msgs/Header header
uint32 height
uint32 width
string encoding
uint8 is_bigendian
uint32 step
uint8[] data
""", {"std_msgs/Header": HEADER, "builtin_interfaces/Time": TIME})
COMPRESSED_DEF = _msgdef("""std_msgs/Header header
string format
uint8[] data
""", {"std_msgs/Header": HEADER, "builtin_interfaces/Time": TIME})
INFO_DEF = _msgdef("""std_msgs/Header header
uint32 height
uint32 width
string distortion_model
float64[] d
float64[9] k
float64[9] r
float64[12] p
uint32 binning_x
uint32 binning_y
sensor_msgs/RegionOfInterest roi
""", {"std_msgs/Header": HEADER, "builtin_interfaces/Time": TIME, "sensor_msgs/RegionOfInterest": ROI})

W, H, FRAMES = 16, 12, 4
K = [12.0, 0.0, 8.0, 0.0, 12.5, 6.0, 0.0, 0.0, 1.0]
T0 = 1_700_000_000 * 10**9
PERIOD = 33_333_333


def header(stamp_ns: int, frame_id: str) -> dict:
    return {"stamp": {"sec": stamp_ns // 10**9, "nanosec": stamp_ns % 10**9}, "frame_id": frame_id}


def scene(i: int) -> tuple[np.ndarray, np.ndarray]:
    """Smooth colour (survives JPEG) and a depth ramp 0.4..1.2 m with one invalid pixel."""
    yy, xx = np.mgrid[0:H, 0:W]
    rgb = np.stack([xx * 15, yy * 20, np.full_like(xx, 30 * i)], -1).astype(np.uint8)
    depth = (0.4 + 0.05 * xx + 0.01 * yy + 0.001 * i).astype(np.float32)
    depth[0, 0] = 0.0
    return rgb, depth


def image_msg(stamp, frame_id, array: np.ndarray, encoding: str, bigendian: bool = False) -> dict:
    height, width = array.shape[:2]
    data = array.astype(array.dtype.newbyteorder(">" if bigendian else "<")).tobytes()
    return {"header": header(stamp, frame_id), "height": height, "width": width, "encoding": encoding,
            "is_bigendian": int(bigendian), "step": len(data) // height, "data": data}


def compressed_depth_msg(stamp, depth_mm: np.ndarray) -> dict:
    ok, png = cv2.imencode(".png", depth_mm.astype(np.uint16))
    assert ok
    data = struct.pack("<iff", 0, 0.0, 0.0) + png.tobytes()
    return {"header": header(stamp, "depth"), "format": "16UC1; compressedDepth png", "data": data}


QUANT_A, DEPTH_MAX = 100.0, 10.0   # image_transport's defaults for 32FC1 compressedDepth


def compressed_inverse_depth_msg(stamp, depth_m: np.ndarray) -> dict:
    """32FC1 depth as image_transport sends it: quantised inverse depth q = A / d + B in a 16-bit PNG."""
    quant_b = 1.0 - QUANT_A / DEPTH_MAX
    with np.errstate(divide="ignore"):
        q = np.where(depth_m > 0, np.round(QUANT_A / depth_m + quant_b), 0).astype(np.uint16)
    ok, png = cv2.imencode(".png", q)
    assert ok
    data = struct.pack("<iff", 0, QUANT_A, quant_b) + png.tobytes()
    return {"header": header(stamp, "depth"), "format": "32FC1; compressedDepth png", "data": data}


def info_msg(stamp, k=K, width=W, height=H, d=(0.0,) * 5) -> dict:
    return {"header": header(stamp, "camera_color_optical_frame"), "height": height, "width": width,
            "distortion_model": "plumb_bob", "d": list(d), "k": list(k), "r": [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0],
            "p": list(k[:3]) + [0.0] + list(k[3:6]) + [0.0] + list(k[6:]) + [0.0], "binning_x": 0, "binning_y": 0,
            "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False}}


def write_bag(path: Path, *, color="rgb8", depth="16UC1", frames=FRAMES, depth_offset_ns=2_000_000,
              info=True, info_kwargs=None, depth_scale=1.0, depth_size=None, extra_depth_topic=False,
              color_stamps=None, extra_compressed_color=False) -> Path:
    """One RealSense-style bag; `color`: rgb8 | bgr8 | jpeg | png | an unsupported encoding;
    `depth`: 16UC1 | mono16 | 32FC1 | compressedDepth | mono16be | an unsupported encoding."""
    from mcap_ros2.writer import Writer

    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as stream:
        writer = Writer(stream)
        image_schema = writer.register_msgdef("sensor_msgs/msg/Image", IMAGE_DEF)
        compressed_schema = writer.register_msgdef("sensor_msgs/msg/CompressedImage", COMPRESSED_DEF)
        info_schema = writer.register_msgdef("sensor_msgs/msg/CameraInfo", INFO_DEF)
        for i in range(frames):
            stamp = T0 + i * PERIOD if color_stamps is None else color_stamps[i]
            rgb, depth_m = scene(i)
            if info:
                writer.write_message("/camera/color/camera_info", info_schema, info_msg(stamp, **(info_kwargs or {})),
                                     log_time=stamp)
            if color in ("jpeg", "png"):
                _, data = cv2.imencode(f".{'jpg' if color == 'jpeg' else 'png'}", rgb[:, :, ::-1])
                message = {"header": header(stamp, "color"), "format": f"rgb8; {color} compressed bgr8",
                           "data": data.tobytes()}
                writer.write_message("/camera/color/image_raw/compressed", compressed_schema, message, log_time=stamp)
            else:
                array = rgb[:, :, ::-1] if color == "bgr8" else rgb
                writer.write_message("/camera/color/image_raw", image_schema, image_msg(stamp, "color", array, color),
                                     log_time=stamp)
            if extra_compressed_color:   # image_transport's republished copy of the raw topic
                _, data = cv2.imencode(".jpg", rgb[:, :, ::-1])
                writer.write_message("/camera/color/image_raw/compressed", compressed_schema,
                                     {"header": header(stamp, "color"), "format": "jpeg", "data": data.tobytes()},
                                     log_time=stamp)
            dstamp = T0 + i * PERIOD + depth_offset_ns   # depth keeps its own clock
            if depth_size is not None:
                depth_m = cv2.resize(depth_m, depth_size, interpolation=cv2.INTER_NEAREST)
            depth_mm = np.round(depth_m * 1000 * depth_scale).astype(np.uint16)
            if depth == "32FC1":
                message = image_msg(dstamp, "depth", (depth_m * depth_scale).astype(np.float32), "32FC1")
            elif depth == "compressedDepth":
                message = compressed_depth_msg(dstamp, depth_mm)
            elif depth == "compressedDepth32":
                message = compressed_inverse_depth_msg(dstamp, depth_m * depth_scale)
            elif depth == "mono16be":
                message = image_msg(dstamp, "depth", depth_mm, "mono16", bigendian=True)
            else:
                message = image_msg(dstamp, "depth", depth_mm, depth)
            compressed = depth.startswith("compressedDepth")
            schema = compressed_schema if compressed else image_schema
            topic = "/camera/aligned_depth_to_color/image_raw" + ("/compressedDepth" if compressed else "")
            writer.write_message(topic, schema, message, log_time=dstamp)
            if extra_depth_topic:
                writer.write_message("/camera/depth/image_rect_raw", image_schema,
                                     image_msg(dstamp, "depth", depth_mm, "16UC1"), log_time=dstamp)
        writer.finish()
    return path


# ----------------------------------------------------------------------------------------------
# tests


@pytest.mark.parametrize("color,depth", [
    ("rgb8", "16UC1"), ("bgr8", "mono16"), ("rgb8", "32FC1"), ("jpeg", "16UC1"), ("png", "compressedDepth"),
    ("rgb8", "mono16be"), ("bgr8", "compressedDepth32"),
])
def test_good_bags_round_trip(tmp_path, color, depth):
    bag = write_bag(tmp_path / "bag" / "bag_0.mcap", color=color, depth=depth)
    out = convert_recording(bag.parent, tmp_path / "demo.mcap")    # the rosbag2 folder
    video = DemoVideo(out)
    assert len(video) == FRAMES
    np.testing.assert_allclose(video.K.reshape(-1), K)
    assert (video.info.width, video.info.height) == (W, H)
    assert video.info.fps == pytest.approx(1e9 / PERIOD, rel=1e-6)
    np.testing.assert_array_equal(video.stamps_ns(), [T0 + i * PERIOD for i in range(FRAMES)])
    for frame in video.frames():
        rgb, depth_m = scene(frame.index)
        # within 1 mm (mm quantisation); quantised inverse depth is coarser: 0.5 d^2 / A, 7 mm at 1.2 m
        tolerance = 0.5 * depth_m.max() ** 2 / QUANT_A if depth == "compressedDepth32" else 0.0005 + 1e-6
        assert np.abs(frame.depth_m - depth_m).max() <= tolerance
        assert frame.depth_m[0, 0] == 0.0
        error = np.abs(frame.color.astype(int) - rgb)
        if color == "jpeg":   # lossy twice (bag, then demo MCAP) on a 16x12 image with chroma subsampling
            assert error.mean() < 6
        else:
            assert error.max() == 0
        assert frame.T_world_camera is None                                # ROS bags carry no camera pose


def test_single_file_and_kind(tmp_path):
    bag = write_bag(tmp_path / "one.mcap")
    assert recording_kind(bag) == "ros2"
    result = convert_ros2(bag, tmp_path / "out.mcap")
    assert (result.color_topic, result.depth_topic, result.info_topic) == (
        "/camera/color/image_raw", "/camera/aligned_depth_to_color/image_raw", "/camera/color/camera_info")
    assert result.frames == FRAMES and result.dropped_color == 0 and result.depth_units == "mm"
    assert recording_kind(result.path) == "demo"


def test_aligned_depth_and_raw_colour_preferred(tmp_path):
    bag = write_bag(tmp_path / "b.mcap", extra_depth_topic=True, extra_compressed_color=True)
    result = convert_ros2(bag, tmp_path / "o.mcap")
    assert result.depth_topic == "/camera/aligned_depth_to_color/image_raw"
    assert result.color_topic == "/camera/color/image_raw"


def test_unpaired_colour_frames_are_dropped(tmp_path):
    # the third colour frame has a stamp 15 ms off the 30 Hz grid: its depth is 17 ms away (> half a period)
    stamps = [T0, T0 + PERIOD, T0 + 2 * PERIOD + 15_000_000, T0 + 3 * PERIOD]
    bag = write_bag(tmp_path / "b.mcap", color_stamps=stamps, depth_offset_ns=0)
    result = convert_ros2(bag, tmp_path / "o.mcap", tolerance_ms=10)
    assert result.frames == 3 and result.dropped_color == 1
    np.testing.assert_array_equal(DemoVideo(result.path).stamps_ns(), [stamps[0], stamps[1], stamps[3]])


def test_pairing_uses_each_depth_once():
    assert pair_stamps([0, 10, 20], [1, 19], tolerance_ns=5) == [(0, 0), (2, 1)]
    assert pair_stamps([0, 4], [3], tolerance_ns=5) == [(1, 0)]


BAD_BAGS = [
    ({"color": "yuv422"}, ("no colour image topic found; unsupported image topics: /camera/color/image_raw "
                            "(encoding 'yuv422')")),
    ({"depth": "16SC1"}, "no depth image topic found; unsupported image topics"),
    ({"info": False}, "no sensor_msgs/CameraInfo topic"),
    ({"info_kwargs": {"k": [0.0, 0, 8, 0, 12, 6, 0, 0, 1]}}, "not a pinhole intrinsic matrix"),
    ({"info_kwargs": {"k": [12.0, 0, 80, 0, 12, 6, 0, 0, 1]}}, "principal point (80, 6) lies outside"),
    ({"info_kwargs": {"width": 32, "height": 24}}, "CameraInfo on /camera/color/camera_info is 32x24"),
    ({"depth": "16UC1", "depth_scale": 0.001}, "values look like metres stored as integers"),
    ({"depth": "32FC1", "depth_scale": 1000.0}, "values look like millimetres"),
    ({"depth_size": (8, 6)}, "record depth aligned to colour"),
    ({"depth_offset_ns": 10 * 10**9}, "only 0 of 4 colour frames")   # clocks 10 s apart,
]


@pytest.mark.parametrize("kwargs,message", BAD_BAGS, ids=[m for _, m in BAD_BAGS])
def test_bad_bags_give_one_clear_error(tmp_path, kwargs, message):
    bag = write_bag(tmp_path / "bad.mcap", **kwargs)
    out = tmp_path / "out.mcap"
    with pytest.raises(Ros2FormatError) as caught:
        convert_recording(bag, out)
    assert message in str(caught.value)
    assert str(bag) in str(caught.value)                  # names the file
    assert isinstance(caught.value, VideoFormatError)     # the ingestion sensor's quarantine path catches it
    assert not out.exists() and not list(tmp_path.glob(".out.mcap.*"))   # nothing half-written is left


def test_truncated_bag_is_refused(tmp_path):
    bag = write_bag(tmp_path / "b.mcap")
    data = bag.read_bytes()
    bag.write_bytes(data[: len(data) // 2])
    with pytest.raises(RecordingFormatError, match="b.mcap: truncated MCAP file: no footer magic"):
        convert_recording(bag, tmp_path / "o.mcap")


def test_sqlite_bag_is_refused(tmp_path):
    (tmp_path / "bag").mkdir()
    (tmp_path / "bag" / "bag_0.db3").write_bytes(b"SQLite format 3\x00")
    with pytest.raises(RecordingFormatError, match="sqlite3 storage"):
        convert_recording(tmp_path / "bag", tmp_path / "o.mcap")


def test_choose_topic_explicitly(tmp_path):
    bag = write_bag(tmp_path / "b.mcap", extra_depth_topic=True)
    result = convert_ros2(bag, tmp_path / "o.mcap", depth_topic="/camera/depth/image_rect_raw")
    assert result.depth_topic == "/camera/depth/image_rect_raw"
    with pytest.raises(Ros2FormatError, match="does not carry depth images"):
        convert_ros2(bag, tmp_path / "o2.mcap", depth_topic="/camera/color/image_raw")
