"""Lift a toilet seat up by the tab on its front edge."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from vlmimic_pipeline.sim.tasks._articulated import (
    HingedPartTask, front_grasp, hinge_of, hinged_demonstration,
)
from vlmimic_pipeline.sim.tasks.base import Scene, Waypoint, register_task
from vlmimic_pipeline.sim.world import World

# The lifted tab ends ~0.28 m beyond the toilet's centre and ~0.43 m up, the gripper pointing down: 0.12 m
# nearer the robot than it once stood, and off to its left, so a Panda reaches that end from the tab's start
# (in line with the base the arm would fold onto itself at the start); the ranges' widths are as they were.
LAYOUT = {"seen": {"x": (0.48, 0.56), "y": (0.06, 0.22), "yaw_deg": 12.0},
          "unseen": {"x": (0.46, 0.58), "y": (0.0, 0.28), "yaw_deg": 25.0, "scale": (0.85, 1.10)}}
SUCCESS_ANGLE = np.radians(80.0)
LIFT_ANGLE_DEG = (91.0, 95.5)     # just past vertical (the seat's limit is 97 deg): gravity keeps it up
TAB_M = 0.012
OPEN_WIDTH_M = 0.05
# Where the seat swings and the gripper moves, in the toilet's coordinates at scale 1 (for distractors).
KEEPOUT = ((-0.55, -0.18), (0.25, 0.18))


@register_task("lift_toilet_seat", horizon="single")
class LiftToiletSeat(HingedPartTask):
    """Lift the toilet seat.

    Task Description: grasp the tab on the front edge of the toilet seat from the front (fingers closing
        across the 1.2 cm tab, approaching 5..25 deg from above) and lift the seat about its hinge at the
        back of the bowl until it stands just past vertical, leaning towards the tank.
    Randomizations (seen): toilet centre x 0.48..0.56 m, y 0.06..0.22 m, yaw within +-12 deg (front
        facing the robot at yaw 0); the seat starts down; the demonstrator lifts it 91..95.5 deg.
    Randomizations (unseen): a resized instance (uniform scale 0.85..1.10), another colour (one of six, all
        links), centre x 0.46..0.58 m, y 0.0..0.28 m, yaw within +-25 deg, and 1-3 distractors on the
        table clear of the seat's swing and the gripper's path (from ``object_pool`` when given, else
        built-in blocks, plates and cubes).
    Success Conditions: the seat joint is lifted by at least 80 deg.
    """

    description = "lift the toilet seat"
    subtasks = ("grasp the toilet seat tab", "lift the toilet seat up")
    urdf, body, part = "toilet.urdf", "toilet", "seat"
    layout, success_angle, keepout = LAYOUT, SUCCESS_ANGLE, KEEPOUT
    grip_param, grip_m = "tab_m", TAB_M

    def demonstration(self, scene: Scene, world: World, rng: np.random.Generator) -> list[Waypoint]:
        body, handle_link = scene.parts["handle"]
        handle = world.link_pose(body, handle_link)
        R_toilet = Rotation.from_quat(world.body_pose(body)[3:7])
        into, along = R_toilet.apply([1.0, 0.0, 0.0]), R_toilet.apply([0.0, 1.0, 0.0])
        grasp = front_grasp(rng, handle_pose=handle, into=into, closing=[0.0, 0.0, 1.0], along=along,
                            along_range=0.02 * scene.params["scale"], yaw_deg=10.0, pitch_deg=(5.0, 25.0),
                            depth_range=(-0.005, 0.003))
        pivot, axis = hinge_of(world, body, "seat", [0.0, 1.0, 0.0])
        return hinged_demonstration(
            rng, grasp=grasp, pivot=pivot, axis=axis, open_angle=np.radians(rng.uniform(*LIFT_ANGLE_DEG)),
            part="seat", master="toilet", grip_width=scene.params["tab_m"], open_width=OPEN_WIDTH_M,
            start_offset=[rng.uniform(-0.05, 0.02), rng.uniform(-0.06, 0.06), rng.uniform(0.06, 0.12)],
            arc_time_s=2.0)
