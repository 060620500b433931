"""Pick a block up and put it on a plate."""

from __future__ import annotations

import numpy as np

from vlmimic_pipeline.sim.objects import BLOCK_SIZE_M, OBJECTS, PLATE_HEIGHT_M, PLATE_RADIUS_M
from vlmimic_pipeline.sim.tasks import _tabletop as tt
from vlmimic_pipeline.sim.tasks.base import Scene, Task, Waypoint, register_task
from vlmimic_pipeline.sim.world import World

WORKSPACE_X = (0.35, 0.65)
WORKSPACE_Y = (-0.25, 0.25)
UNSEEN_X = (0.32, 0.72)
UNSEEN_Y = (-0.30, 0.30)
MIN_SEPARATION_M = 0.15
UNSEEN_SEPARATION_M = 0.18
OPEN_WIDTH_M = tt.OPEN_WIDTH_M


@register_task("put_block_on_plate", horizon="single")
class PutBlockOnPlate(Task):
    """Put the red block on the plate.

    Task Description: grasp the red 4.5 cm block from above and place it on the blue plate.
    Randomizations (seen): block and plate centres uniform in the workspace x 0.35..0.65 m,
        y -0.25..0.25 m, at least 0.15 m apart; block yaw uniform in [-pi, pi); plate yaw uniform.
    Randomizations (unseen): a wider layout (x 0.32..0.72 m, y -0.30..0.30 m, at least 0.18 m apart);
        the block scaled 0.75..1.25 (3.4..5.6 cm) and recoloured, the plate scaled 0.8..1.2 and recoloured;
        1-3 distractors (cube / bar / cylinder primitives) clear of both objects and of the carry path.
        With an object pool, the block is replaced by a graspable pool object (one horizontal extent
        <= 0.07 m, e.g. a YCB soup can; still labelled "block") and the distractors come from the pool.
    Instruction (unseen): the block's colour ("put the purple block on the plate"), or the pool object's name
        ("put the gelatin box on the plate").
    Success Conditions: the block's footprint centre lies within the plate radius (xy) of the plate
        centre, the block's bottom is at most 1.5 cm above the plate top (and not sunk more than 5 mm
        into it), and the block is nearly still (|v| < 0.03 m/s, |w| < 0.3 rad/s).
    """

    description = "put the red block on the plate"
    subtasks = ("grasp the red block", "place the red block on the plate")
    environments = ("seen", "unseen")

    def build(self, world: World, rng: np.random.Generator, env: str = "seen", *,
              object_pool=None) -> Scene:
        self.check_env(env)
        unseen = env == "unseen"
        x_range, y_range = (UNSEEN_X, UNSEEN_Y) if unseen else (WORKSPACE_X, WORKSPACE_Y)
        separation = UNSEEN_SEPARATION_M if unseen else MIN_SEPARATION_M
        while True:
            block_xy = rng.uniform([x_range[0], y_range[0]], [x_range[1], y_range[1]])
            plate_xy = rng.uniform([x_range[0], y_range[0]], [x_range[1], y_range[1]])
            if np.linalg.norm(block_xy - plate_xy) >= separation:
                break
        block_yaw, plate_yaw = rng.uniform(-np.pi, np.pi, size=2)
        block_spec, plate_spec = OBJECTS["block"], OBJECTS["plate"]
        block_scale = plate_scale = 1.0
        block_rgba = plate_rgba = None
        pool_block = None
        if unseen:
            plate_scale = float(rng.uniform(0.8, 1.2))
            plate_rgba = tt.PALETTE[("white", "yellow", "cyan", "pink")[int(rng.integers(4))]]
            if object_pool is not None:
                pool_block = tt.pick_graspable_pool_object(object_pool, rng)
            if pool_block is None:
                block_scale = float(rng.uniform(0.75, 1.25))
                block_rgba = tt.PALETTE[("green", "purple", "black", "red")[int(rng.integers(4))]]
        plate_height, plate_radius = PLATE_HEIGHT_M * plate_scale, PLATE_RADIUS_M * plate_scale
        plate = world.load_object("plate", plate_spec.path, [*plate_xy, plate_height / 2, *tt.yaw_quat(plate_yaw)],
                                  scale=plate_scale, rgba=plate_rgba)
        if pool_block is not None:
            grasped = tt.load_pool_graspable(world, "block", pool_block, block_xy, block_yaw)
        else:
            size = BLOCK_SIZE_M * block_scale
            block = world.load_object("block", block_spec.path, [*block_xy, size / 2, *tt.yaw_quat(block_yaw)],
                                      scale=block_scale, rgba=block_rgba)
            world.set_instance(block, "block")
            grasped = tt.graspable_from_box(block, str(block_spec.path), [size] * 3)
        world.set_instance(plate, "plate")
        objects = {"block": grasped.body, "plate": plate}
        urdfs = {"block": grasped.urdf, "plate": str(plate_spec.path)}
        if unseen:
            keepout = tt.Keepout()
            keepout.add_disc(plate_xy, plate_radius + 0.03)
            keepout.add_path(block_xy, plate_xy, 0.08)      # the held object sweeps this strip
            distractors = tt.add_distractors(world, rng, keepout, object_pool, taken_labels=set(objects))
            objects.update(distractors.objects)
            urdfs.update(distractors.urdfs)
        instruction = ""
        if unseen:
            block_words = pool_block.instruction_words if pool_block is not None else f"{tt.colour_of(block_rgba)} block"
            instruction = f"put the {block_words} on the plate"
        return Scene(
            task_id=self.id, env=env, seed=None, objects=objects, urdfs=urdfs, instruction=instruction,
            params={"block_size": float(grasped.width), "block_corners": grasped.corners.tolist(),
                    "block_closing_axis": grasped.closing_axis,
                    "plate_radius": plate_radius, "plate_height": plate_height,
                    "distractors": sorted(set(objects) - {"block", "plate"})},
        )

    def _block(self, scene: Scene) -> tt.Graspable:
        return tt.Graspable(scene.objects["block"], scene.urdfs["block"], np.asarray(scene.params["block_corners"]),
                            int(scene.params["block_closing_axis"]), float(scene.params["block_size"]))

    def _measure(self, world: World, scene: Scene) -> dict:
        block = self._block(scene)
        plate_pose = world.body_pose(scene.objects["plate"])
        plate_top = plate_pose[2] + scene.params["plate_height"] / 2
        offset = float(np.linalg.norm(block.centre_world(world)[:2] - plate_pose[:2]))
        is_still, v, w = tt.still(world, block.body)
        return {"offset": offset, "gap": block.bottom_z(world) - plate_top, "still": is_still, "v": v, "w": w}

    def success(self, world: World, scene: Scene) -> bool:
        m = self._measure(world, scene)
        return bool(m["offset"] <= scene.params["plate_radius"] and -0.005 <= m["gap"] <= 0.015 and m["still"])

    def failure_reason(self, world: World, scene: Scene) -> str:
        m = self._measure(world, scene)
        if m["offset"] > scene.params["plate_radius"]:
            return f"the block is {m['offset']:.3f} m from the plate centre (plate radius {scene.params['plate_radius']:.3f} m)"
        if not -0.005 <= m["gap"] <= 0.015:
            return f"the block's bottom is {m['gap'] * 100:.1f} cm from the plate top (allowed -0.5..1.5 cm)"
        if not m["still"]:
            return f"the block is still moving (|v| {m['v']:.3f} m/s, |w| {m['w']:.2f} rad/s)"
        return "the success condition was not met"

    def demonstration(self, scene: Scene, world: World, rng: np.random.Generator) -> list[Waypoint]:
        block = self._block(scene)
        plate_pose = world.body_pose(scene.objects["plate"])
        grasp = tt.top_grasp(world, block, rng)
        place_xy = plate_pose[:2] + rng.uniform(-0.015, 0.015, size=2)
        plate_top = plate_pose[2] + scene.params["plate_height"] / 2
        place = tt.upright_place_pose(world, block, place_xy, plate_top, rng.uniform(-0.35, 0.35), rng)
        return tt.pick_and_place(world, rng, block.body, grasp, place, grip_width=block.width,
                                 attach="block", master="plate")
