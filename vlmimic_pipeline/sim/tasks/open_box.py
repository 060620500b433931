"""Lift the hinged lid of a box open by its front tab."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from vlmimic_pipeline.sim.tasks._articulated import (
    HingedPartTask, front_grasp, hinge_of, hinged_demonstration,
)
from vlmimic_pipeline.sim.tasks.base import Scene, Waypoint, register_task
from vlmimic_pipeline.sim.world import World

# 0.10 m nearer the robot than it once stood: the opened lid's tab ends ~0.2 m beyond the box's centre and
# ~0.32 m up, past vertical, where a Panda further out could not follow it; the ranges' widths are as they were.
LAYOUT = {"seen": {"x": (0.45, 0.55), "y": (-0.10, 0.10), "yaw_deg": 15.0},
          "unseen": {"x": (0.40, 0.58), "y": (-0.18, 0.18), "yaw_deg": 30.0, "scale": (0.8, 1.2)}}
SUCCESS_ANGLE = np.radians(70.0)
OPEN_ANGLE_DEG = (95.0, 106.0)     # past vertical, so gravity keeps the lid open against its 110 deg limit
TAB_M = 0.012
OPEN_WIDTH_M = 0.05
# Where the lid swings and the gripper moves, in the box's coordinates at scale 1 (for distractors).
KEEPOUT = ((-0.50, -0.18), (0.22, 0.18))


@register_task("open_box", horizon="single")
class OpenBox(HingedPartTask):
    """Open the box.

    Task Description: grasp the tab on the front edge of the box's lid from the front (fingers closing
        across the 1.2 cm tab, approaching 15..30 deg from above) and lift the lid about its hinge on the
        back edge until it stands past vertical.
    Randomizations (seen): box centre x 0.45..0.55 m, y -0.10..0.10 m, yaw within +-15 deg (front facing
        the robot at yaw 0); the lid starts closed; the demonstrator opens it 95..106 deg.
    Randomizations (unseen): a resized instance (uniform scale 0.8..1.2), another colour (one of six, all
        links), centre x 0.40..0.58 m, y -0.18..0.18 m, yaw within +-30 deg, and 1-3 distractors on the
        table clear of the lid's swing and the gripper's path (from ``object_pool`` when given, else
        built-in blocks, plates and cubes).
    Success Conditions: the lid joint is open by at least 70 deg.
    """

    description = "open the box"
    subtasks = ("grasp the lid tab", "lift the lid open")
    urdf, body, part = "box_hinged_lid.urdf", "box", "lid"
    layout, success_angle, keepout = LAYOUT, SUCCESS_ANGLE, KEEPOUT
    grip_param, grip_m = "tab_m", TAB_M

    def demonstration(self, scene: Scene, world: World, rng: np.random.Generator) -> list[Waypoint]:
        body, handle_link = scene.parts["handle"]
        handle = world.link_pose(body, handle_link)
        R_box = Rotation.from_quat(world.body_pose(body)[3:7])
        into, along = R_box.apply([1.0, 0.0, 0.0]), R_box.apply([0.0, 1.0, 0.0])
        grasp = front_grasp(rng, handle_pose=handle, into=into, closing=[0.0, 0.0, 1.0], along=along,
                            along_range=0.02 * scene.params["scale"], yaw_deg=10.0, pitch_deg=(15.0, 30.0),
                            depth_range=(-0.005, 0.003))
        pivot, axis = hinge_of(world, body, "lid", [0.0, 1.0, 0.0])
        return hinged_demonstration(
            rng, grasp=grasp, pivot=pivot, axis=axis, open_angle=np.radians(rng.uniform(*OPEN_ANGLE_DEG)),
            part="lid", master="box", grip_width=scene.params["tab_m"], open_width=OPEN_WIDTH_M,
            start_offset=[rng.uniform(-0.05, 0.02), rng.uniform(-0.06, 0.06), rng.uniform(0.08, 0.14)],
            arc_time_s=2.0)
