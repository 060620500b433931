"""Long-horizon: build a three-block tower on a plate."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from vlmimic_pipeline.geometry import pose_to_matrix
from vlmimic_pipeline.sim.objects import BLOCK_SIZE_M, OBJECTS, PLATE_HEIGHT_M, PLATE_RADIUS_M
from vlmimic_pipeline.sim.tasks._long_horizon import (
    BLOCK_RGBA, box_on_top, pick_and_place, place_distractors, start_waypoint,
)
from vlmimic_pipeline.sim.tasks.base import Scene, Task, Waypoint, register_task
from vlmimic_pipeline.sim.world import World

STACK_OFFSET_MAX_M = 0.02      # each block centred within this of the one below (xy)
SEEN_ORDER = ("red_block", "green_block", "blue_block")
UNSEEN_ORDER = ("yellow_block", "blue_block", "red_block")


def _palm_clear(xy, other) -> bool:
    """The gripper closes along world x here; its 20 cm palm then spans +-0.1 m in x, +-0.03 m in y."""
    dx, dy = np.abs(np.asarray(xy) - np.asarray(other))
    return bool(dy >= 0.075 or dx >= 0.15)


@register_task("stack_tower_on_plate", horizon="long")
class StackTowerOnPlate(Task):
    """Stack three blocks into a tower on the plate, in any order.

    Task Description: put the first block on the plate, the second on the first and the third on the
        second, each picked from the table by a top grasp (the demonstrator takes them in the scene's
        `order`; the instruction names no order, so the success check accepts every order).
    Randomizations (seen): plate centre x 0.50..0.58 m, y -0.05..0.05 m; three 4.5 cm blocks (red,
        green, blue) at x 0.32..0.62 m, |y| 0.16..0.28 m, clear of each other's grasp, yaw uniform.
        (unseen): blocks scaled 0.9..1.1 and coloured yellow, blue, red; plate x 0.48..0.60 m,
        y -0.08..0.08 m; two distractors behind the plate (from `object_pool` when given).
    Success Conditions: the blocks, taken lowest first, form a tower: every block is within 2 cm (xy)
        of the one below it (the lowest within the plate's radius of its centre), at the height of a
        tower of the three blocks, and still.
    """

    description = "stack the blocks into a tower on the plate"
    subtasks = ("grasp the first block", "place the first block on the plate", "grasp the second block",
                "place the second block on the first", "grasp the third block", "place the third block on the second")
    environments = ("seen", "unseen")

    def build(self, world: World, rng: np.random.Generator, env: str = "seen", *, object_pool=None) -> Scene:
        self.check_env(env)
        unseen = env == "unseen"
        plate_xy = np.array([rng.uniform(0.48, 0.60), rng.uniform(-0.08, 0.08)] if unseen else
                            [rng.uniform(0.50, 0.58), rng.uniform(-0.05, 0.05)])
        plate = world.load_object("plate", OBJECTS["plate"].path,
                                  [*plate_xy, PLATE_HEIGHT_M / 2, *Rotation.from_euler("z", rng.uniform(-np.pi, np.pi)).as_quat()])
        world.set_instance(plate, "plate")
        objects, urdfs, sizes = {"plate": plate}, {"plate": str(OBJECTS["plate"].path)}, {}
        order = UNSEEN_ORDER if unseen else SEEN_ORDER
        placed: list[np.ndarray] = []
        for name in order:
            while True:
                side = rng.choice([-1.0, 1.0])
                xy = np.array([rng.uniform(0.32, 0.62), side * rng.uniform(0.16, 0.28)])
                off_plate = np.linalg.norm(xy - plate_xy) >= PLATE_RADIUS_M + 0.045
                if off_plate and all(_palm_clear(xy, other) for other in placed):
                    break
            placed.append(xy)
            scale = rng.uniform(0.9, 1.1) if unseen else 1.0
            size = BLOCK_SIZE_M * scale
            body = world.load_object(name, OBJECTS["block"].path,
                                     [*xy, size / 2, *Rotation.from_euler("z", rng.uniform(-np.pi, np.pi)).as_quat()],
                                     scale=scale, rgba=BLOCK_RGBA[name])
            world.set_instance(body, name)
            objects[name], urdfs[name], sizes[name] = body, str(OBJECTS["block"].path), size
        if unseen:
            spots = [(plate_xy[0] + 0.16, plate_xy[1] + s * rng.uniform(0.06, 0.12)) for s in (-1, 1)]
            for label, (body, urdf) in place_distractors(world, rng, object_pool, spots, 2).items():
                objects[label], urdfs[label] = body, urdf
        return Scene(task_id=self.id, env=env, seed=None, objects=objects, urdfs=urdfs,
                     params={"order": list(order), "block_sizes": sizes, "plate_height": PLATE_HEIGHT_M,
                             "plate_radius": PLATE_RADIUS_M})

    def _problems(self, world: World, scene: Scene) -> list[str]:
        problems = []
        below = world.body_pose(scene.objects["plate"])
        top = below[2] + scene.params["plate_height"] / 2
        # The instruction names no order, so any order counts: the tower's levels are the blocks by height.
        tower = sorted(scene.params["order"], key=lambda name: world.body_pose(scene.objects[name])[2])
        for name in tower:
            pose = world.body_pose(scene.objects[name])
            size = scene.params["block_sizes"][name]
            offset = float(np.linalg.norm(pose[:2] - below[:2]))
            limit = STACK_OFFSET_MAX_M
            if name == tower[0]:
                limit = scene.params["plate_radius"] - size / 2
            if offset > limit:
                problems.append(f"{name} is {offset * 100:.1f} cm off the centre below it (at most {limit * 100:.1f})")
            if abs(pose[2] - (top + size / 2)) > 0.012:
                problems.append(f"{name} is at z {pose[2]:.3f} m, not on the level below (expected {top + size / 2:.3f})")
            linear, angular = world.body_velocity(scene.objects[name])
            if np.linalg.norm(linear) > 0.03 or np.linalg.norm(angular) > 0.3:
                problems.append(f"{name} is still moving")
            below, top = pose, top + size
        return problems

    def success(self, world: World, scene: Scene) -> bool:
        return not self._problems(world, scene)

    def failure_reason(self, world: World, scene: Scene) -> str:
        return "; ".join(self._problems(world, scene)) or "the success condition was not met"

    def demonstration(self, scene: Scene, world: World, rng: np.random.Generator) -> list[Waypoint]:
        pace = 1.0 / rng.uniform(0.85, 1.15)
        T_below = pose_to_matrix(world.body_pose(scene.objects["plate"]))
        top = T_below[2, 3] + scene.params["plate_height"] / 2
        plan, master = [], "plate"
        for name in scene.params["order"]:
            size = scene.params["block_sizes"][name]
            T_block = pose_to_matrix(world.body_pose(scene.objects[name]))
            T_target = box_on_top(T_below, top, size, rng, jitter_m=0.004 if master != "plate" else 0.012,
                                  turn_rad=0.15)
            across = Rotation.from_euler("z", rng.uniform(-0.15, 0.15)).apply([1.0, 0.0, 0.0])
            plan += pick_and_place(name, master, T_block, size, T_target, rng, pace,
                                   lift_m=max(0.10, top + size + 0.06 - T_block[2, 3]), travel_z_m=top + 0.16,
                                   grasp_closing_hint=[1.0, 0.0, 0.0], place_closing_axis=across)
            T_below, top, master = T_target, top + size, name
        return [start_waypoint(plan[0], rng), *plan]
