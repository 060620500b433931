"""Pick a cup up off the table."""

from __future__ import annotations

import numpy as np

from vlmimic_pipeline.geometry import pose_to_matrix
from vlmimic_pipeline.sim.objects import asset_path
from vlmimic_pipeline.sim.tasks import _tabletop as tt
from vlmimic_pipeline.sim.tasks.base import Scene, Task, Waypoint, offset_pose, register_task
from vlmimic_pipeline.sim.world import World

CUP_DIAMETER_M, CUP_HEIGHT_M = 0.064, 0.085
SEEN_X, SEEN_Y = (0.40, 0.62), (-0.20, 0.20)
UNSEEN_X, UNSEEN_Y = (0.34, 0.70), (-0.28, 0.28)
LIFT_M = 0.10
HOLD_DISTANCE_M = 0.01


@register_task("pick_up_cup", horizon="single")
class PickUpCup(Task):
    """Pick up the cup.

    Task Description: grasp the teal cup from above across its body and lift it off the table.
    Randomizations (seen): cup centre uniform in x 0.40..0.62 m, y -0.20..0.20 m, yaw uniform.
    Randomizations (unseen): x 0.34..0.70 m, y -0.28..0.28 m; the cup scaled 0.8..1.1 (5.1..7.0 cm wide)
        and recoloured; 1-3 distractors (cube / bar / cylinder) clear of the cup. With an object pool
        the cup is replaced by a graspable pool object (one horizontal extent <= 0.07 m, e.g. a YCB soup
        can; still labelled "cup") and the distractors come from the pool.
    Instruction (unseen, with an object pool): the pool object's name ("pick up the tomato soup can").
    Success Conditions: the cup's bottom is at least 10 cm above where it started, and the cup is held:
        some body labelled "gripper" (demonstrator) or "robot" (evaluation Panda) is within 1 cm of it.
    """

    description = "pick up the cup"
    subtasks = ("grasp the cup", "lift the cup up")
    environments = ("seen", "unseen")

    def build(self, world: World, rng: np.random.Generator, env: str = "seen", *,
              object_pool=None) -> Scene:
        self.check_env(env)
        unseen = env == "unseen"
        x_range, y_range = (UNSEEN_X, UNSEEN_Y) if unseen else (SEEN_X, SEEN_Y)
        xy = rng.uniform([x_range[0], y_range[0]], [x_range[1], y_range[1]])
        yaw = float(rng.uniform(-np.pi, np.pi))
        scale, rgba, pool_cup = 1.0, None, None
        if unseen:
            scale = float(rng.uniform(0.8, 1.1))
            rgba = tt.PALETTE[("red", "white", "yellow", "purple")[int(rng.integers(4))]]
            if object_pool is not None:
                pool_cup = tt.pick_graspable_pool_object(object_pool, rng)
        if pool_cup is not None:
            cup = tt.load_pool_graspable(world, "cup", pool_cup, xy, yaw)
        else:
            path = asset_path("cup.urdf")
            body = world.load_object("cup", path, [*xy, CUP_HEIGHT_M * scale / 2, *tt.yaw_quat(yaw)],
                                     scale=scale, rgba=rgba)
            world.set_instance(body, "cup")
            cup = tt.graspable_from_box(body, str(path), [CUP_DIAMETER_M * scale] * 2 + [CUP_HEIGHT_M * scale])
        objects, urdfs = {"cup": cup.body}, {"cup": cup.urdf}
        if unseen:
            keepout = tt.Keepout()
            keepout.add_disc(xy, 0.5 * float(np.hypot(*np.ptp(cup.corners[:, :2], axis=0))) + 0.08)
            distractors = tt.add_distractors(world, rng, keepout, object_pool, taken_labels=set(objects))
            objects.update(distractors.objects)
            urdfs.update(distractors.urdfs)
        return Scene(
            task_id=self.id, env=env, seed=None, objects=objects, urdfs=urdfs,
            instruction=f"pick up the {pool_cup.instruction_words}" if pool_cup is not None else "",
            params={"cup_width": cup.width, "cup_corners": cup.corners.tolist(), "cup_closing_axis": cup.closing_axis,
                    "cup_start_bottom_z": cup.bottom_z(world), "lift": LIFT_M,
                    "distractors": sorted(set(objects) - {"cup"})},
        )

    def _cup(self, scene: Scene) -> tt.Graspable:
        return tt.Graspable(scene.objects["cup"], scene.urdfs["cup"], np.asarray(scene.params["cup_corners"]),
                            int(scene.params["cup_closing_axis"]), float(scene.params["cup_width"]))

    def _measure(self, world: World, scene: Scene) -> tuple[float, float]:
        cup = self._cup(scene)
        return cup.bottom_z(world) - scene.params["cup_start_bottom_z"], tt.robot_distance(world, cup.body)

    def success(self, world: World, scene: Scene) -> bool:
        lift, distance = self._measure(world, scene)
        return bool(lift >= scene.params["lift"] and distance <= HOLD_DISTANCE_M)

    def failure_reason(self, world: World, scene: Scene) -> str:
        lift, distance = self._measure(world, scene)
        if lift < scene.params["lift"]:
            return f"the cup is {lift * 100:.1f} cm above its start (needs {scene.params['lift'] * 100:.0f} cm)"
        if distance > HOLD_DISTANCE_M:
            return f"the cup is not held: the nearest gripper/robot link is {distance * 100:.1f} cm away"
        return "the success condition was not met"

    def demonstration(self, scene: Scene, world: World, rng: np.random.Generator) -> list[Waypoint]:
        cup = self._cup(scene)
        pace = 1.0 / rng.uniform(0.8, 1.2)
        grasp = tt.top_grasp(world, cup, rng, depth_m=min(0.03, cup.height() / 2))
        down = pose_to_matrix(grasp)[:3, 2]
        pregrasp = offset_pose(grasp, -down * rng.uniform(0.10, 0.14))
        start = offset_pose(grasp, [rng.uniform(-0.18, -0.10), rng.uniform(-0.06, 0.06), rng.uniform(0.22, 0.28)])
        lifted = offset_pose(grasp, [rng.uniform(-0.03, 0.03), rng.uniform(-0.03, 0.03), rng.uniform(0.14, 0.18)])
        grip = cup.width
        return [
            Waypoint(start, tt.OPEN_WIDTH_M, 0.0, name="start"),
            Waypoint(pregrasp, tt.OPEN_WIDTH_M, 1.0 * pace, name="pregrasp"),
            Waypoint(grasp, tt.OPEN_WIDTH_M, 0.7 * pace, name="grasp"),
            Waypoint(grasp, grip, 0.4 * pace, attach="cup", name="close"),
            Waypoint(lifted, grip, 1.2 * pace, attach="cup", name="lift"),
            Waypoint(lifted, grip, 0.5 * pace, attach="cup", name="hold"),
        ]
