"""Shared pieces of the free-space, pick-and-place and pouring tasks.

Layout sampling with keep-out zones, distractors (built-in primitives or an object pool), pool objects
as the manipulated object, geometric checks on simulator state, and the lift-carry-place plan.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np
import pybullet as p
from scipy.spatial.transform import Rotation

from vlmimic_pipeline.geometry import invert, make_matrix, matrix_to_pose, pose_to_matrix
from vlmimic_pipeline.sim.objects import asset_path, load_object_pool, pick_pool_objects, pool_object_pose
from vlmimic_pipeline.sim.tasks.base import Waypoint, offset_pose
from vlmimic_pipeline.sim.world import World

OPEN_WIDTH_M = 0.075
# Reachable by the Panda (base at the origin) and in the fixed camera's view.
REACH_X = (0.30, 0.80)
REACH_Y = (-0.33, 0.33)
ROBOT_LABELS = ("gripper", "robot")
# Distinct from the table (0.72, 0.58, 0.42) and from one another.
PALETTE = {
    "red": (0.85, 0.12, 0.10, 1.0), "green": (0.15, 0.65, 0.25, 1.0), "blue": (0.20, 0.35, 0.90, 1.0),
    "yellow": (0.95, 0.85, 0.10, 1.0), "purple": (0.55, 0.25, 0.70, 1.0), "white": (0.95, 0.95, 0.95, 1.0),
    "black": (0.12, 0.12, 0.14, 1.0), "pink": (0.95, 0.45, 0.70, 1.0), "cyan": (0.10, 0.75, 0.85, 1.0),
}


def colour_of(rgba) -> str:
    """The PALETTE name of a colour a task painted an object with (what its instruction calls it)."""
    return next(name for name, value in PALETTE.items() if tuple(value) == tuple(rgba))


def yaw_quat(yaw: float) -> np.ndarray:
    return Rotation.from_euler("z", yaw).as_quat()


def yaw_of(pose7) -> float:
    return float(Rotation.from_quat(np.asarray(pose7)[3:7]).as_euler("zyx")[0])


def urdf_pose(world: World, body: int) -> np.ndarray:
    """World pose of a body's URDF base frame (PyBullet reports the centre-of-mass frame instead)."""
    info = p.getDynamicsInfo(body, -1, physicsClientId=world.client)
    T_urdf_com = make_matrix(Rotation.from_quat(info[4]).as_matrix(), info[3])
    return matrix_to_pose(pose_to_matrix(world.body_pose(body)) @ invert(T_urdf_com))


def box_corners(lo, hi) -> np.ndarray:
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


def corners_in_world(world: World, body: int, corners_urdf) -> np.ndarray:
    """The 8 corners of a box given in the body's URDF frame, in world coordinates, now."""
    T = pose_to_matrix(urdf_pose(world, body))
    return np.asarray(corners_urdf) @ T[:3, :3].T + T[:3, 3]


def still(world: World, body: int, linear: float = 0.03, angular: float = 0.3) -> tuple[bool, float, float]:
    v, w = (float(np.linalg.norm(x)) for x in world.body_velocity(body))
    return (v < linear and w < angular), v, w


def tilt_deg(world: World, body: int) -> float:
    """Angle between the body's z axis and the world's vertical."""
    z = pose_to_matrix(world.body_pose(body))[:3, 2]
    return float(np.degrees(np.arccos(np.clip(z[2], -1.0, 1.0))))


def robot_bodies(world: World) -> list[int]:
    """Bodies registered as the demonstrator's gripper or the evaluation robot."""
    labels = world.instance_labels()
    bodies = []
    for i in range(p.getNumBodies(physicsClientId=world.client)):
        body = p.getBodyUniqueId(i, physicsClientId=world.client)
        if labels.get(world.instance_of(body)) in ROBOT_LABELS:
            bodies.append(body)
    return bodies


def robot_distance(world: World, body: int, link: int = -1, search_m: float = 0.05) -> float:
    """Closest-points distance (m) from ``body``'s ``link`` to the gripper / robot; inf beyond ``search_m``."""
    best = np.inf
    for other in robot_bodies(world):
        points = p.getClosestPoints(body, other, search_m, linkIndexA=link, physicsClientId=world.client)
        for point in points:
            best = min(best, float(point[8]))
    return best


