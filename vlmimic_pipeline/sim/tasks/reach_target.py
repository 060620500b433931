"""Move the gripper to touch a target marker (free-space motion)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from vlmimic_pipeline.geometry import make_matrix, matrix_to_pose
from vlmimic_pipeline.sim.objects import asset_path
from vlmimic_pipeline.sim.tasks import _tabletop as tt
from vlmimic_pipeline.sim.tasks.base import Scene, Task, Waypoint, offset_pose, register_task
from vlmimic_pipeline.sim.world import World

SEEN_X, SEEN_Y = (0.40, 0.68), (-0.22, 0.22)
UNSEEN_X, UNSEEN_Y = (0.34, 0.74), (-0.30, 0.30)
MARKER_HEIGHT_M, MARKER_RADIUS_M = 0.14, 0.015
TOUCH_DISTANCE_M = 0.01


@register_task("reach_target", horizon="single")
class ReachTarget(Task):
    """Reach the orange target ball.

    Task Description: move the gripper through free space until its fingers touch the orange ball
        that sits on a thin post (the ball passes between the fingertips).
    Randomizations (seen): target foot uniform in x 0.40..0.68 m, y -0.22..0.22 m (ball 14 cm up).
    Randomizations (unseen): x 0.34..0.74 m, y -0.30..0.30 m; the target scaled 0.8..1.3 (ball 11..18 cm
        up, 2.4..3.9 cm across) and recoloured; 1-3 distractors (primitives, or pool objects with an
        object pool) at least 12 cm from the target.
    Instruction (unseen): the target's colour ("reach the pink target").
    Success Conditions: at the end some body labelled "gripper" (demonstrator) or "robot" (evaluation
        Panda) is within 1 cm of the ball (PyBullet closest points between the ball link and that body).
    """

    description = "reach the orange target"
    subtasks = ("reach the orange target",)
    environments = ("seen", "unseen")

    def build(self, world: World, rng: np.random.Generator, env: str = "seen", *,
              object_pool=None) -> Scene:
        self.check_env(env)
        unseen = env == "unseen"
        x_range, y_range = (UNSEEN_X, UNSEEN_Y) if unseen else (SEEN_X, SEEN_Y)
        xy = rng.uniform([x_range[0], y_range[0]], [x_range[1], y_range[1]])
        scale = float(rng.uniform(0.8, 1.3)) if unseen else 1.0
        rgba = tt.PALETTE[("red", "green", "pink", "cyan")[int(rng.integers(4))]] if unseen else None
        path = asset_path("target.urdf")
        target = world.load_object("target", path, [*xy, 0.0, *tt.yaw_quat(rng.uniform(-np.pi, np.pi))],
                                   fixed=True, scale=scale, rgba=rgba)
        world.set_instance(target, "target")
        objects, urdfs = {"target": target}, {"target": str(path)}
        if unseen:
            keepout = tt.Keepout()
            keepout.add_disc(xy, 0.12)
            distractors = tt.add_distractors(world, rng, keepout, object_pool, taken_labels=set(objects))
            objects.update(distractors.objects)
            urdfs.update(distractors.urdfs)
        return Scene(
            task_id=self.id, env=env, seed=None, objects=objects, urdfs=urdfs,
            instruction=f"reach the {tt.colour_of(rgba)} target" if unseen else "",
            parts={"marker": (target, "marker")},
            params={"marker_radius": MARKER_RADIUS_M * scale, "marker_height": MARKER_HEIGHT_M * scale,
                    "touch_distance": TOUCH_DISTANCE_M, "distractors": sorted(set(objects) - {"target"})},
        )

    def _distance(self, world: World, scene: Scene) -> float:
        body, link = scene.parts["marker"]
        return tt.robot_distance(world, body, world.link_index(body, link))

    def success(self, world: World, scene: Scene) -> bool:
        return bool(self._distance(world, scene) <= scene.params["touch_distance"])

    def failure_reason(self, world: World, scene: Scene) -> str:
        distance = self._distance(world, scene)
        shown = "more than 5 cm" if not np.isfinite(distance) else f"{distance * 100:.1f} cm"
        return f"the nearest gripper/robot link is {shown} from the target ball (needs <= 1 cm)"

    def demonstration(self, scene: Scene, world: World, rng: np.random.Generator) -> list[Waypoint]:
        body, link = scene.parts["marker"]
        centre = world.link_pose(body, link)[:3]
        radius = scene.params["marker_radius"]
        pace = 1.0 / rng.uniform(0.8, 1.2)
        # Straight down or tilted by up to 25 deg; the ball ends between the fingertips.
        R = (Rotation.from_euler("z", rng.uniform(-np.pi / 2, np.pi / 2)) * Rotation.from_euler("x", np.pi)
             * Rotation.from_euler("yx", [rng.uniform(-25, 10), rng.uniform(-8, 8)], degrees=True)).as_matrix()
        touch = matrix_to_pose(make_matrix(R, centre + R[:, 2] * rng.uniform(-0.004, 0.002)
                                           + R[:, 0] * rng.uniform(-0.003, 0.003)))
        width = 2 * radius + rng.uniform(0.003, 0.008)          # fingers a few mm clear of the ball
        above = offset_pose(touch, -R[:, 2] * rng.uniform(0.08, 0.12))
        start = offset_pose(touch, [rng.uniform(-0.20, -0.10), rng.uniform(-0.10, 0.10), rng.uniform(0.18, 0.26)])
        # A via point off the straight line gives the path a curve that varies between demos.
        via = 0.5 * (start + above)
        via[:3] += [rng.uniform(-0.04, 0.04), rng.uniform(-0.05, 0.05), rng.uniform(0.0, 0.05)]
        via[3:7] = above[3:7]
        return [
            Waypoint(start, tt.OPEN_WIDTH_M, 0.0, name="start"),
            Waypoint(via, tt.OPEN_WIDTH_M, 0.8 * pace, name="via"),
            Waypoint(above, width, 0.8 * pace, name="above"),
            Waypoint(touch, width, 0.8 * pace, name="touch"),
            Waypoint(touch, width, 0.4 * pace, name="hold"),
        ]
