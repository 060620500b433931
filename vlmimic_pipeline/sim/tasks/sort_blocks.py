"""Long-horizon: one block away into the drawer (opened and closed again), the other onto the plate."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from vlmimic_pipeline.geometry import make_matrix, pose_to_matrix
from vlmimic_pipeline.sim.objects import OBJECTS, PLATE_HEIGHT_M, PLATE_RADIUS_M
from vlmimic_pipeline.sim.tasks._long_horizon import (
    box_on_top, drawer_handle_motion, pick_and_place, start_waypoint,
)
from vlmimic_pipeline.sim.tasks.base import Scene, Waypoint, register_task
from vlmimic_pipeline.sim.tasks.tidy_blocks_into_drawer import (
    CARRY_Z_M, FLOOR_TOP_IN_DRAWER, PULL_M, SLOT_X_IN_DRAWER, TidyBlocksIntoDrawer,
)
from vlmimic_pipeline.sim.world import World


@register_task("sort_blocks", horizon="long")
class SortBlocks(TidyBlocksIntoDrawer):
    """Put the red block away in the drawer and the green block on the plate.

    Task Description: pull the drawer open, put the first block into it, push the drawer closed, then
        put the second block on the plate.
    Randomizations (seen): cabinet centre x 0.72..0.78 m, y -0.05..0.05 m, yaw +-8 deg; a red and a
        green 4.5 cm block at x 0.30..0.38 m on either side (|y| 0.22..0.28 m); the plate between them
        at x 0.27..0.33 m, y -0.07..0.07 m. (unseen): cabinet yaw +-14 deg and
        y -0.08..0.08 m, yellow and blue blocks scaled 0.85..1.15, and two distractors beside the
        cabinet (from `object_pool` when given).
    Success Conditions: one block lies inside the drawer's inner volume, the drawer is closed to at
        most 12 % of its travel, and the other block rests on the plate (within its radius, at most
        1.5 cm above it, nearly still); either block may be the one put away (the instruction's "first"
        is the first one handled, not a named block).
    """

    description = "put the first block in the drawer, close it, and the second block on the plate"
    subtasks = ("grasp the drawer handle", "pull the drawer open", "grasp the first block",
                "place the first block in the drawer", "grasp the drawer handle", "push the drawer closed",
                "grasp the second block", "place the second block on the plate")

    def build(self, world: World, rng: np.random.Generator, env: str = "seen", *, object_pool=None) -> Scene:
        scene = super().build(world, rng, env, object_pool=object_pool)
        drawer_block, plate_block = scene.params["blocks"]
        # between the blocks (|y| >= 0.22 m) and in front of the drawer's path, near the robot
        plate_xy = [rng.uniform(0.27, 0.33), rng.uniform(-0.07, 0.07)]
        plate = world.load_object("plate", OBJECTS["plate"].path,
                                  [*plate_xy, PLATE_HEIGHT_M / 2, *Rotation.from_euler("z", rng.uniform(-np.pi, np.pi)).as_quat()])
        world.set_instance(plate, "plate")
        scene.objects["plate"], scene.urdfs["plate"] = plate, str(OBJECTS["plate"].path)
        scene.params.update({"drawer_blocks": [drawer_block], "plate_block": plate_block,
                             "plate_height": PLATE_HEIGHT_M, "plate_radius": PLATE_RADIUS_M})
        return scene

    def _problems(self, world: World, scene: Scene) -> list[str]:
        """What is wrong with the fewest problems over the two ways to sort the blocks: the instruction's
        "first" and "second" block are whichever the robot puts away first (in the demonstrations the
        scene's `drawer_blocks` and `plate_block`), not blocks it names."""
        drawer_block, plate_block = *scene.params["drawer_blocks"], scene.params["plate_block"]
        return min((self._problems_sorted(world, scene, into_drawer, onto_plate)
                    for into_drawer, onto_plate in ((drawer_block, plate_block), (plate_block, drawer_block))),
                   key=len)

    def _problems_sorted(self, world: World, scene: Scene, into_drawer: str, onto_plate: str) -> list[str]:
        inside = self._blocks_inside(world, scene)[into_drawer]
        problems = [] if inside else [f"{into_drawer} is not inside the drawer"]
        fraction = world.joint_fraction(*scene.joints["drawer"])
        if fraction > 0.12:
            problems.append(f"the drawer is open by {fraction:.0%} of its travel")
        name = onto_plate
        pose, plate = world.body_pose(scene.objects[name]), world.body_pose(scene.objects["plate"])
        offset = float(np.linalg.norm(pose[:2] - plate[:2]))
        gap = pose[2] - scene.params["block_sizes"][name] / 2 - (plate[2] + scene.params["plate_height"] / 2)
        linear, angular = world.body_velocity(scene.objects[name])
        if offset > scene.params["plate_radius"] or not -0.005 <= gap <= 0.015:
            problems.append(f"{name} is not on the plate ({offset * 100:.1f} cm from its centre, {gap * 100:.1f} cm above)")
        elif np.linalg.norm(linear) > 0.03 or np.linalg.norm(angular) > 0.3:
            problems.append(f"{name} is still moving on the plate")
        return problems

    def success(self, world: World, scene: Scene) -> bool:
        return not self._problems(world, scene)

    def failure_reason(self, world: World, scene: Scene) -> str:
        return "; ".join(self._problems(world, scene)) or "the success condition was not met"

    def demonstration(self, scene: Scene, world: World, rng: np.random.Generator) -> list[Waypoint]:
        body, handle_link = scene.parts["handle"]
        into_cabinet = pose_to_matrix(world.body_pose(body))[:3, 0]
        T_world_handle = pose_to_matrix(world.link_pose(body, handle_link))
        T_world_drawer = pose_to_matrix(world.link_pose(body, "drawer"))
        pace = 1.0 / rng.uniform(0.85, 1.15)
        pull = PULL_M * rng.uniform(0.97, 1.03)
        plan = drawer_handle_motion(T_world_handle, into_cabinet, pull, "drawer", "cabinet", rng, pace)

        (name,), sizes = scene.params["drawer_blocks"], scene.params["block_sizes"]
        T_world_drawer_open = T_world_drawer.copy()
        T_world_drawer_open[:3, 3] -= into_cabinet * pull
        local = [float(np.mean(SLOT_X_IN_DRAWER)) + rng.uniform(-0.01, 0.01), rng.uniform(-0.02, 0.02),
                 FLOOR_TOP_IN_DRAWER + sizes[name] / 2 + rng.uniform(0.005, 0.008)]
        across = Rotation.from_euler("z", rng.uniform(-0.12, 0.12)).apply(T_world_drawer[:3, 1])
        plan += pick_and_place(name, "drawer", pose_to_matrix(world.body_pose(scene.objects[name])), sizes[name],
                               T_world_drawer_open @ make_matrix(np.eye(3), local), rng, pace,
                               lift_m=CARRY_Z_M - sizes[name] / 2, place_closing_axis=across,
                               travel_z_m=CARRY_Z_M, grasp_closing_hint=into_cabinet)

        T_world_handle_open = T_world_handle.copy()
        T_world_handle_open[:3, 3] -= into_cabinet * pull
        plan += drawer_handle_motion(T_world_handle_open, into_cabinet, -pull * rng.uniform(1.0, 1.05),
                                     "drawer", "cabinet", rng, pace, come_from=plan[-1].pose)

        name = scene.params["plate_block"]
        T_plate = pose_to_matrix(world.body_pose(scene.objects["plate"]))
        T_target = box_on_top(T_plate, T_plate[2, 3] + scene.params["plate_height"] / 2, sizes[name], rng)
        plan += pick_and_place(name, "plate", pose_to_matrix(world.body_pose(scene.objects[name])), sizes[name],
                               T_target, rng, pace, travel_z_m=0.25, grasp_closing_hint=[0.0, 1.0, 0.0])
        return [start_waypoint(plan[0], rng), *plan]