def touching(world: World, body_a: int, body_b: int, distance_m: float = 0.004) -> bool:
    return bool(p.getClosestPoints(body_a, body_b, distance_m, physicsClientId=world.client))


# -- layout ----------------------------------------------------------------------------------------

def segment_distance(point, a, b) -> float:
    point, a, b = (np.asarray(v, dtype=float)[:2] for v in (point, a, b))
    ab = b - a
    s = 0.0 if ab @ ab < 1e-12 else float(np.clip((point - a) @ ab / (ab @ ab), 0.0, 1.0))
    return float(np.linalg.norm(point - (a + s * ab)))


@dataclass
class Keepout:
    """Table regions a new object must stay clear of: discs (xy, r) and capsules (xy_a, xy_b, r)."""

    discs: list[tuple[np.ndarray, float]] = field(default_factory=list)
    capsules: list[tuple[np.ndarray, np.ndarray, float]] = field(default_factory=list)

    def add_disc(self, xy, radius: float) -> None:
        self.discs.append((np.asarray(xy, dtype=float)[:2], float(radius)))

    def add_path(self, xy_a, xy_b, radius: float) -> None:
        """The demonstrated path between two table points (what the held object sweeps)."""
        self.capsules.append((np.asarray(xy_a, dtype=float)[:2], np.asarray(xy_b, dtype=float)[:2], float(radius)))

    def clear(self, xy, radius: float) -> bool:
        return all(np.linalg.norm(np.asarray(xy)[:2] - c) >= r + radius for c, r in self.discs) and \
            all(segment_distance(xy, a, b) >= r + radius for a, b, r in self.capsules)


def sample_clear(rng: np.random.Generator, x_range, y_range, radius: float, keepout: Keepout,
                 tries: int = 400) -> np.ndarray | None:
    """A uniform xy in the box, at least ``radius`` clear of the keep-out; None if none was found."""
    for _ in range(tries):
        xy = rng.uniform([x_range[0], y_range[0]], [x_range[1], y_range[1]])
        if keepout.clear(xy, radius):
            return xy
    return None


@lru_cache(maxsize=8)
def _pool(folder: str) -> tuple:
    return tuple(load_object_pool(folder))


def cached_pool(object_pool) -> list:
    """``load_object_pool`` measured once per folder per process (measuring meshes takes ~0.1 s each)."""
    return list(_pool(str(Path(object_pool).resolve())))


# -- distractors -----------------------------------------------------------------------------------

# Built-in distractor primitives: label, URDF, footprint radius (m) at scale 1, centre height at scale 1.
_PRIMITIVES = (
    ("cube", "block.urdf", 0.032, 0.0225),
    ("bar", "block_bar.urdf", 0.062, 0.015),
    ("cylinder", "block_cylinder.urdf", 0.025, 0.03),
)


@dataclass
class Distractors:
    objects: dict[str, int] = field(default_factory=dict)
    urdfs: dict[str, str] = field(default_factory=dict)


def add_distractors(world: World, rng: np.random.Generator, keepout: Keepout, object_pool=None, *,
                    count: int | None = None, taken_labels=(), x_range=REACH_X, y_range=REACH_Y) -> Distractors:
    """1-3 distractors clear of ``keepout`` (each one then joins it), from ``object_pool`` or primitives.

    A distractor that finds no free spot is skipped rather than forced into the manipulation's way.
    Pool objects are labelled with their pool name lower-cased (e.g. "ycbbanana"). None is a copy of a
    pool model the scene already holds (the object the task moves): the instruction names that object
    by its model ("the red gelatin box"), and would then name two.
    """
    count = int(rng.integers(1, 4)) if count is None else count
    result = Distractors()
    if object_pool is not None:
        pool = cached_pool(object_pool)
        in_scene = [op["urdf"] for op in world.build_log if op["op"] == "load"]
        for obj in pick_pool_objects(pool, rng, count, max_footprint_m=0.2, exclude_urdfs=in_scene):
            label = obj.name.lower()
            if label in taken_labels:
                continue
            radius = 0.5 * float(np.hypot(*obj.extents[:2]))
            xy = sample_clear(rng, x_range, y_range, radius, keepout)
            if xy is None:
                continue
            body = world.load_object(label, obj.urdf, pool_object_pose(obj, xy, rng.uniform(-np.pi, np.pi)),
                                     rgba=obj.rgba)
            world.set_instance(body, label)
            keepout.add_disc(xy, radius)
            result.objects[label], result.urdfs[label] = body, str(obj.urdf)
        return result
    colours = list(PALETTE)
    for i in rng.permutation(len(_PRIMITIVES))[:count]:
        label, urdf, radius, height = _PRIMITIVES[i]
        if label in taken_labels:
            continue
        scale = float(rng.uniform(0.8, 1.2))
        xy = sample_clear(rng, x_range, y_range, radius * scale, keepout)
        if xy is None:
            continue
        path = asset_path(urdf)
        rgba = PALETTE[colours[int(rng.integers(len(colours)))]]
        body = world.load_object(label, path, [*xy, height * scale + 0.001, *yaw_quat(rng.uniform(-np.pi, np.pi))],
                                 scale=scale, rgba=rgba)
        world.set_instance(body, label)
        keepout.add_disc(xy, radius * scale)
        result.objects[label], result.urdfs[label] = body, str(path)
    return result


