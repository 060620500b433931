"""Pick a red block up and put it on a plate."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from vlmimic_pipeline.geometry import invert, make_matrix, matrix_to_pose, pose_to_matrix
from vlmimic_pipeline.sim.objects import BLOCK_SIZE_M, OBJECTS, PLATE_HEIGHT_M, PLATE_RADIUS_M
from vlmimic_pipeline.sim.tasks.base import Scene, Task, Waypoint, offset_pose, register_task
from vlmimic_pipeline.sim.world import World

WORKSPACE_X = (0.35, 0.65)
WORKSPACE_Y = (-0.25, 0.25)
MIN_SEPARATION_M = 0.15
OPEN_WIDTH_M = 0.075


def _yaw_quat(yaw: float) -> np.ndarray:
    return Rotation.from_euler("z", yaw).as_quat()


@register_task("put_block_on_plate", horizon="single")
class PutBlockOnPlate(Task):
    """Put the red block on the plate.

    Task Description: grasp the red 4.5 cm block from above and place it on the blue plate.
    Randomizations (seen): block and plate centres uniform in the workspace x 0.35..0.65 m,
        y -0.25..0.25 m, at least 0.15 m apart; block yaw uniform in [-pi, pi); plate yaw uniform.
    Success Conditions: the block centre lies within the plate radius (0.09 m, in xy) of the plate
        centre, the block's bottom is at most 1.5 cm above the plate top (and not sunk more than
        5 mm into it), and the block is nearly still (|v| < 0.03 m/s, |w| < 0.3 rad/s).
    """

    description = "put the red block on the plate"
    subtasks = ("grasp the red block", "place the red block on the plate")

    def build(self, world: World, rng: np.random.Generator, env: str = "seen", *,
              object_pool=None) -> Scene:
        self.check_env(env)
        while True:
            block_xy = rng.uniform([WORKSPACE_X[0], WORKSPACE_Y[0]], [WORKSPACE_X[1], WORKSPACE_Y[1]])
            plate_xy = rng.uniform([WORKSPACE_X[0], WORKSPACE_Y[0]], [WORKSPACE_X[1], WORKSPACE_Y[1]])
            if np.linalg.norm(block_xy - plate_xy) >= MIN_SEPARATION_M:
                break
        block_yaw, plate_yaw = rng.uniform(-np.pi, np.pi, size=2)
        block_spec, plate_spec = OBJECTS["block"], OBJECTS["plate"]
        plate = world.load_object("plate", plate_spec.path,
                                  [*plate_xy, PLATE_HEIGHT_M / 2, *_yaw_quat(plate_yaw)])
        block = world.load_object("block", block_spec.path,
                                  [*block_xy, BLOCK_SIZE_M / 2, *_yaw_quat(block_yaw)])
        world.set_instance(block, "block")
        world.set_instance(plate, "plate")
        return Scene(
            task_id=self.id, env=env, seed=None,
            objects={"block": block, "plate": plate},
            urdfs={"block": str(block_spec.path), "plate": str(plate_spec.path)},
            params={"block_size": BLOCK_SIZE_M, "plate_radius": PLATE_RADIUS_M,
                    "plate_height": PLATE_HEIGHT_M},
        )

    def success(self, world: World, scene: Scene) -> bool:
        block_pose = world.body_pose(scene.objects["block"])
        plate_pose = world.body_pose(scene.objects["plate"])
        half = scene.params["block_size"] / 2
        corners = np.array([[sx, sy, sz] for sx in (-half, half) for sy in (-half, half) for sz in (-half, half)])
        block_bottom = (corners @ pose_to_matrix(block_pose)[:3, :3].T)[:, 2].min() + block_pose[2]
        plate_top = plate_pose[2] + scene.params["plate_height"] / 2
        gap = block_bottom - plate_top
        centred = np.linalg.norm(block_pose[:2] - plate_pose[:2]) <= scene.params["plate_radius"]
        linear, angular = world.body_velocity(scene.objects["block"])
        still = np.linalg.norm(linear) < 0.03 and np.linalg.norm(angular) < 0.3
        return bool(centred and -0.005 <= gap <= 0.015 and still)

    def demonstration(self, scene: Scene, world: World, rng: np.random.Generator) -> list[Waypoint]:
        size = scene.params["block_size"]
        T_world_block = pose_to_matrix(world.body_pose(scene.objects["block"]))
        plate_pose = world.body_pose(scene.objects["plate"])
        pace = 1.0 / rng.uniform(0.8, 1.2)           # +-20 % speed

        # Fingers close across a pair of opposite faces; of the four equivalent yaws take the one in [-45, 45] deg.
        block_yaw = Rotation.from_matrix(T_world_block[:3, :3]).as_euler("zyx")[0]
        grasp_yaw = (block_yaw + np.pi / 4) % (np.pi / 2) - np.pi / 4 + rng.normal(0, np.radians(3))
        tilt = Rotation.from_euler("yx", [rng.uniform(-10, 10), rng.uniform(-4, 4)], degrees=True)
        R_tcp = (Rotation.from_euler("z", grasp_yaw) * Rotation.from_euler("x", np.pi) * tilt).as_matrix()
        approach = R_tcp[:, 2]
        grasp_point = T_world_block[:3, 3] + R_tcp[:, 0] * rng.uniform(-0.008, 0.008) \
            + np.array([0, 0, rng.uniform(0.0, 0.008)])
        T_world_tcp_grasp = make_matrix(R_tcp, grasp_point)
        grasp = matrix_to_pose(T_world_tcp_grasp)
        T_tcp_block = invert(T_world_tcp_grasp) @ T_world_block

        pregrasp = offset_pose(grasp, -approach * rng.uniform(0.10, 0.14))
        start = offset_pose(grasp, [rng.uniform(-0.18, -0.10), rng.uniform(-0.06, 0.06), rng.uniform(0.22, 0.28)])
        lift_height = rng.uniform(0.08, 0.12)
        lifted = offset_pose(grasp, [0, 0, lift_height])

        # Where the block should end: upright on the plate, a few mm above it, yaw turned a little.
        place_xy = plate_pose[:2] + rng.uniform(-0.015, 0.015, size=2)
        place_z = plate_pose[2] + scene.params["plate_height"] / 2 + size / 2 + rng.uniform(0.003, 0.006)
        carry_turn = Rotation.from_euler("z", rng.uniform(-0.35, 0.35))
        T_world_block_place = make_matrix((carry_turn * Rotation.from_matrix(T_world_block[:3, :3])).as_matrix(),
                                          [*place_xy, place_z])
        place = matrix_to_pose(T_world_block_place @ invert(T_tcp_block))
        above_place = offset_pose(place, [0, 0, max(lifted[2] - place[2], 0.06)])
        retreat = offset_pose(place, -pose_to_matrix(place)[:3, 2] * rng.uniform(0.08, 0.12)
                              + np.array([0, 0, 0.04]))
        gripping_width = size

        return [
            Waypoint(start, OPEN_WIDTH_M, 0.0, name="start"),
            Waypoint(pregrasp, OPEN_WIDTH_M, 1.0 * pace, name="pregrasp"),
            Waypoint(grasp, OPEN_WIDTH_M, 0.7 * pace, name="grasp"),
            Waypoint(grasp, gripping_width, 0.4 * pace, attach="block", master="plate", name="close"),
            Waypoint(lifted, gripping_width, 0.7 * pace, attach="block", name="lift"),
            Waypoint(above_place, gripping_width, 1.2 * pace, attach="block", name="carry"),
            Waypoint(place, gripping_width, 0.7 * pace, attach="block", name="lower"),
            Waypoint(place, OPEN_WIDTH_M, 0.3 * pace, attach=None, name="open"),
            Waypoint(retreat, OPEN_WIDTH_M, 0.6 * pace, name="retreat"),
        ]
