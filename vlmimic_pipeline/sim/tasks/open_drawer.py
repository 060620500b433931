"""Open the drawer of a small cabinet by its handle."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from vlmimic_pipeline.geometry import pose_to_matrix
from vlmimic_pipeline.sim.objects import OBJECTS
from vlmimic_pipeline.sim.tasks._articulated import add_distractors, keepout_in, pick_colour
from vlmimic_pipeline.sim.tasks.base import Scene, Task, Waypoint, frame_from_axes, offset_pose, register_task
from vlmimic_pipeline.sim.world import World

CABINET_X = (0.70, 0.78)
CABINET_Y = (-0.08, 0.08)
CABINET_YAW_DEG = 10.0
UNSEEN = {"x": (0.72, 0.80), "y": (-0.12, 0.12), "yaw_deg": 18.0, "scale": (0.85, 1.12)}
# Where the drawer slides and the gripper moves, in the cabinet's coordinates at scale 1 (for distractors).
KEEPOUT = ((-0.62, -0.23), (0.17, 0.23))
SUCCESS_FRACTION = 0.6
HANDLE_BAR_M = 0.015
OPEN_WIDTH_M = 0.06


@register_task("open_drawer", horizon="single")
class OpenDrawer(Task):
    """Open the drawer of a small cabinet by its handle.

    Task Description: grasp the drawer's horizontal handle bar from the front and pull the drawer out.
    Randomizations (seen): cabinet footprint centre x 0.70..0.78 m, y -0.08..0.08 m, yaw uniform
        within +-10 deg (front facing the robot at yaw 0); the drawer starts closed.
    Randomizations (unseen): a resized cabinet (uniform scale 0.85..1.12: travel 0.153..0.202 m, bar
        1.3..1.7 cm), another colour (one of six, all links), centre x 0.72..0.80 m, y -0.12..0.12 m, yaw
        within +-18 deg, and 1-3 distractors on the table clear of the drawer's travel and the gripper's
        path (from ``object_pool`` when given, else built-in blocks, plates and cubes).
    Success Conditions: the drawer joint is open by at least 60 % of its travel (0.18 m at scale 1).
    """

    description = "open the drawer"
    subtasks = ("grasp the drawer handle", "pull the drawer open")
    environments = ("seen", "unseen")

    def build(self, world: World, rng: np.random.Generator, env: str = "seen", *,
              object_pool=None) -> Scene:
        self.check_env(env)
        if env == "seen":        # the seen draws stay as they were, so seen scenes are unchanged
            x, y = rng.uniform(CABINET_X[0], CABINET_X[1]), rng.uniform(CABINET_Y[0], CABINET_Y[1])
            yaw = np.radians(rng.uniform(-CABINET_YAW_DEG, CABINET_YAW_DEG))
            scale, rgba = 1.0, None
        else:
            x, y = rng.uniform(*UNSEEN["x"]), rng.uniform(*UNSEEN["y"])
            yaw = np.radians(rng.uniform(-UNSEEN["yaw_deg"], UNSEEN["yaw_deg"]))
            scale, rgba = float(rng.uniform(*UNSEEN["scale"])), pick_colour(rng)
        spec = OBJECTS["cabinet"]
        cabinet = world.load_object("cabinet", spec.path, [x, y, 0.0, *Rotation.from_euler("z", yaw).as_quat()],
                                    fixed=True, scale=scale, rgba=rgba)
        world.set_instance(cabinet, "cabinet", links=[-1])
        world.set_instance(cabinet, "drawer", links=["drawer", "drawer_handle"])
        world.set_joint_position(cabinet, "drawer_joint", 0.0, initial=True)
        objects, urdfs = {"cabinet": cabinet, "drawer": cabinet}, {"cabinet": str(spec.path), "drawer": str(spec.path)}
        if env == "unseen":
            lo, hi = (np.asarray(v) * scale for v in KEEPOUT)
            bodies, paths = add_distractors(world, rng, [keepout_in((x, y), yaw, lo, hi)], object_pool=object_pool)
            objects.update(bodies)
            urdfs.update(paths)
        return Scene(
            task_id=self.id, env=env, seed=None, objects=objects, urdfs=urdfs,
            parts={"drawer": (cabinet, "drawer"), "handle": (cabinet, "drawer_handle")},
            joints={"drawer": (cabinet, "drawer_joint")},
            params={"travel": float(np.diff(world.joint_limits(cabinet, "drawer_joint"))[0]),
                    "success_fraction": SUCCESS_FRACTION, "scale": scale},
        )

    def success(self, world: World, scene: Scene) -> bool:
        body, joint = scene.joints["drawer"]
        return world.joint_fraction(body, joint) >= scene.params["success_fraction"]

    def failure_reason(self, world: World, scene: Scene) -> str:
        fraction = world.joint_fraction(*scene.joints["drawer"])
        return (f"the drawer is open {fraction * scene.params['travel'] * 100:.1f} cm of its "
                f"{scene.params['travel'] * 100:.1f} cm travel ({fraction:.0%}), below the "
                f"{scene.params['success_fraction']:.0%} needed")

    def demonstration(self, scene: Scene, world: World, rng: np.random.Generator) -> list[Waypoint]:
        body, handle_link = scene.parts["handle"]
        T_world_handle = pose_to_matrix(world.link_pose(body, handle_link))
        T_world_cabinet = pose_to_matrix(world.body_pose(body))
        into_cabinet = T_world_cabinet[:3, 0]          # the drawer front faces -x of the cabinet
        bar_axis = T_world_handle[:3, 1]
        pace = 1.0 / rng.uniform(0.8, 1.2)
        scale = scene.params.get("scale", 1.0)

        # Approach roughly along +x of the cabinet (into it), tilted by up to ~10 deg.
        turn = Rotation.from_euler("zy", [rng.uniform(-10, 10), rng.uniform(-6, 6)], degrees=True)
        approach = turn.apply(into_cabinet)
        grasp_point = T_world_handle[:3, 3] + bar_axis * rng.uniform(-0.02, 0.02) * scale \
            + np.array([0, 0, rng.uniform(-0.003, 0.003)]) + approach * rng.uniform(-0.004, 0.002)
        grasp = frame_from_axes(approach, [0, 0, -1], grasp_point)    # fingers close vertically

        pregrasp = offset_pose(grasp, -approach * rng.uniform(0.09, 0.12))
        start = offset_pose(grasp, -approach * rng.uniform(0.22, 0.28)
                            + np.array([rng.uniform(-0.04, 0.04), rng.uniform(-0.06, 0.06), rng.uniform(0.08, 0.14)]))
        pull = -into_cabinet * rng.uniform(0.13, 0.16) * scale     # 72..89 % of the travel
        pulled = offset_pose(grasp, pull)
        backed_off = offset_pose(pulled, -approach * rng.uniform(0.07, 0.10))
        retreat = offset_pose(backed_off, [0, 0, rng.uniform(0.05, 0.08)])

        return [
            Waypoint(start, OPEN_WIDTH_M, 0.0, name="start"),
            Waypoint(pregrasp, OPEN_WIDTH_M, 1.3 * pace, name="pregrasp"),
            Waypoint(grasp, OPEN_WIDTH_M, 0.8 * pace, name="grasp"),
            Waypoint(grasp, HANDLE_BAR_M * scale, 0.4 * pace, attach="drawer", master="cabinet", name="close"),
            Waypoint(pulled, HANDLE_BAR_M * scale, 1.5 * pace, attach="drawer", name="pull"),
            Waypoint(pulled, OPEN_WIDTH_M, 0.3 * pace, attach=None, name="open"),
            Waypoint(backed_off, OPEN_WIDTH_M, 0.6 * pace, name="back_off"),
            Waypoint(retreat, OPEN_WIDTH_M, 0.5 * pace, name="retreat"),
        ]
