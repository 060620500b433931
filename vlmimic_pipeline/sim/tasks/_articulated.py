"""Shared pieces of the articulated tasks: unseen instances, distractors and hinged-part demonstrations."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from vlmimic_pipeline.geometry import make_matrix
from vlmimic_pipeline.sim.camera import Camera
from vlmimic_pipeline.sim.objects import (
    BLOCK_SIZE_M, OBJECTS, PLATE_RADIUS_M, asset_path, load_object_pool, pick_pool_objects, pool_object_pose,
)
from vlmimic_pipeline.sim.tasks.base import Scene, Task, Waypoint, frame_from_axes, offset_pose
from vlmimic_pipeline.sim.world import World

# Unseen instance colours: far from the table (0.72, 0.58, 0.42) and from the seen assets' colours.
UNSEEN_COLOURS = (
    (0.55, 0.16, 0.18, 1.0),    # dark red
    (0.22, 0.48, 0.28, 1.0),    # green
    (0.36, 0.30, 0.62, 1.0),    # violet
    (0.88, 0.88, 0.90, 1.0),    # off-white
    (0.18, 0.20, 0.24, 1.0),    # charcoal
    (0.12, 0.55, 0.60, 1.0),    # teal
)

# Where distractors may stand: on the table, in the camera's view, within the Panda's reach.
DISTRACTOR_X = (0.30, 0.90)
DISTRACTOR_Y = (-0.36, 0.45)
DISTRACTOR_GAP_M = 0.03          # clearance between a distractor's footprint and any keep-out region
_IMAGE_MARGIN_PX = 8


@lru_cache(maxsize=8)
def _cached_pool(folder: str) -> tuple:
    return tuple(load_object_pool(folder))


def _pool(folder) -> list:
    """The pool's objects, measured once per process (measuring reads every mesh, seconds per call)."""
    return list(_cached_pool(str(Path(folder).resolve())))


def pick_colour(rng: np.random.Generator) -> tuple[float, ...]:
    return UNSEEN_COLOURS[int(rng.integers(len(UNSEEN_COLOURS)))]


def yaw_quat(yaw: float) -> list[float]:
    return Rotation.from_euler("z", yaw).as_quat().tolist()


@dataclass(frozen=True)
class Keepout:
    """A rectangle ``lo..hi`` (xy, metres) in the frame ``T_world_frame``'s xy plane that distractors avoid."""

    T_world_frame: np.ndarray
    lo: tuple[float, float]
    hi: tuple[float, float]

    def overlaps(self, xy, radius: float) -> bool:
        local = np.linalg.inv(self.T_world_frame) @ np.array([xy[0], xy[1], self.T_world_frame[2, 3], 1.0])
        return bool(self.lo[0] - radius <= local[0] <= self.hi[0] + radius
                    and self.lo[1] - radius <= local[1] <= self.hi[1] + radius)


def keepout_in(pose_xy, yaw: float, lo, hi) -> Keepout:
    """A keep-out rectangle given in the frame of an object standing at ``pose_xy`` turned by ``yaw``."""
    return Keepout(make_matrix(Rotation.from_euler("z", yaw).as_matrix(), [pose_xy[0], pose_xy[1], 0.0]),
                   tuple(lo), tuple(hi))


def in_camera_view(point, camera: Camera | None = None, margin_px: float = _IMAGE_MARGIN_PX) -> bool:
    camera = camera or Camera()
    local = np.linalg.inv(camera.T_world_camera) @ np.array([*point, 1.0])
    if local[2] <= camera.near:
        return False
    u, v = (camera.K @ (local[:3] / local[2]))[:2]
    return bool(margin_px <= u <= camera.width - margin_px and margin_px <= v <= camera.height - margin_px)


# Built-in distractors (when no object pool is given): label, URDF, scale range, footprint radius at scale 1.
_PRIMITIVES = (
    ("block", OBJECTS["block"].path, (0.8, 1.2), BLOCK_SIZE_M * 0.71),
    ("plate", OBJECTS["plate"].path, (0.55, 0.8), PLATE_RADIUS_M),
    ("cube", OBJECTS["block"].path, (1.4, 1.7), BLOCK_SIZE_M * 0.71),
)


