"""BundleSDF / FoundationPose-style recording folders -> DESIGN §4.1 demonstration MCAP.

Layout::

    rgb/<name>.png          colour (png or jpg), one per frame
    depth/<name>.png        uint16 millimetres, 0 = invalid, aligned to colour
    masks/<name>.png        optional: object mask (0 / 255) or instance ids; may cover only some frames
                            (FoundationPose ships one for the first frame)
    cam_K.txt               3x3 intrinsics, whitespace separated
    cam_in_world/<name>.txt optional camera poses, 4x4 row-major (`poses/` is accepted too)

Frames are matched by file stem and ordered naturally (numbers as numbers). The folder has no clock,
so stamps come from `fps`. Every file is checked before the first frame is written, so a bad folder
is refused with one error naming the file, and no output appears.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from vlmimic_pipeline.io.convert import (
    DepthUnitsCheck,
    RecordingFormatError,
    check_intrinsics,
)
from vlmimic_pipeline.io.mcap_video import DemoVideoWriter

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
POSE_FOLDERS = ("cam_in_world", "poses")
DEFAULT_FPS = 30.0
ORTHONORMAL_TOLERANCE = 1e-3


class FolderFormatError(RecordingFormatError):
    """A recording folder that breaks the BundleSDF layout (missing files, sizes, units, K)."""


@dataclass
class FolderConversion:
    path: Path
    frames: int
    masked_frames: int
    has_poses: bool
    median_depth_m: float
    mask_labels: dict[int, str]


def _natural_key(stem: str):
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", stem)]


def _images(folder: Path) -> dict[str, Path]:
    files = {}
    for file in folder.iterdir():
        if file.is_file() and file.suffix.lower() in IMAGE_SUFFIXES and not file.name.startswith("."):
            if file.stem in files:
                raise FolderFormatError(file, f"two images for frame {file.stem!r} in {folder.name}/")
            files[file.stem] = file
    return files


def read_intrinsics(path: Path) -> np.ndarray:
    try:
        values = [float(v) for v in path.read_text().split()]
    except ValueError as error:
        raise FolderFormatError(path, f"cam_K.txt must hold 9 numbers ({error})") from None
    if len(values) != 9:
        raise FolderFormatError(path, f"cam_K.txt must hold 9 numbers (3x3), found {len(values)}")
    return np.array(values).reshape(3, 3)


def read_pose(path: Path) -> np.ndarray:
    try:
        values = [float(v) for v in path.read_text().split()]
    except ValueError as error:
        raise FolderFormatError(path, f"a camera pose must be 16 numbers (4x4) ({error})") from None
    if len(values) != 16:
        raise FolderFormatError(path, f"a camera pose must be 16 numbers (4x4), found {len(values)}")
    T = np.array(values).reshape(4, 4)
    R = T[:3, :3]
    if (not np.all(np.isfinite(T)) or not np.allclose(T[3], [0, 0, 0, 1])
            or not np.allclose(R @ R.T, np.eye(3), atol=ORTHONORMAL_TOLERANCE) or np.linalg.det(R) <= 0):
        raise FolderFormatError(path, "camera pose is not a rigid transform (rotation not orthonormal or last row "
                                      "not 0 0 0 1)")
    return T


def _read(path: Path, flags: int) -> np.ndarray:
    image = cv2.imread(str(path), flags)
    if image is None:
        raise FolderFormatError(path, "image does not decode")
    return image


def read_color(path: Path) -> np.ndarray:
    image = _read(path, cv2.IMREAD_UNCHANGED)
    if image.dtype != np.uint8:
        raise FolderFormatError(path, f"colour image must be 8-bit, got {image.dtype}")
    if image.ndim == 2:
        return np.repeat(image[:, :, None], 3, axis=2)
    if image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2RGB)
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def read_depth(path: Path) -> np.ndarray:
    """Metres from a uint16 millimetre PNG."""
    image = _read(path, cv2.IMREAD_UNCHANGED)
    if image.ndim != 2 or image.dtype != np.uint16:
        shape = f"{image.shape[2]}-channel " if image.ndim == 3 else ""
        raise FolderFormatError(path, f"depth must be a single-channel uint16 PNG in millimetres, got a {shape}"
                                      f"{image.dtype} image")
    return image.astype(np.float32) / np.float32(1000.0)


def read_mask(path: Path) -> np.ndarray:
    """uint16 instance ids: a binary mask (0/1 or 0/255) becomes id 1, other values are kept as ids."""
    image = _read(path, cv2.IMREAD_UNCHANGED)
    if image.ndim == 3:
        image = image[:, :, :3].max(axis=2)   # a colour-coded binary mask
    values = np.unique(image)
    if set(values.tolist()) <= {0, 1, 255}:
        return (image > 0).astype(np.uint16)
    return image.astype(np.uint16)


def _pose_folder(path: Path) -> Path | None:
    for name in POSE_FOLDERS:
        if (path / name).is_dir() and any((path / name).glob("*.txt")):
            return path / name
    return None


def convert_folder(path, out_path, *, fps: float = DEFAULT_FPS, mask_label: str = "object",
                   color_format: str | None = None) -> FolderConversion:
    """Convert a BundleSDF-style folder; `mask_label` names the masked object (instance id 1)."""
    path, out_path = Path(path), Path(out_path)
    if not path.is_dir():
        raise FolderFormatError(path, "not a folder")
    for name in ("rgb", "depth"):
        if not (path / name).is_dir():
            raise FolderFormatError(path, f"no {name}/ folder")
    if not (path / "cam_K.txt").is_file():
        raise FolderFormatError(path, "no cam_K.txt (3x3 intrinsics)")
    if fps <= 0:
        raise FolderFormatError(path, f"fps must be positive, got {fps}")
    colors, depths = _images(path / "rgb"), _images(path / "depth")
    if not colors:
        raise FolderFormatError(path / "rgb", "no images")
    if set(colors) != set(depths):
        only_rgb = sorted(set(colors) - set(depths), key=_natural_key)
        only_depth = sorted(set(depths) - set(colors), key=_natural_key)
        first = (f"rgb/{only_rgb[0]} has no depth" if only_rgb else f"depth/{only_depth[0]} has no colour")
        raise FolderFormatError(path, f"frame counts do not match: {len(colors)} in rgb/, {len(depths)} in depth/ "
                                      f"({first})")
    stems = sorted(colors, key=_natural_key)
    masks = _images(path / "masks") if (path / "masks").is_dir() else {}
    stray = sorted(set(masks) - set(colors), key=_natural_key)
    if stray:
        raise FolderFormatError(masks[stray[0]], "mask for a frame that has no colour image")
    pose_folder = _pose_folder(path)
    poses = None
    if pose_folder is not None:
        files = {p.stem: p for p in pose_folder.glob("*.txt")}
        missing = [s for s in stems if s not in files]
        if missing:
            raise FolderFormatError(pose_folder, f"{len(missing)} frame(s) have no camera pose (first: {missing[0]}.txt)")
        poses = {s: read_pose(files[s]) for s in stems}

    # Pass 1: every image decodes, with one size and plausible depth, before anything is written.
    first = read_color(colors[stems[0]])
    height, width = first.shape[:2]
    K = check_intrinsics(path / "cam_K.txt", read_intrinsics(path / "cam_K.txt"), width, height, FolderFormatError)
    units = DepthUnitsCheck(path / "depth", "mm", FolderFormatError)
    mask_ids: set[int] = set()
    for stem in stems:
        for kind, file in (("colour", colors[stem]), ("depth", depths[stem])) + (
                (("mask", masks[stem]),) if stem in masks else ()):
            image = read_color(file) if kind == "colour" else read_depth(file) if kind == "depth" else read_mask(file)
            if image.shape[:2] != (height, width):
                raise FolderFormatError(file, f"{kind} image is {image.shape[1]}x{image.shape[0]}, the first colour "
                                              f"image is {width}x{height}")
            if kind == "depth":
                units.add(image)
            elif kind == "mask":
                mask_ids.update(int(v) for v in np.unique(image) if v)
    median = units.check()
    labels = {1: mask_label} if mask_ids == {1} else {i: f"{mask_label}_{i}" for i in sorted(mask_ids)}

    if color_format is None:
        color_format = "jpeg" if colors[stems[0]].suffix.lower() in (".jpg", ".jpeg") else "png"
    period_ns = 1e9 / fps
    with DemoVideoWriter(out_path, width=width, height=height, K=K, fps=fps, source=f"folder:{path.name}",
                         color_format=color_format) as writer:
        for index, stem in enumerate(stems):
            instances = read_mask(masks[stem]) if stem in masks else None
            writer.add_frame(round(index * period_ns), read_color(colors[stem]), read_depth(depths[stem]),
                             None if poses is None else poses[stem], instances=instances)
        if labels:
            writer.set_instance_labels(labels)
    return FolderConversion(out_path, len(stems), sum(s in masks for s in stems), poses is not None, median, labels)
