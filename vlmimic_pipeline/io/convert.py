"""Ingestion of foreign recordings: ROS 2 bags and BundleSDF/FoundationPose folders -> DESIGN §4.1 MCAP.

`convert_recording` detects what it was given and returns the path of a demonstration MCAP; a file
that already is one is passed through byte for byte (so its partition key does not change). The
checks shared by the converters (intrinsics, depth units) live here too, so both formats refuse the
same mistakes with the same words.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from vlmimic_pipeline.io.mcap_video import MCAP_MAGIC, VideoFormatError

log = logging.getLogger(__name__)

KIND_DEMO = "demo"        # already DESIGN §4.1
KIND_ROS2 = "ros2"        # rosbag2, MCAP storage, ros2msg schemas, CDR messages
KIND_FOLDER = "folder"    # rgb/, depth/, [masks/], cam_K.txt

# Plausible scene depth for a hand-held or tabletop RGB-D camera: a median outside this range means
# the units are wrong (metres stored as millimetres or the reverse), not an odd scene.
MIN_MEDIAN_DEPTH_M = 0.05
MAX_MEDIAN_DEPTH_M = 20.0


class RecordingFormatError(VideoFormatError):
    """A foreign recording (ROS 2 bag, image folder) that cannot be converted; names file and problem."""


def check_intrinsics(path, K, width: int, height: int, error=RecordingFormatError) -> np.ndarray:
    """A 3x3 pinhole K with positive focal lengths and the principal point inside the image."""
    try:
        K = np.asarray(K, dtype=np.float64).reshape(3, 3)
    except (ValueError, TypeError) as cause:
        raise error(path, f"camera matrix K must have 9 numbers ({cause})") from None
    if not np.all(np.isfinite(K)):
        raise error(path, "camera matrix K has non-finite values")
    if not np.allclose(K[2], [0.0, 0.0, 1.0]) or K[1, 0] != 0.0 or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise error(path, f"camera matrix K is not a pinhole intrinsic matrix "
                          f"(need fx, fy > 0 and last row 0 0 1): {K.reshape(-1).tolist()}")
    if not (0 < K[0, 2] < width and 0 < K[1, 2] < height):
        raise error(path, f"principal point ({K[0, 2]:g}, {K[1, 2]:g}) lies outside the {width}x{height} image")
    return K


class DepthUnitsCheck:
    """Collects the median valid depth of each frame; `check` refuses implausible units at the end."""

    def __init__(self, path, unit: str, error=RecordingFormatError):
        self.path, self.unit, self.error = path, unit, error
        self.medians: list[float] = []

    def add(self, depth_m: np.ndarray) -> None:
        valid = depth_m[np.isfinite(depth_m) & (depth_m > 0)]
        if valid.size:
            self.medians.append(float(np.median(valid)))

    def check(self) -> float:
        if not self.medians:
            raise self.error(self.path, "every depth image is empty (no valid pixel)")
        median = float(np.median(self.medians))
        if not MIN_MEDIAN_DEPTH_M <= median <= MAX_MEDIAN_DEPTH_M:
            hint = ("values look like metres stored as integers" if median < MIN_MEDIAN_DEPTH_M and self.unit == "mm"
                    else "values look like millimetres" if median > MAX_MEDIAN_DEPTH_M and self.unit == "m"
                    else "wrong depth units or not a depth image")
            raise self.error(self.path, f"implausible depth: median {median:.4g} m read as {self.unit} "
                                        f"(expected {MIN_MEDIAN_DEPTH_M}..{MAX_MEDIAN_DEPTH_M} m; {hint})")
        return median


# ----------------------------------------------------------------------------------------------
# detection


def _mcap_summary(path: Path):
    from mcap.reader import make_reader

    with open(path, "rb") as stream:
        return make_reader(stream).get_summary()


def recording_kind(path) -> str:
    """`demo`, `ros2` or `folder`; raises RecordingFormatError for anything else."""
    path = Path(path)
    if path.is_dir():
        if (path / "rgb").is_dir() or (path / "depth").is_dir() or (path / "cam_K.txt").is_file():
            return KIND_FOLDER
        if list(path.glob("*.mcap")):
            return KIND_ROS2   # a rosbag2 folder: metadata.yaml beside one or more MCAP files
        if list(path.glob("*.db3")):
            raise RecordingFormatError(path, "ROS 2 bag in sqlite3 storage; convert it to MCAP first "
                                             "(ros2 bag convert with storage_id: mcap)")
        raise RecordingFormatError(path, "folder is neither a BundleSDF-style recording (rgb/, depth/, cam_K.txt) "
                                         "nor a ROS 2 bag (*.mcap)")
    if not path.is_file():
        raise RecordingFormatError(path, "no such file or folder")
    if path.suffix == ".db3":
        raise RecordingFormatError(path, "ROS 2 bag in sqlite3 storage; convert it to MCAP first")
    size = path.stat().st_size
    with open(path, "rb") as stream:
        if stream.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise RecordingFormatError(path, "not an MCAP file (bad magic at start)")
        stream.seek(max(size - len(MCAP_MAGIC), 0))
        if size < 2 * len(MCAP_MAGIC) or stream.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise RecordingFormatError(path, f"truncated MCAP file: no footer magic at the end ({size} bytes); was the "
                                             "recorder killed? (`mcap recover` can rebuild it)")
    try:
        summary = _mcap_summary(path)
    except Exception as error:
        raise RecordingFormatError(path, f"unreadable MCAP ({type(error).__name__}: {error})") from error
    if summary is None:
        raise RecordingFormatError(path, "MCAP has no summary section; was the recorder killed? "
                                         "(`mcap recover` can rebuild it)")
    encodings = {channel.message_encoding for channel in summary.channels.values()}
    if "cdr" in encodings:
        return KIND_ROS2
    # Anything else that is MCAP is taken for §4.1; DemoVideo then says precisely what is missing.
    return KIND_DEMO


def convert_recording(path, out_path, **options) -> Path:
    """A DESIGN §4.1 demonstration MCAP at `out_path` made from `path` (or `path` itself if it is one
    and `out_path` is the same file). `options` go to the converter (topics, fps, colour format...)."""
    from vlmimic_pipeline.io.mcap_video import DemoVideo

    path, out_path = Path(path), Path(out_path)
    kind = recording_kind(path)
    if kind == KIND_DEMO:
        if options:
            raise TypeError(f"options {sorted(options)} do not apply to a demonstration MCAP")
        DemoVideo(path)   # validate before copying: a bad file is refused under its own name
        if out_path.resolve() == path.resolve():
            return path
        from vlmimic_pipeline.io.artifacts import atomic_copy

        return atomic_copy(path, out_path)
    if kind == KIND_ROS2:
        from vlmimic_pipeline.io.ros2 import convert_ros2

        result = convert_ros2(path, out_path, **options)
    else:
        from vlmimic_pipeline.io.folder_video import convert_folder

        result = convert_folder(path, out_path, **options)
    log.info("converted %s (%s) -> %s: %d frames", path, kind, result.path, result.frames)
    return result.path


# ----------------------------------------------------------------------------------------------
# ingestion helpers (used by the ingestion sensor, `vlmimic run` and `vlmimic ground`)


def _is_recording_folder(folder: Path) -> bool:
    return (folder / "metadata.yaml").is_file() or ((folder / "rgb").is_dir() and (folder / "depth").is_dir())


def find_recordings(roots) -> list[Path]:
    """Every recording under the given folders (or the paths themselves), sorted: *.mcap files,
    rosbag2 folders (metadata.yaml) and BundleSDF folders (rgb/ + depth/), a folder counting once.
    Hidden entries (names starting with '.') are skipped: conversions and originals are kept there."""
    found: list[Path] = []

    def walk(folder: Path) -> None:
        for entry in sorted(folder.iterdir()):
            if entry.name.startswith("."):
                continue
            if entry.is_dir():
                if _is_recording_folder(entry):
                    found.append(entry)
                else:
                    walk(entry)
            elif entry.suffix == ".mcap" and entry.is_file():
                found.append(entry)

    for root in map(Path, roots):
        if (root.is_file() and root.suffix == ".mcap") or (root.is_dir() and _is_recording_folder(root)):
            found.append(root)
        elif root.is_dir():
            walk(root)
    return sorted(set(found))


def ingest_recording(path, converted_dir) -> Path:
    """The demonstration MCAP of a recording: the file itself when it already is one, else its
    conversion `<converted_dir>/<name>.mcap` (made once; an existing conversion is reused)."""
    path = Path(path)
    if recording_kind(path) == KIND_DEMO:
        return path
    name = path.name if path.is_dir() else path.stem
    target = Path(converted_dir) / f"{name}.mcap"
    if target.is_file() and target.stat().st_mtime >= _newest_mtime(path):
        return target
    return convert_recording(path, target)


def _newest_mtime(path: Path) -> float:
    if path.is_file():
        return path.stat().st_mtime
    return max((p.stat().st_mtime for p in path.rglob("*") if p.is_file()), default=path.stat().st_mtime)