def add_distractors(world: World, rng: np.random.Generator, keepouts: list[Keepout], *, object_pool=None,
                    count: int | None = None, max_tries: int = 200) -> tuple[dict[str, int], dict[str, str]]:
    """Place 1-3 distractors on the table clear of ``keepouts`` and of each other, in the camera's view.

    With ``object_pool`` (a URDF folder) they are pool objects labelled by their lower-cased pool name,
    else built-in primitives. Returns (label -> body, label -> URDF path). A candidate that finds no
    free spot in ``max_tries`` samples is passed over for the next one, so fewer than ``count`` stand only
    when no candidate fits.
    """
    count = int(rng.integers(1, 4)) if count is None else count
    # Candidates in a random order; one that finds no free spot gives its turn to the next (smaller ones fit
    # where large ones do not), until ``count`` stand on the table.
    if object_pool is not None:
        pool = _pool(object_pool)
        candidates = [(o.name.lower(), o, 0.5 * float(np.hypot(*o.extents[:2])))
                      for o in pick_pool_objects(pool, rng, len(pool), max_footprint_m=0.17)]
    else:
        candidates = []
        for i in rng.permutation(len(_PRIMITIVES)):
            label, path, (lo, hi), radius = _PRIMITIVES[i]
            scale = float(rng.uniform(lo, hi))
            candidates.append((label, (path, scale), radius * scale))
    bodies, urdfs, placed = {}, {}, []
    for label, item, radius in candidates:
        if len(bodies) == count:
            break
        for _ in range(max_tries):
            xy = rng.uniform([DISTRACTOR_X[0], DISTRACTOR_Y[0]], [DISTRACTOR_X[1], DISTRACTOR_Y[1]])
            yaw = float(rng.uniform(-np.pi, np.pi))
            if any(k.overlaps(xy, radius + DISTRACTOR_GAP_M) for k in keepouts):
                continue
            if any(np.linalg.norm(xy - other) < radius + r + DISTRACTOR_GAP_M for other, r in placed):
                continue
            if not all(in_camera_view([xy[0] + dx, xy[1] + dy, 0.0]) for dx, dy in
                       ((radius, 0), (-radius, 0), (0, radius), (0, -radius))):
                continue
            break
        else:
            continue
        if object_pool is not None:
            body = world.load_object(label, item.urdf, pool_object_pose(item, xy, yaw), rgba=item.rgba)
            urdfs[label] = str(item.urdf)
        else:
            path, scale = item
            half_height = {"plate": 0.0075}.get(label, BLOCK_SIZE_M / 2) * scale
            body = world.load_object(label, path, [xy[0], xy[1], half_height, *yaw_quat(yaw)], scale=scale,
                                     rgba=pick_colour(rng))
            urdfs[label] = str(path)
        world.set_instance(body, label)
        bodies[label] = body
        placed.append((xy, radius))
    return bodies, urdfs


# -- hinged parts --------------------------------------------------------------------------------

def rotate_about(pose7, pivot, axis, angle: float) -> np.ndarray:
    """``pose7`` carried rigidly by a rotation of ``angle`` about the line through ``pivot`` along ``axis``."""
    turn = Rotation.from_rotvec(np.asarray(axis, dtype=float) / np.linalg.norm(axis) * angle)
    pose7 = np.asarray(pose7, dtype=float)
    pivot = np.asarray(pivot, dtype=float)
    return np.concatenate([pivot + turn.apply(pose7[:3] - pivot), (turn * Rotation.from_quat(pose7[3:7])).as_quat()])


def hinge_of(world: World, body: int, link: str, local_axis) -> tuple[np.ndarray, np.ndarray]:
    """Pivot (the part's link origin, on the hinge line) and world hinge axis of a revolute part."""
    pose = world.link_pose(body, link)
    return pose[:3].copy(), Rotation.from_quat(pose[3:7]).apply(np.asarray(local_axis, dtype=float))


def hinged_demonstration(rng: np.random.Generator, *, grasp: np.ndarray, pivot, axis, open_angle: float,
                         part: str, master: str, grip_width: float, open_width: float,
                         start_offset, arc_time_s: float) -> list[Waypoint]:
    """Approach, grasp a hinged part's handle, swing it open by ``open_angle`` about the hinge, let go.

    The swing is 2-3 legs with uneven angle splits and pace (the demonstrator keeps the TCP on the
    hinge circle between them); after the release the gripper backs off along its rotated approach.
    """
    pace = 1.0 / rng.uniform(0.8, 1.2)
    approach = Rotation.from_quat(grasp[3:7]).apply([0.0, 0.0, 1.0])
    pregrasp = offset_pose(grasp, -approach * rng.uniform(0.08, 0.11))
    start = offset_pose(grasp, -approach * rng.uniform(0.20, 0.26) + np.asarray(start_offset, dtype=float))
    legs = int(rng.integers(2, 4))
    splits = np.sort(rng.uniform(0.25, 0.85, size=legs - 1))
    angles = [*(open_angle * splits), open_angle]
    plan = [
        Waypoint(start, open_width, 0.0, name="start"),
        Waypoint(pregrasp, open_width, 1.2 * pace, name="pregrasp"),
        Waypoint(grasp, open_width, 0.7 * pace, name="grasp"),
        Waypoint(grasp, grip_width, 0.4 * pace, attach=part, master=master, name="close"),
    ]
    previous = 0.0
    for i, angle in enumerate(angles):
        share = (angle - previous) / open_angle
        plan.append(Waypoint(rotate_about(grasp, pivot, axis, angle), grip_width,
                             max(0.35, arc_time_s * share * rng.uniform(0.9, 1.1)) * pace, attach=part,
                             name=f"swing_{i}"))
        previous = angle
    opened = plan[-1].pose
    opened_approach = Rotation.from_quat(opened[3:7]).apply([0.0, 0.0, 1.0])
    backed_off = offset_pose(opened, -opened_approach * rng.uniform(0.07, 0.10))
    retreat = offset_pose(backed_off, [rng.uniform(-0.06, -0.02), 0.0, rng.uniform(0.04, 0.07)])
    plan += [
        Waypoint(opened, open_width, 0.3 * pace, attach=None, name="open"),
        Waypoint(backed_off, open_width, 0.6 * pace, name="back_off"),
        Waypoint(retreat, open_width, 0.5 * pace, name="retreat"),
    ]
    return plan


