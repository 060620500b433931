"""Where the static assets live, and the tiny library of scene objects."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pybullet_data

# The repository's assets/ folder: vlmimic_pipeline/sim/objects.py -> ../../assets
ASSETS_DIR = Path(__file__).resolve().parents[2] / "assets"
URDF_DIR = ASSETS_DIR / "urdf"


def asset_path(name: str) -> Path:
    """Path of an asset by file name (``"block.urdf"``) or relative path (``"urdf/block.urdf"``)."""
    for candidate in (ASSETS_DIR / name, URDF_DIR / name):
        if candidate.exists():
            return candidate
    raise FileNotFoundError(f"asset {name!r} not found under {ASSETS_DIR}")


def pybullet_data_path(name: str) -> Path:
    return Path(pybullet_data.getDataPath()) / name


@dataclass(frozen=True)
class ObjectSpec:
    """How to load one object: a label for segmentation, a URDF path and load options."""

    label: str
    urdf: str
    scale: float = 1.0
    rgba: tuple[float, float, float, float] | None = None
    fixed: bool = False

    @property
    def path(self) -> Path:
        path = Path(self.urdf)
        return path if path.is_absolute() else asset_path(self.urdf)


OBJECTS: dict[str, ObjectSpec] = {
    "block": ObjectSpec("block", "urdf/block.urdf"),
    "plate": ObjectSpec("plate", "urdf/plate.urdf"),
    "cabinet": ObjectSpec("cabinet", "urdf/cabinet_drawer.urdf", fixed=True),
    "gripper": ObjectSpec("gripper", "urdf/floating_gripper.urdf", fixed=True),
}

BLOCK_SIZE_M = 0.045
PLATE_RADIUS_M = 0.09
PLATE_HEIGHT_M = 0.015
DRAWER_TRAVEL_M = 0.18
