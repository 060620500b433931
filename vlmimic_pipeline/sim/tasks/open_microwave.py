"""Open the door of a microwave oven by its handle."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from vlmimic_pipeline.sim.tasks._articulated import (
    HingedPartTask, front_grasp, hinge_of, hinged_demonstration,
)
from vlmimic_pipeline.sim.tasks.base import Scene, Waypoint, register_task
from vlmimic_pipeline.sim.world import World

LAYOUT = {"seen": {"x": (0.68, 0.74), "y": (-0.05, 0.07), "yaw_deg": 10.0},
          "unseen": {"x": (0.66, 0.76), "y": (-0.10, 0.12), "yaw_deg": 20.0, "scale": (0.85, 1.15)}}
SUCCESS_ANGLE = np.radians(45.0)
OPEN_ANGLE_DEG = (56.0, 72.0)
HANDLE_BAR_M = 0.012
OPEN_WIDTH_M = 0.055
# Where the door swings and the gripper moves, in the microwave's coordinates at scale 1 (for distractors).
KEEPOUT = ((-0.55, -0.27), (0.16, 0.34))


@register_task("open_microwave", horizon="single")
class OpenMicrowave(HingedPartTask):
    """Open the microwave.

    Task Description: grasp the vertical handle bar on the microwave door's free (right) edge from the
        front, fingers closing across the bar, and swing the door open about its vertical hinge on the left.
    Randomizations (seen): microwave centre x 0.68..0.74 m, y -0.05..0.07 m, yaw within +-10 deg (front
        facing the robot at yaw 0); the door starts closed; the demonstrator opens it 56..72 deg.
    Randomizations (unseen): a resized instance (uniform scale 0.85..1.15), another colour (one of six, all
        links), centre x 0.66..0.76 m, y -0.10..0.12 m, yaw within +-20 deg, and 1-3 distractors on the
        table clear of the door's swing and the gripper's path (from ``object_pool`` when given, else
        built-in blocks, plates and cubes).
    Success Conditions: the door joint is open by at least 45 deg.
    """

    description = "open the microwave"
    subtasks = ("grasp the microwave door handle", "swing the microwave door open")
    urdf, body, part = "microwave.urdf", "microwave", "door"
    part_name = "microwave door"
    layout, success_angle, keepout = LAYOUT, SUCCESS_ANGLE, KEEPOUT
    grip_param, grip_m = "bar_m", HANDLE_BAR_M

    def demonstration(self, scene: Scene, world: World, rng: np.random.Generator) -> list[Waypoint]:
        body, handle_link = scene.parts["handle"]
        handle = world.link_pose(body, handle_link)
        R_oven = Rotation.from_quat(world.body_pose(body)[3:7])
        into, bar = R_oven.apply([1.0, 0.0, 0.0]), Rotation.from_quat(handle[3:7]).apply([0.0, 0.0, 1.0])
        grasp = front_grasp(rng, handle_pose=handle, into=into, closing=np.cross(bar, into), along=bar,
                            along_range=0.03 * scene.params["scale"], yaw_deg=12.0, pitch_deg=(-4.0, 10.0))
        pivot, axis = hinge_of(world, body, "door", [0.0, 0.0, -1.0])
        return hinged_demonstration(
            rng, grasp=grasp, pivot=pivot, axis=axis, open_angle=np.radians(rng.uniform(*OPEN_ANGLE_DEG)),
            part="door", master="microwave", grip_width=scene.params["bar_m"], open_width=OPEN_WIDTH_M,
            start_offset=[rng.uniform(-0.04, 0.02), rng.uniform(-0.08, 0.04), rng.uniform(0.06, 0.12)],
            arc_time_s=1.8)
