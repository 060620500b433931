"""Tiny ROS 2 bags (MCAP storage, ros2msg schemas, CDR) built in the test, as a RealSense would record them."""

from __future__ import annotations

import struct
from pathlib import Path

import cv2
import numpy as np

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


def info_msg(stamp, k=K, width=W, height=H, d=(0.0,) * 5) -> dict:
    return {"header": header(stamp, "camera_color_optical_frame"), "height": height, "width": width,
            "distortion_model": "plumb_bob", "d": list(d), "k": list(k), "r": [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0],
            "p": list(k[:3]) + [0.0] + list(k[3:6]) + [0.0] + list(k[6:]) + [0.0], "binning_x": 0, "binning_y": 0,
            "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False}}


def write_bag(path: Path, *, color="rgb8", depth="16UC1", frames=FRAMES, depth_offset_ns=2_000_000,
              info=True, info_kwargs=None, depth_scale=1.0, depth_size=None, extra_depth_topic=False,
              color_stamps=None) -> Path:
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
                ok, data = cv2.imencode(f".{'jpg' if color == 'jpeg' else 'png'}", rgb[:, :, ::-1])
                message = {"header": header(stamp, "color"), "format": f"rgb8; {color} compressed bgr8",
                           "data": data.tobytes()}
                writer.write_message("/camera/color/image_raw/compressed", compressed_schema, message, log_time=stamp)
            else:
                array = rgb[:, :, ::-1] if color == "bgr8" else rgb
                writer.write_message("/camera/color/image_raw", image_schema, image_msg(stamp, "color", array, color),
                                     log_time=stamp)
            dstamp = stamp + depth_offset_ns
            if depth_size is not None:
                depth_m = cv2.resize(depth_m, depth_size, interpolation=cv2.INTER_NEAREST)
            depth_mm = np.round(depth_m * 1000 * depth_scale).astype(np.uint16)
            if depth == "32FC1":
                message = image_msg(dstamp, "depth", (depth_m * depth_scale).astype(np.float32), "32FC1")
            elif depth == "compressedDepth":
                message = compressed_depth_msg(dstamp, depth_mm)
            elif depth == "mono16be":
                message = image_msg(dstamp, "depth", depth_mm, "mono16", bigendian=True)
            else:
                message = image_msg(dstamp, "depth", depth_mm, depth)
            schema = compressed_schema if depth == "compressedDepth" else image_schema
            topic = "/camera/aligned_depth_to_color/image_raw" + ("/compressedDepth" if depth == "compressedDepth" else "")
            writer.write_message(topic, schema, message, log_time=dstamp)
            if extra_depth_topic:
                writer.write_message("/camera/depth/image_rect_raw", image_schema,
                                     image_msg(dstamp, "depth", depth_mm, "16UC1"), log_time=dstamp)
        writer.finish()
    return path
