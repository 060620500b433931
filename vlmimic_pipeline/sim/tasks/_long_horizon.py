"""Plan pieces the long-horizon tasks chain: top grasps of boxes, placing them, a drawer handle's push-pull.

Each piece returns waypoints that start where the gripper is (the previous piece's last pose), so a
long-horizon demonstration is the concatenation of pieces computed from the scene's initial state
and the states the earlier pieces leave (a drawer's opening, a block's placed pose).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from vlmimic_pipeline.geometry import invert, make_matrix, matrix_to_pose, pose_to_matrix
from vlmimic_pipeline.sim.tasks.base import Waypoint, frame_from_axes, offset_pose

OPEN_WIDTH_M = 0.075
HANDLE_BAR_M = 0.015
BLOCK_RGBA = {"red_block": (0.85, 0.12, 0.10, 1.0), "green_block": (0.15, 0.65, 0.20, 1.0),
              "yellow_block": (0.95, 0.80, 0.10, 1.0), "blue_block": (0.15, 0.30, 0.85, 1.0)}


def pick_and_place(label: str, master: str, T_world_box: np.ndarray, size: float, T_world_box_target: np.ndarray,
                   rng: np.random.Generator, pace: float, lift_m: float = 0.10,
                   place_closing_axis=None, travel_z_m: float | None = None,
                   grasp_closing_hint=None) -> list[Waypoint]:
    """Grasp a box of edge ``size`` from above across a pair of faces and set it at ``T_world_box_target``.

    With ``place_closing_axis`` (a world direction) the fingers close along it at the place, and the
    target's rotation is taken from the grasp instead (its position is kept): in a tight container
    the gripper's long palm must lie along the free direction. With ``travel_z_m`` the gripper first
    rises to that height and descends onto the box from above (clear of furniture in between). Of the
    four face-pair grasps, the one whose closing axis is nearest ``grasp_closing_hint`` is taken
    (default: the one turned least from the box's yaw).
    """
    yaw = Rotation.from_matrix(T_world_box[:3, :3]).as_euler("zyx")[0]
    if grasp_closing_hint is None:
        grasp_yaw = (yaw + np.pi / 4) % (np.pi / 2) - np.pi / 4
    else:   # the closing axis of a top grasp at yaw a is (-sin a, cos a)
        hint = np.arctan2(-grasp_closing_hint[0], grasp_closing_hint[1])
        grasp_yaw = yaw + ((hint - yaw + np.pi / 4) % (np.pi / 2) - np.pi / 4)
    grasp_yaw += rng.normal(0, np.radians(3))
    tilt_deg = (0.0, 0.0) if place_closing_axis is not None else (rng.uniform(-8, 8), rng.uniform(-4, 4))
    R_tcp = (Rotation.from_euler("z", grasp_yaw) * Rotation.from_euler("x", np.pi)
             * Rotation.from_euler("yx", tilt_deg, degrees=True)).as_matrix()
    grasp_point = T_world_box[:3, 3] + R_tcp[:, 0] * rng.uniform(-0.006, 0.006) + [0, 0, rng.uniform(0.0, 0.006)]
    T_world_tcp = make_matrix(R_tcp, grasp_point)
    grasp = matrix_to_pose(T_world_tcp)
    T_tcp_box = invert(T_world_tcp) @ T_world_box
    if place_closing_axis is None:
        place = matrix_to_pose(T_world_box_target @ invert(T_tcp_box))
    else:
        closing = np.asarray(place_closing_axis, float) * (1 if R_tcp[:, 1] @ place_closing_axis >= 0 else -1)
        T_place = pose_to_matrix(frame_from_axes([0, 0, -1], closing, [0, 0, 0]))
        T_place[:3, 3] = T_world_box_target[:3, 3] - T_place[:3, :3] @ T_tcp_box[:3, 3]
        place = matrix_to_pose(T_place)
    lifted = offset_pose(grasp, [0, 0, lift_m * rng.uniform(0.9, 1.1)])
    above_place = offset_pose(place, [0, 0, max(lifted[2] - place[2], 0.07)])
    retreat = offset_pose(place, [0, 0, rng.uniform(0.08, 0.11)])
    pregrasp = offset_pose(grasp, [0, 0, rng.uniform(0.10, 0.13)])
    travel = [] if travel_z_m is None else [
        Waypoint(offset_pose(pregrasp, [0, 0, max(travel_z_m - pregrasp[2], 0.0)]), OPEN_WIDTH_M, 1.0 * pace,
                 name=f"above {label}")]
    return [
        *travel,
        Waypoint(pregrasp, OPEN_WIDTH_M, (0.6 if travel else 1.0) * pace, name=f"pregrasp {label}"),
        Waypoint(grasp, OPEN_WIDTH_M, 0.7 * pace, name=f"grasp {label}"),
        Waypoint(grasp, size, 0.4 * pace, attach=label, master=master, name=f"close on {label}"),
        Waypoint(lifted, size, 0.7 * pace, attach=label, name=f"lift {label}"),
        Waypoint(above_place, size, 1.2 * pace, attach=label, name=f"carry {label}"),
        Waypoint(place, size, 0.7 * pace, attach=label, name=f"lower {label}"),
        Waypoint(place, OPEN_WIDTH_M, 0.3 * pace, name=f"release {label}"),
        Waypoint(retreat, OPEN_WIDTH_M, 0.6 * pace, name=f"retreat from {label}"),
    ]


def box_on_top(T_world_base: np.ndarray, base_top_z: float, size: float, rng: np.random.Generator,
               jitter_m: float = 0.008, turn_rad: float = 0.3) -> np.ndarray:
    """Pose of a box of edge ``size`` set upright on a surface at height ``base_top_z`` over a base's centre."""
    yaw = Rotation.from_matrix(T_world_base[:3, :3]).as_euler("zyx")[0] + rng.uniform(-turn_rad, turn_rad)
    xy = T_world_base[:2, 3] + rng.uniform(-jitter_m, jitter_m, size=2)
    return make_matrix(Rotation.from_euler("z", yaw).as_matrix(), [*xy, base_top_z + size / 2 + rng.uniform(0.003, 0.006)])


def drawer_handle_motion(T_world_handle: np.ndarray, into_cabinet: np.ndarray, travel_m: float, label: str,
                         master: str, rng: np.random.Generator, pace: float,
                         rise_to_z_m: float = 0.38, come_from: np.ndarray | None = None) -> list[Waypoint]:
    """Grasp the drawer handle from the front and move it by ``travel_m`` (> 0 pulls out, < 0 pushes in).

    With ``come_from`` (the gripper's pose when the piece starts, over the open drawer after putting
    something in it) the gripper first rises straight up to ``rise_to_z_m`` and comes down to the
    pre-grasp in front of the drawer: a straight line from there sweeps the fingers through the
    drawer's front panel, pushing the drawer part of the way before the handle is grasped.
    """
    turn = Rotation.from_euler("zy", [rng.uniform(-8, 8), rng.uniform(-5, 5)], degrees=True)
    approach = turn.apply(into_cabinet)
    grasp_point = T_world_handle[:3, 3] + T_world_handle[:3, 1] * rng.uniform(-0.02, 0.02) \
        + approach * rng.uniform(-0.004, 0.002)
    grasp = frame_from_axes(approach, [0, 0, -1], grasp_point)
    moved = offset_pose(grasp, -into_cabinet * travel_m)
    backed_off = offset_pose(moved, -approach * rng.uniform(0.10, 0.13))
    pregrasp = offset_pose(grasp, -approach * rng.uniform(0.09, 0.12))
    verb = "pull" if travel_m > 0 else "push"
    clear = [] if come_from is None else [
        Waypoint(offset_pose(come_from, [0, 0, max(rise_to_z_m - come_from[2], 0.0)]), OPEN_WIDTH_M, 0.8 * pace,
                 name=f"rise clear of {label}"),
        Waypoint(offset_pose(pregrasp, [0, 0, max(rise_to_z_m - pregrasp[2], 0.0)]), OPEN_WIDTH_M, 1.2 * pace,
                 name=f"above {label} handle"),
    ]
    return [
        *clear,
        Waypoint(pregrasp, OPEN_WIDTH_M, (0.8 if clear else 1.2) * pace, name=f"pregrasp {label} handle"),
        Waypoint(grasp, OPEN_WIDTH_M, 0.8 * pace, name=f"grasp {label} handle"),
        Waypoint(grasp, HANDLE_BAR_M, 0.4 * pace, attach=label, master=master, name=f"close on {label} handle"),
        Waypoint(moved, HANDLE_BAR_M, 1.6 * pace, attach=label, name=f"{verb} {label}"),
        Waypoint(moved, OPEN_WIDTH_M, 0.3 * pace, name=f"release {label} handle"),
        Waypoint(backed_off, OPEN_WIDTH_M, 0.6 * pace, name=f"back off from {label}"),
        # Turn to point down while still clear in front of the drawer, and rise above its front panel:
        # the next piece approaches objects from above, and turning on the way sweeps the 20 cm palm.
        Waypoint(frame_from_axes([0, 0, -1], np.cross([0, 0, 1], into_cabinet),
                                 [*backed_off[:2], max(backed_off[2] + rng.uniform(0.12, 0.15), rise_to_z_m)]),
                 OPEN_WIDTH_M, 0.9 * pace, name=f"rise from {label}"),
    ]


def start_waypoint(first: Waypoint, rng: np.random.Generator) -> Waypoint:
    """The gripper's start: above and behind the first target, open."""
    return Waypoint(offset_pose(first.pose, [rng.uniform(-0.15, -0.08), rng.uniform(-0.05, 0.05),
                                             rng.uniform(0.12, 0.18)]), OPEN_WIDTH_M, 0.0, name="start")


def inside_box(point_world: np.ndarray, T_world_frame: np.ndarray, lo, hi) -> bool:
    """Whether a world point lies within the axis-aligned box [lo, hi] of a frame."""
    local = (invert(T_world_frame) @ np.append(point_world, 1.0))[:3]
    return bool(np.all(local >= np.asarray(lo)) and np.all(local <= np.asarray(hi)))


def place_distractors(world, rng: np.random.Generator, object_pool, spots: list[tuple[float, float]],
                      count: int, max_height_m: float = 0.15) -> dict[str, tuple[int, str]]:
    """Up to ``count`` distractors on the given table spots: pool objects (labelled by name) or primitives.

    Returns label -> (body, URDF path).
    """
    from vlmimic_pipeline.sim.objects import OBJECTS, load_object_pool, pick_pool_objects, pool_object_pose

    placed: dict[str, tuple[int, str]] = {}
    spots = [spots[i] for i in rng.permutation(len(spots))[:count]]
    if object_pool is not None:
        pool = [o for o in load_object_pool(object_pool) if o.extents[2] <= max_height_m]
        for obj, xy in zip(pick_pool_objects(pool, rng, len(spots), max_footprint_m=0.12), spots):
            label = obj.name.lower()
            body = world.load_object(label, obj.urdf, pool_object_pose(obj, xy, rng.uniform(-np.pi, np.pi)),
                                     rgba=obj.rgba)
            world.set_instance(body, label)
            placed[label] = (body, str(obj.urdf))
        return placed
    for index, xy in enumerate(spots):
        label = f"distractor_{index}"
        rgba = tuple(rng.uniform(0.1, 0.9, size=3)) + (1.0,)
        body = world.load_object(label, OBJECTS["block"].path, [*xy, 0.0225 * 1.2, 0, 0, 0, 1], scale=1.2, rgba=rgba)
        world.set_instance(body, label)
        placed[label] = (body, str(OBJECTS["block"].path))
    return placed
