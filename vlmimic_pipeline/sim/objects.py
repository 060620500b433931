"""Where the static assets live, and the tiny library of scene objects."""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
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


# -- object pools: any URDF folder (e.g. the YCB models) as unseen instances and distractors -------

@dataclass(frozen=True)
class PoolObject:
    """One URDF of an object pool; ``name`` is its folder (or file stem). A model whose texture image is
    missing is tinted with its real object's colour where POOL_TINTS knows it (``colour``).

    ``extents`` is the size (m) of its visual mesh along the URDF base axes, ``bounds_min`` the mesh's
    lowest corner in the base frame: loaded at z = -bounds_min[2] it rests on the table.
    """

    name: str
    urdf: Path
    extents: tuple[float, float, float]
    bounds_min: tuple[float, float, float]
    colour: str | None = None      # a PALETTE name it is tinted with: its texture is missing (POOL_TINTS)

    @property
    def rgba(self) -> tuple[float, float, float, float] | None:
        from vlmimic_pipeline.sim.tasks._tabletop import PALETTE

        return None if self.colour is None else PALETTE[self.colour]

    @property
    def instruction_words(self) -> str:
        """What an instruction calls it: its colour, where tinted, and its name ("red tomato soup can")."""
        return f"{self.colour} {self.phrase}" if self.colour else self.phrase

    @property
    def phrase(self) -> str:
        """What an instruction calls it: its name's words, less a leading one naming its pool's folder
        ("YcbTomatoSoupCan" of pool "ycb" -> "tomato soup can")."""
        words = [w.lower() for w in re.findall(r"[A-Z]+(?![a-z])|[A-Z]?[a-z]+|\d+", self.name)]
        folder = self.urdf.parent.parent if self.urdf.parent.name == self.name else self.urdf.parent
        return " ".join(words[1:] if len(words) > 1 and words[0] == folder.name.lower() else words)


POOL_TINTS = ASSETS_DIR / "pool_tints.json"


def _texture_missing(urdf: Path) -> bool:
    """Whether a visual mesh's material names a texture image that is not there (it renders untextured)."""
    import xml.etree.ElementTree as ElementTree

    for mesh in ElementTree.parse(urdf).getroot().iter("mesh"):
        material = (urdf.parent / mesh.get("filename")).with_suffix(".mtl")
        if not material.is_file():
            continue
        for line in material.read_text(errors="replace").splitlines():
            if line.strip().startswith("map_Kd") and not (material.parent / line.split(maxsplit=1)[-1].strip()).is_file():
                return True
    return False


def _urdf_mesh_bounds(urdf: Path) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of the union of a single-link URDF's visual meshes (scale and origin applied)."""
    import xml.etree.ElementTree as ElementTree

    import trimesh

    root = ElementTree.parse(urdf).getroot()
    corners = []
    for visual in root.iter("visual"):
        mesh = visual.find("geometry/mesh")
        if mesh is None:
            continue
        loaded = trimesh.load(urdf.parent / mesh.get("filename"), force="mesh")
        scale = np.array([float(v) for v in (mesh.get("scale") or "1 1 1").split()])
        origin = visual.find("origin")
        offset = np.array([float(v) for v in origin.get("xyz", "0 0 0").split()]) if origin is not None else 0.0
        corners.append(loaded.bounds * scale + offset)
    if not corners:
        raise ValueError(f"{urdf}: no visual mesh to measure (object pools take mesh URDFs)")
    stacked = np.concatenate(corners)
    return stacked.min(axis=0), stacked.max(axis=0)


def load_object_pool(folder) -> list[PoolObject]:
    """Every URDF under ``folder`` (``*/model.urdf`` or ``*.urdf``), sorted by name for reproducibility."""
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"object pool {folder} is not a directory")
    urdfs = sorted(set(folder.glob("*/*.urdf")) | set(folder.glob("*.urdf")))
    if not urdfs:
        raise ValueError(f"object pool {folder} holds no URDF files (looked for */*.urdf and *.urdf)")
    tints = json.loads(POOL_TINTS.read_text())["colours"]
    objects = []
    for urdf in urdfs:
        lo, hi = _urdf_mesh_bounds(urdf)
        name = urdf.parent.name if urdf.parent != folder else urdf.stem
        colour = tints.get(name) if _texture_missing(urdf) else None
        objects.append(PoolObject(name=name, urdf=urdf.resolve(), extents=tuple(float(v) for v in hi - lo),
                                  bounds_min=tuple(float(v) for v in lo), colour=colour))
    return objects


def pool_object_pose(obj: PoolObject, xy, yaw: float) -> list[float]:
    """pose7 that rests ``obj`` on the table with its mesh's footprint centred at ``xy``, turned by ``yaw``."""
    from scipy.spatial.transform import Rotation

    lo, hi = np.asarray(obj.bounds_min), np.asarray(obj.bounds_min) + np.asarray(obj.extents)
    centre = Rotation.from_euler("z", yaw).apply([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, 0.0])
    return [float(xy[0] - centre[0]), float(xy[1] - centre[1]), float(-lo[2] + 0.001),
            *Rotation.from_euler("z", yaw).as_quat().tolist()]


def pick_pool_objects(pool: list[PoolObject], rng, count: int, max_footprint_m: float = 0.2,
                      exclude_urdfs=()) -> list[PoolObject]:
    """``count`` distinct pool objects whose footprint fits ``max_footprint_m`` (fewer if the pool is small),
    none of them one of ``exclude_urdfs`` (models the scene already holds). The excluded are passed over
    in one draw of the order, so a scene that holds none of them is drawn as it would be without."""
    fitting = [o for o in pool if max(o.extents[:2]) <= max_footprint_m]
    order = rng.permutation(len(fitting))
    excluded = {str(path) for path in exclude_urdfs}
    return [fitting[i] for i in order if str(fitting[i].urdf) not in excluded][:count]