# -- a pool object as the manipulated object ------------------------------------------------------

@dataclass
class Graspable:
    """A free object grasped from above: its bounding box in its URDF frame and its closing axis."""

    body: int
    urdf: str
    corners: np.ndarray           # 8 x 3, URDF frame
    closing_axis: int             # 0 or 1: the URDF axis the fingers close along
    width: float                  # object extent along that axis (m)

    def centre_world(self, world: World) -> np.ndarray:
        return corners_in_world(world, self.body, self.corners).mean(axis=0)

    def bottom_z(self, world: World) -> float:
        return float(corners_in_world(world, self.body, self.corners)[:, 2].min())

    def height(self) -> float:
        return float(np.ptp(self.corners[:, 2]))


def pick_graspable_pool_object(object_pool, rng: np.random.Generator, max_width_m: float = 0.07,
                               max_height_m: float = 0.2):
    """A pool object with one horizontal extent the fingers can close across; None if the pool has none."""
    pool = cached_pool(object_pool)
    fitting = [o for o in pool if min(o.extents[:2]) <= max_width_m and o.extents[2] <= max_height_m]
    if not fitting:
        return None
    return fitting[int(rng.integers(len(fitting)))]


def load_pool_graspable(world: World, label: str, obj, xy, yaw: float) -> Graspable:
    body = world.load_object(label, obj.urdf, pool_object_pose(obj, xy, yaw), rgba=obj.rgba)
    world.set_instance(body, label)
    lo = np.asarray(obj.bounds_min)
    axis = int(np.argmin(obj.extents[:2]))
    return Graspable(body, str(obj.urdf), box_corners(lo, lo + np.asarray(obj.extents)), axis, float(obj.extents[axis]))


def graspable_from_box(body: int, urdf: str, size) -> Graspable:
    """A box-shaped built-in object centred on its URDF frame; the fingers close across its narrower side."""
    half = np.asarray(size, dtype=float) / 2
    axis = int(np.argmin(half[:2]))
    return Graspable(body, urdf, box_corners(-half, half), axis, float(2 * half[axis]))


# -- plans -----------------------------------------------------------------------------------------

def top_grasp(world: World, obj: Graspable, rng: np.random.Generator, *, depth_m: float | None = None) -> np.ndarray:
    """A TCP pose straight down (tilted a few degrees) over the object's top, closing along its grasp axis."""
    T = pose_to_matrix(urdf_pose(world, obj.body))
    closing = T[:3, obj.closing_axis].copy()
    closing[2] = 0.0
    closing /= np.linalg.norm(closing)
    closing_yaw = np.arctan2(closing[1], closing[0]) - np.pi / 2          # TCP +y along closing
    closing_yaw = (closing_yaw + np.pi / 2) % np.pi - np.pi / 2           # of the two, the one facing +x
    tilt = Rotation.from_euler("yx", [rng.uniform(-8, 8), rng.uniform(-4, 4)], degrees=True)
    R = (Rotation.from_euler("z", closing_yaw + rng.normal(0, np.radians(3))) * Rotation.from_euler("x", np.pi)
         * tilt).as_matrix()
    corners = corners_in_world(world, obj.body, obj.corners)
    top = corners[:, 2].max()
    centre = corners.mean(axis=0)
    depth = min(0.025, obj.height() / 2) if depth_m is None else depth_m
    along = R[:, 0] * rng.uniform(-0.006, 0.006)                           # along the jaw, off centre
    return matrix_to_pose(make_matrix(R, [centre[0] + along[0], centre[1] + along[1],
                                          top - depth + rng.uniform(0.0, 0.006)]))


