"""Pull a small door on a fixed frame open by its handle bar."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from vlmimic_pipeline.sim.tasks._articulated import (
    HingedPartTask, front_grasp, hinge_of, hinged_demonstration,
)
from vlmimic_pipeline.sim.tasks.base import Scene, Waypoint, register_task
from vlmimic_pipeline.sim.world import World

LAYOUT = {"seen": {"x": (0.66, 0.74), "y": (-0.06, 0.06), "yaw_deg": 10.0},
          "unseen": {"x": (0.64, 0.76), "y": (-0.10, 0.10), "yaw_deg": 20.0, "scale": (0.85, 1.10)}}
SUCCESS_ANGLE = np.radians(40.0)
OPEN_ANGLE_DEG = (50.0, 68.0)
HANDLE_BAR_M = 0.015
OPEN_WIDTH_M = 0.06
# Where the door swings and the gripper moves, in the frame's coordinates at scale 1 (for distractors).
KEEPOUT = ((-0.55, -0.32), (0.10, 0.26))


@register_task("open_door", horizon="single")
class OpenDoor(HingedPartTask):
    """Open the small door by pulling its handle.

    Task Description: grasp the door's vertical handle bar from the front (fingers closing across the
        bar) and pull the door open about its vertical hinge, swinging it towards the robot.
    Randomizations (seen): door frame centre x 0.66..0.74 m, y -0.06..0.06 m, yaw within +-10 deg (front
        facing the robot at yaw 0); the door starts closed; the demonstrator opens it 50..68 deg.
    Randomizations (unseen): a resized instance (uniform scale 0.85..1.10, so a 1.3..1.7 cm bar), another
        colour (one of six, all links), frame centre x 0.64..0.76 m, y -0.10..0.10 m, yaw within +-20 deg,
        and 1-3 distractors on the table clear of the door's swing and the gripper's path (from
        ``object_pool`` when given, else built-in blocks, plates and cubes).
    Success Conditions: the door joint is open by at least 40 deg.
    """

    description = "open the door"
    subtasks = ("grasp the door handle", "pull the door open")
    urdf, body, part = "door.urdf", "frame", "door"
    layout, success_angle, keepout = LAYOUT, SUCCESS_ANGLE, KEEPOUT
    grip_param, grip_m = "bar_m", HANDLE_BAR_M

    def demonstration(self, scene: Scene, world: World, rng: np.random.Generator) -> list[Waypoint]:
        body, handle_link = scene.parts["handle"]
        handle = world.link_pose(body, handle_link)
        R_frame = Rotation.from_quat(world.body_pose(body)[3:7])
        into, bar = R_frame.apply([1.0, 0.0, 0.0]), Rotation.from_quat(handle[3:7]).apply([0.0, 0.0, 1.0])
        grasp = front_grasp(rng, handle_pose=handle, into=into, closing=np.cross(bar, into), along=bar,
                            along_range=0.025 * scene.params["scale"], yaw_deg=10.0, pitch_deg=(-5.0, 8.0))
        pivot, axis = hinge_of(world, body, "door", [0.0, 0.0, -1.0])
        return hinged_demonstration(
            rng, grasp=grasp, pivot=pivot, axis=axis, open_angle=np.radians(rng.uniform(*OPEN_ANGLE_DEG)),
            part="door", master="frame", grip_width=scene.params["bar_m"], open_width=OPEN_WIDTH_M,
            start_offset=[rng.uniform(-0.04, 0.02), rng.uniform(-0.06, 0.06), rng.uniform(0.06, 0.12)],
            arc_time_s=2.0)
