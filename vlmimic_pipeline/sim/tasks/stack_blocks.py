"""Stack one block on another."""

from __future__ import annotations

import numpy as np

from vlmimic_pipeline.sim.objects import BLOCK_SIZE_M, OBJECTS
from vlmimic_pipeline.sim.tasks import _tabletop as tt
from vlmimic_pipeline.sim.tasks.base import Scene, Task, Waypoint, register_task
from vlmimic_pipeline.sim.world import World

SEEN_X, SEEN_Y = (0.38, 0.62), (-0.22, 0.22)
UNSEEN_X, UNSEEN_Y = (0.33, 0.70), (-0.28, 0.28)
MIN_SEPARATION_M = 0.14
BASE_SCALE_SEEN = 1.25
UNSEEN_COLOURS = (("yellow", "blue"), ("purple", "white"), ("black", "yellow"), ("pink", "green"), ("cyan", "red"))


@register_task("stack_blocks", horizon="single")
class StackBlocks(Task):
    """Stack the red block on the green block.

    Task Description: grasp the red 4.5 cm block from above and set it down on top of the green
        5.6 cm block.
    Randomizations (seen): both block centres uniform in x 0.38..0.62 m, y -0.22..0.22 m, at least
        0.14 m apart; both yaws uniform in [-pi, pi).
    Randomizations (unseen): a wider layout (x 0.33..0.70 m, y -0.28..0.28 m); the top block scaled
        0.75..1.1 and the bottom block 1.1..1.5 (4.9..6.8 cm), other colour pairs; 1-3 distractors
        (cube / bar / cylinder) clear of both blocks and of the carry path. With an object pool the top
        block is replaced by a graspable pool object (one horizontal extent <= 0.07 m, at most 0.12 m
        tall, e.g. a YCB gelatin box; still labelled "block") and the distractors come from the pool.
    Instruction (unseen): both blocks' colours ("stack the yellow block on the pink block"), or the pool
        object's name for the top one ("stack the gelatin box on the pink block").
    Success Conditions: the top object's footprint centre is within the bottom block's half size (xy)
        of its centre, its bottom is -0.5..1.5 cm from the bottom block's top face, both are nearly
        still (|v| < 0.03 m/s, |w| < 0.3 rad/s) and the bottom block is still upright (tilt < 10 deg).
    """

    description = "stack the red block on the green block"
    subtasks = ("grasp the red block", "place the red block on the green block")
    environments = ("seen", "unseen")

    def build(self, world: World, rng: np.random.Generator, env: str = "seen", *,
              object_pool=None) -> Scene:
        self.check_env(env)
        unseen = env == "unseen"
        x_range, y_range = (UNSEEN_X, UNSEEN_Y) if unseen else (SEEN_X, SEEN_Y)
        while True:
            top_xy, base_xy = rng.uniform([x_range[0], y_range[0]], [x_range[1], y_range[1]], size=(2, 2))
            if np.linalg.norm(top_xy - base_xy) >= MIN_SEPARATION_M:
                break
        top_yaw, base_yaw = rng.uniform(-np.pi, np.pi, size=2)
        spec = OBJECTS["block"]
        top_scale, base_scale = 1.0, BASE_SCALE_SEEN
        top_rgba, base_rgba = None, tt.PALETTE["green"]
        pool_top = None
        if unseen:
            top_scale, base_scale = float(rng.uniform(0.75, 1.1)), float(rng.uniform(1.1, 1.5))
            top_colour, base_colour = UNSEEN_COLOURS[int(rng.integers(len(UNSEEN_COLOURS)))]
            top_rgba, base_rgba = tt.PALETTE[top_colour], tt.PALETTE[base_colour]
            if object_pool is not None:
                pool_top = tt.pick_graspable_pool_object(object_pool, rng, max_height_m=0.12)
        base_size = BLOCK_SIZE_M * base_scale
        base = world.load_object("target_block", spec.path, [*base_xy, base_size / 2, *tt.yaw_quat(base_yaw)],
                                 scale=base_scale, rgba=base_rgba)
        if pool_top is not None:
            top = tt.load_pool_graspable(world, "block", pool_top, top_xy, top_yaw)
        else:
            size = BLOCK_SIZE_M * top_scale
            body = world.load_object("block", spec.path, [*top_xy, size / 2, *tt.yaw_quat(top_yaw)],
                                     scale=top_scale, rgba=top_rgba)
            world.set_instance(body, "block")
            top = tt.graspable_from_box(body, str(spec.path), [size] * 3)
        world.set_instance(base, "target_block")
        objects = {"block": top.body, "target_block": base}
        urdfs = {"block": top.urdf, "target_block": str(spec.path)}
        if unseen:
            keepout = tt.Keepout()
            keepout.add_disc(base_xy, base_size)
            keepout.add_path(top_xy, base_xy, 0.08)
            distractors = tt.add_distractors(world, rng, keepout, object_pool, taken_labels=set(objects))
            objects.update(distractors.objects)
            urdfs.update(distractors.urdfs)
        top_words = pool_top.instruction_words if pool_top is not None else f"{top_colour} block" if unseen else ""
        return Scene(
            task_id=self.id, env=env, seed=None, objects=objects, urdfs=urdfs,
            instruction=f"stack the {top_words} on the {base_colour} block" if unseen else "",
            params={"block_size": top.width, "block_corners": top.corners.tolist(),
                    "block_closing_axis": top.closing_axis, "target_size": base_size,
                    "distractors": sorted(set(objects) - {"block", "target_block"})},
        )

    def _top(self, scene: Scene) -> tt.Graspable:
        return tt.Graspable(scene.objects["block"], scene.urdfs["block"], np.asarray(scene.params["block_corners"]),
                            int(scene.params["block_closing_axis"]), float(scene.params["block_size"]))

    def _measure(self, world: World, scene: Scene) -> dict:
        top, base = self._top(scene), scene.objects["target_block"]
        base_pose = world.body_pose(base)
        base_top = base_pose[2] + scene.params["target_size"] / 2
        top_still, v, w = tt.still(world, top.body)
        base_still, bv, bw = tt.still(world, base)
        return {"offset": float(np.linalg.norm(top.centre_world(world)[:2] - base_pose[:2])),
                "gap": top.bottom_z(world) - base_top, "still": top_still and base_still,
                "v": max(v, bv), "w": max(w, bw), "tilt": tt.tilt_deg(world, base)}

    def success(self, world: World, scene: Scene) -> bool:
        m = self._measure(world, scene)
        return bool(m["offset"] <= scene.params["target_size"] / 2 and -0.005 <= m["gap"] <= 0.015
                    and m["still"] and m["tilt"] < 10.0)

    def failure_reason(self, world: World, scene: Scene) -> str:
        m, half = self._measure(world, scene), scene.params["target_size"] / 2
        if m["tilt"] >= 10.0:
            return f"the bottom block tipped over ({m['tilt']:.0f} deg from upright)"
        if m["offset"] > half:
            return f"the top block is {m['offset']:.3f} m off the bottom block's centre (allowed {half:.3f} m)"
        if not -0.005 <= m["gap"] <= 0.015:
            return f"the top block's bottom is {m['gap'] * 100:.1f} cm from the bottom block's top (allowed -0.5..1.5 cm)"
        if not m["still"]:
            return f"the blocks are still moving (|v| {m['v']:.3f} m/s, |w| {m['w']:.2f} rad/s)"
        return "the success condition was not met"

    def demonstration(self, scene: Scene, world: World, rng: np.random.Generator) -> list[Waypoint]:
        top = self._top(scene)
        base_pose = world.body_pose(scene.objects["target_block"])
        grasp = tt.top_grasp(world, top, rng)
        place_xy = base_pose[:2] + rng.uniform(-0.006, 0.006, size=2)
        base_top = base_pose[2] + scene.params["target_size"] / 2
        place = tt.upright_place_pose(world, top, place_xy, base_top, rng.uniform(-0.3, 0.3), rng)
        return tt.pick_and_place(world, rng, top.body, grasp, place, grip_width=top.width,
                                 attach="block", master="target_block")
