"""Long-horizon: open the drawer, put two blocks in it, close it."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from vlmimic_pipeline.geometry import make_matrix, pose_to_matrix
from vlmimic_pipeline.sim.objects import BLOCK_SIZE_M, DRAWER_TRAVEL_M, OBJECTS
from vlmimic_pipeline.sim.tasks._long_horizon import (
    BLOCK_RGBA, drawer_handle_motion, inside_box, pick_and_place, place_distractors, start_waypoint,
)
from vlmimic_pipeline.sim.tasks.base import Scene, Task, Waypoint, register_task
from vlmimic_pipeline.sim.world import World

PULL_M = 0.15
CLOSED_FRACTION_MAX = 0.12
# the drawer's inner volume in its link frame (cabinet_drawer.urdf): floor top to above the side walls
DRAWER_INSIDE_LO = (-0.135, -0.14, 0.165)
DRAWER_INSIDE_HI = (0.09, 0.14, 0.31)
# Where the blocks go: one behind the other along the drawer's axis, so the gripper's 20 cm palm,
# lying across the drawer, clears its front panel and side walls.
SLOT_X_IN_DRAWER = (-0.102, -0.045)
FLOOR_TOP_IN_DRAWER = 0.172
CARRY_Z_M = 0.36                   # clear of the drawer front's top edge (0.29 m) with a block held


@register_task("tidy_blocks_into_drawer", horizon="long")
class TidyBlocksIntoDrawer(Task):
    """Open the drawer, put both blocks in it and close it again.

    Task Description: pull the cabinet's drawer open by its handle, pick up each of the two blocks from
        the table and put it into the open drawer, then push the drawer closed.
    Randomizations (seen): cabinet centre x 0.72..0.78 m, y -0.05..0.05 m, yaw +-8 deg; a red and a
        green 4.5 cm block at x 0.30..0.38 m on either side (|y| 0.22..0.28 m, which side is random),
        yaw uniform. (unseen): cabinet yaw +-14 deg and y -0.08..0.08 m, blocks scaled 0.85..1.15 in
        yellow and blue, block x 0.29..0.39 m, |y| 0.22..0.29 m, and two distractors beside the cabinet (objects of
        `object_pool` when given, else boxes of random colour).
    Success Conditions: both blocks lie inside the drawer's inner volume, and the drawer is closed to
        at most 12 % of its travel.
    """

    description = "put the blocks in the drawer and close it"
    subtasks = ("grasp the drawer handle", "pull the drawer open", "grasp the first block",
                "place the first block in the drawer", "grasp the second block",
                "place the second block in the drawer", "grasp the drawer handle", "push the drawer closed")
    environments = ("seen", "unseen")

    def build(self, world: World, rng: np.random.Generator, env: str = "seen", *, object_pool=None) -> Scene:
        self.check_env(env)
        unseen = env == "unseen"
        yaw = np.radians(rng.uniform(-14, 14) if unseen else rng.uniform(-8, 8))
        x, y = rng.uniform(0.72, 0.78), rng.uniform(-0.08, 0.08) if unseen else rng.uniform(-0.05, 0.05)
        cabinet = world.load_object("cabinet", OBJECTS["cabinet"].path,
                                    [x, y, 0.0, *Rotation.from_euler("z", yaw).as_quat()], fixed=True)
        world.set_instance(cabinet, "cabinet", links=[-1])
        world.set_instance(cabinet, "drawer", links=["drawer", "drawer_handle"])
        world.set_joint_position(cabinet, "drawer_joint", 0.0, initial=True)
        names = ("yellow_block", "blue_block") if unseen else ("red_block", "green_block")
        sides = rng.permutation([-1.0, 1.0])
        objects, urdfs, sizes = {"cabinet": cabinet, "drawer": cabinet}, {}, {}
        for name, side in zip(names, sides):
            scale = rng.uniform(0.85, 1.15) if unseen else 1.0
            # beside the open drawer's footprint (its front reaches x ~0.41 m, |y| < 0.17 m)
            bx = rng.uniform(0.29, 0.39) if unseen else rng.uniform(0.30, 0.38)
            by = side * rng.uniform(0.22, 0.29) if unseen else side * rng.uniform(0.22, 0.28)
            size = BLOCK_SIZE_M * scale
            body = world.load_object(name, OBJECTS["block"].path,
                                     [bx, by, size / 2, *Rotation.from_euler("z", rng.uniform(-np.pi, np.pi)).as_quat()],
                                     scale=scale, rgba=BLOCK_RGBA[name])
            world.set_instance(body, name)
            objects[name], urdfs[name], sizes[name] = body, str(OBJECTS["block"].path), size
        if unseen:
            spots = [(x - 0.05, y + s * rng.uniform(0.27, 0.32)) for s in (-1, 1)]
            for label, (body, urdf) in place_distractors(world, rng, object_pool, spots, 2).items():
                objects[label], urdfs[label] = body, urdf
        urdfs.update({"cabinet": str(OBJECTS["cabinet"].path), "drawer": str(OBJECTS["cabinet"].path)})
        return Scene(task_id=self.id, env=env, seed=None, objects=objects, urdfs=urdfs,
                     parts={"drawer": (cabinet, "drawer"), "handle": (cabinet, "drawer_handle")},
                     joints={"drawer": (cabinet, "drawer_joint")},
                     params={"blocks": list(names), "block_sizes": sizes, "travel": DRAWER_TRAVEL_M})

    def _blocks_inside(self, world: World, scene: Scene) -> dict[str, bool]:
        body, link = scene.parts["drawer"]
        T_world_drawer = pose_to_matrix(world.link_pose(body, link))
        return {name: inside_box(world.body_pose(scene.objects[name])[:3], T_world_drawer,
                                 DRAWER_INSIDE_LO, DRAWER_INSIDE_HI) for name in scene.params["blocks"]}

    def success(self, world: World, scene: Scene) -> bool:
        closed = world.joint_fraction(*scene.joints["drawer"]) <= CLOSED_FRACTION_MAX
        return bool(closed and all(self._blocks_inside(world, scene).values()))

    def failure_reason(self, world: World, scene: Scene) -> str:
        reasons = [f"{name} is not inside the drawer" for name, inside in self._blocks_inside(world, scene).items()
                   if not inside]
        fraction = world.joint_fraction(*scene.joints["drawer"])
        if fraction > CLOSED_FRACTION_MAX:
            reasons.append(f"the drawer is open by {fraction:.0%} of its travel (at most "
                           f"{CLOSED_FRACTION_MAX:.0%} counts as closed)")
        return "; ".join(reasons) or "the success condition was not met"

    def demonstration(self, scene: Scene, world: World, rng: np.random.Generator) -> list[Waypoint]:
        body, handle_link = scene.parts["handle"]
        T_world_cabinet = pose_to_matrix(world.body_pose(body))
        into_cabinet = T_world_cabinet[:3, 0]
        T_world_handle = pose_to_matrix(world.link_pose(body, handle_link))
        T_world_drawer = pose_to_matrix(world.link_pose(body, "drawer"))
        pace = 1.0 / rng.uniform(0.85, 1.15)
        pull = PULL_M * rng.uniform(0.97, 1.03)
        plan = drawer_handle_motion(T_world_handle, into_cabinet, pull, "drawer", "cabinet", rng, pace)

        T_world_drawer_open = T_world_drawer.copy()
        T_world_drawer_open[:3, 3] -= into_cabinet * pull
        across = Rotation.from_euler("z", rng.uniform(-0.12, 0.12)).apply(T_world_drawer[:3, 1])
        for name, slot_x in zip(scene.params["blocks"], rng.permutation(SLOT_X_IN_DRAWER)):
            size = scene.params["block_sizes"][name]
            T_world_block = pose_to_matrix(world.body_pose(scene.objects[name]))
            local = [slot_x + rng.uniform(-0.005, 0.005), rng.uniform(-0.02, 0.02),
                     FLOOR_TOP_IN_DRAWER + size / 2 + rng.uniform(0.005, 0.008)]
            T_target = T_world_drawer_open @ make_matrix(np.eye(3), local)
            plan += pick_and_place(name, "drawer", T_world_block, size, T_target, rng, pace,
                                   lift_m=CARRY_Z_M - T_world_block[2, 3], place_closing_axis=across,
                                   travel_z_m=CARRY_Z_M, grasp_closing_hint=into_cabinet)

        T_world_handle_open = T_world_handle.copy()
        T_world_handle_open[:3, 3] -= into_cabinet * pull
        plan += drawer_handle_motion(T_world_handle_open, into_cabinet, -pull * rng.uniform(1.0, 1.05),
                                     "drawer", "cabinet", rng, pace, come_from=plan[-1].pose)
        return [start_waypoint(plan[0], rng), *plan]