def pick_and_place(world: World, rng: np.random.Generator, body: int, grasp, place_object_pose, *,
                   grip_width: float, attach: str, master: str, pace: float | None = None,
                   carry_height: float | None = None, release_drop_m: float = 0.0) -> list[Waypoint]:
    """start, pregrasp, grasp, close, lift, carry, lower, open, retreat: the object ends at ``place_object_pose``.

    ``place_object_pose`` is the held body's PyBullet (centre-of-mass) pose at release; ``carry_height``
    is the TCP height while carrying (default: a lift of 8-12 cm above the grasp).
    """
    pace = 1.0 / rng.uniform(0.8, 1.2) if pace is None else pace
    T_world_tcp = pose_to_matrix(grasp)
    approach = T_world_tcp[:3, 2]
    T_tcp_obj = invert(T_world_tcp) @ pose_to_matrix(world.body_pose(body))
    pregrasp = offset_pose(grasp, -approach * rng.uniform(0.10, 0.14))
    start = offset_pose(grasp, [rng.uniform(-0.18, -0.10), rng.uniform(-0.06, 0.06), rng.uniform(0.22, 0.28)])
    lift = rng.uniform(0.08, 0.12)
    place = matrix_to_pose(pose_to_matrix(place_object_pose) @ invert(T_tcp_obj))
    if carry_height is None:
        carry_height = max(grasp[2] + lift, place[2] + 0.06)
    lifted = np.array([*grasp[:2], carry_height, *grasp[3:7]])
    above_place = np.array([*place[:2], carry_height, *place[3:7]])
    retreat = offset_pose(place, -pose_to_matrix(place)[:3, 2] * rng.uniform(0.08, 0.12) + np.array([0, 0, 0.04]))
    carry = float(np.linalg.norm(above_place[:2] - lifted[:2]))
    return [
        Waypoint(start, OPEN_WIDTH_M, 0.0, name="start"),
        Waypoint(pregrasp, OPEN_WIDTH_M, 1.0 * pace, name="pregrasp"),
        Waypoint(grasp, OPEN_WIDTH_M, 0.7 * pace, name="grasp"),
        Waypoint(grasp, grip_width, 0.4 * pace, attach=attach, master=master, name="close"),
        Waypoint(lifted, grip_width, 0.7 * pace, attach=attach, name="lift"),
        Waypoint(above_place, grip_width, (0.6 + 2.5 * carry) * pace, attach=attach, name="carry"),
        Waypoint(place, grip_width, 0.7 * pace, attach=attach, name="lower"),
        Waypoint(place, OPEN_WIDTH_M, 0.3 * pace, attach=None, name="open"),
        Waypoint(retreat, OPEN_WIDTH_M, 0.6 * pace, name="retreat"),
    ]


def upright_place_pose(world: World, obj: Graspable, xy, bottom_z: float, turn: float, rng: np.random.Generator,
                       drop_m=(0.003, 0.006)) -> np.ndarray:
    """The held body's (centre-of-mass) pose that puts the object's footprint centre at ``xy``, turned by
    ``turn`` about z, its bottom a few mm above ``bottom_z``."""
    T_com = pose_to_matrix(world.body_pose(obj.body))
    corners = corners_in_world(world, obj.body, obj.corners)
    centre, bottom = corners.mean(axis=0), corners[:, 2].min()
    R_turn = Rotation.from_euler("z", turn).as_matrix()
    com_from_centre = R_turn @ (T_com[:3, 3] - np.array([centre[0], centre[1], bottom]))
    target = np.array([xy[0], xy[1], bottom_z + rng.uniform(*drop_m)]) + com_from_centre
    return matrix_to_pose(make_matrix(R_turn @ T_com[:3, :3], target))