def angle_failure(part: str, angle: float, needed: float) -> str:
    return (f"the {part} is open {np.degrees(angle):.1f} deg, below the {np.degrees(needed):.0f} deg "
            f"the task needs")


def front_grasp(rng: np.random.Generator, *, handle_pose, into, closing, along, along_range: float,
                yaw_deg: float, pitch_deg: tuple[float, float], depth_range=(-0.004, 0.003)) -> np.ndarray:
    """TCP pose that grasps a handle from the front: approach ``into`` turned by a random yaw and pitch
    (positive pitch = from above), fingers closing along ``closing``, the grasp point slid along the
    handle by up to ``along_range`` and pushed in or out by ``depth_range``.
    """
    into = np.asarray(into, dtype=float)
    side = np.cross([0.0, 0.0, 1.0], into)
    side /= np.linalg.norm(side)
    turn = Rotation.from_rotvec([0.0, 0.0, np.radians(rng.uniform(-yaw_deg, yaw_deg))]) \
        * Rotation.from_rotvec(side * np.radians(rng.uniform(*pitch_deg)))
    approach = turn.apply(into)
    point = np.asarray(handle_pose[:3], dtype=float) + np.asarray(along, dtype=float) * rng.uniform(-along_range, along_range) \
        + approach * rng.uniform(*depth_range)
    return frame_from_axes(approach, closing, point)


class HingedPartTask(Task):
    """A fixed body with one hinged part (lid, seat, door) opened by a handle: the shared scene and success.

    Subclasses name the URDF, the body and part labels (the part's link is ``part``, its handle
    ``<part>_handle``, its joint ``<part>_joint``), the layout per environment, the success angle, the
    keep-out box of the swing (body frame, scale 1) and the handle's grip width; they write the plan.
    """

    urdf: str = ""
    body: str = ""
    part: str = ""
    part_name: str = ""                 # how failure reasons name the part (default: ``part``)
    layout: dict = {}
    success_angle: float = 0.0          # rad
    keepout: tuple = ((0.0, 0.0), (0.0, 0.0))
    grip_param: str = "tab_m"           # the Scene.params key of the handle's (scaled) width
    grip_m: float = 0.0
    environments = ("seen", "unseen")

    def build(self, world: World, rng: np.random.Generator, env: str = "seen", *, object_pool=None) -> Scene:
        self.check_env(env)
        layout = self.layout[env]
        x, y = rng.uniform(*layout["x"]), rng.uniform(*layout["y"])
        yaw = np.radians(rng.uniform(-layout["yaw_deg"], layout["yaw_deg"]))
        scale = float(rng.uniform(*layout["scale"])) if "scale" in layout else 1.0
        rgba = pick_colour(rng) if env == "unseen" else None
        path = asset_path(self.urdf)
        body = world.load_object(self.body, path, [x, y, 0.0, *yaw_quat(yaw)], fixed=True, scale=scale, rgba=rgba)
        world.set_instance(body, self.body, links=[-1])
        world.set_instance(body, self.part, links=[self.part, f"{self.part}_handle"])
        world.set_joint_position(body, f"{self.part}_joint", 0.0, initial=True)
        objects, urdfs = {self.body: body, self.part: body}, {self.body: str(path), self.part: str(path)}
        if env == "unseen":
            lo, hi = (np.asarray(v) * scale for v in self.keepout)
            bodies, paths = add_distractors(world, rng, [keepout_in((x, y), yaw, lo, hi)], object_pool=object_pool)
            objects.update(bodies)
            urdfs.update(paths)
        return Scene(
            task_id=self.id, env=env, seed=None, objects=objects, urdfs=urdfs,
            parts={self.part: (body, self.part), "handle": (body, f"{self.part}_handle")},
            joints={self.part: (body, f"{self.part}_joint")},
            params={"success_angle": float(self.success_angle), "scale": scale, self.grip_param: self.grip_m * scale},
        )

    def success(self, world: World, scene: Scene) -> bool:
        return world.joint_position(*scene.joints[self.part]) >= scene.params["success_angle"]

    def failure_reason(self, world: World, scene: Scene) -> str:
        return angle_failure(self.part_name or self.part, world.joint_position(*scene.joints[self.part]),
                             scene.params["success_angle"])
