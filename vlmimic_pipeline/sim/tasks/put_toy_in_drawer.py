"""Put a toy figure into an open drawer."""

from __future__ import annotations

import numpy as np

from vlmimic_pipeline.geometry import pose_to_matrix
from vlmimic_pipeline.sim.objects import DRAWER_TRAVEL_M, OBJECTS, asset_path
from vlmimic_pipeline.sim.tasks import _tabletop as tt
from vlmimic_pipeline.sim.tasks.base import Scene, Task, Waypoint, register_task
from vlmimic_pipeline.sim.world import World

# cabinet_drawer.urdf, in the drawer link's frame: the inside of the drawer box, and the cabinet front.
DRAWER_INSIDE_LO, DRAWER_INSIDE_HI = (-0.135, -0.14, 0.172), (0.09, 0.14, 0.262)
CABINET_FRONT_X = -0.15
TOY_LO, TOY_HI = (-0.015, -0.034, -0.046), (0.015, 0.034, 0.047)
CARRY_CLEARANCE_M = 0.02


@register_task("put_toy_in_drawer", horizon="single")
class PutToyInDrawer(Task):
    """Put the toy in the open drawer.

    Task Description: grasp the block-built toy figure by its torso from above, lift it over the
        drawer's front panel and lower it into the open drawer of the small cabinet.
    Randomizations (seen): cabinet footprint centre x 0.72..0.78 m, y -0.03..0.03 m, yaw within +-10 deg;
        the drawer starts open by 85..100 % of its 0.18 m travel; the toy stands beside the open
        drawer (0.24..0.28 m to the cabinet's left or right, 0.30..0.40 m in front of its centre),
        facing the robot within +-15 deg.
    Randomizations (unseen): cabinet yaw within +-20 deg, x 0.70..0.80 m; drawer open 75..100 %; the toy
        scaled 0.85..1.15 and recoloured, turned within +-30 deg; 1-3 distractors (primitives, or pool
        objects with an object pool) clear of the cabinet, the open drawer, the toy and the carry path.
    Success Conditions: the toy's centre lies inside the drawer's box (drawer frame: x -0.135..0.09,
        y -0.14..0.14, z 0.172..0.262 m) and the toy is nearly still (|v| < 0.03 m/s, |w| < 0.3 rad/s).
    """

    description = "put the toy in the drawer"
    subtasks = ("grasp the toy", "put the toy in the drawer")
    environments = ("seen", "unseen")

    def build(self, world: World, rng: np.random.Generator, env: str = "seen", *,
              object_pool=None) -> Scene:
        self.check_env(env)
        unseen = env == "unseen"
        cab_xy = rng.uniform([0.70, -0.03], [0.80, 0.03]) if unseen else rng.uniform([0.72, -0.03], [0.78, 0.03])
        cab_yaw = np.radians(rng.uniform(-20, 20) if unseen else rng.uniform(-10, 10))
        fraction = rng.uniform(0.75, 1.0) if unseen else rng.uniform(0.85, 1.0)
        spec = OBJECTS["cabinet"]
        cabinet = world.load_object("cabinet", spec.path, [*cab_xy, 0.0, *tt.yaw_quat(cab_yaw)], fixed=True)
        world.set_instance(cabinet, "cabinet", links=[-1])
        world.set_instance(cabinet, "drawer", links=["drawer", "drawer_handle"])
        world.set_joint_position(cabinet, "drawer_joint", fraction * DRAWER_TRAVEL_M, initial=True)

        T_cab = pose_to_matrix(world.body_pose(cabinet))
        side = 1.0 if rng.random() < 0.5 else -1.0
        local = np.array([-rng.uniform(0.30, 0.40), side * rng.uniform(0.24, 0.28), 0.0])
        toy_xy = (T_cab[:3, :3] @ local + T_cab[:3, 3])[:2]
        scale = float(rng.uniform(0.85, 1.15)) if unseen else 1.0
        rgba = tt.PALETTE[("red", "green", "purple", "cyan")[int(rng.integers(4))]] if unseen else None
        toy_yaw = cab_yaw + np.radians(rng.uniform(-30, 30) if unseen else rng.uniform(-15, 15))
        path = asset_path("toy.urdf")
        toy = world.load_object("toy", path, [*toy_xy, -TOY_LO[2] * scale + 0.001, *tt.yaw_quat(toy_yaw)],
                                scale=scale, rgba=rgba)
        world.set_instance(toy, "toy")
        objects = {"toy": toy, "cabinet": cabinet, "drawer": cabinet}
        urdfs = {"toy": str(path), "cabinet": str(spec.path), "drawer": str(spec.path)}
        if unseen:
            keepout = tt.Keepout()
            keepout.add_disc(cab_xy, 0.26)
            drawer_xy = (T_cab[:3, :3] @ [-0.25, 0.0, 0.0] + T_cab[:3, 3])[:2]
            keepout.add_disc(drawer_xy, 0.2)
            keepout.add_disc(toy_xy, 0.08)
            keepout.add_path(toy_xy, drawer_xy, 0.08)
            distractors = tt.add_distractors(world, rng, keepout, object_pool, taken_labels=set(objects))
            objects.update(distractors.objects)
            urdfs.update(distractors.urdfs)
        return Scene(
            task_id=self.id, env=env, seed=None, objects=objects, urdfs=urdfs,
            parts={"drawer": (cabinet, "drawer"), "handle": (cabinet, "drawer_handle")},
            joints={"drawer": (cabinet, "drawer_joint")},
            params={"toy_corners": tt.box_corners(np.asarray(TOY_LO) * scale, np.asarray(TOY_HI) * scale).tolist(),
                    "toy_scale": scale, "drawer_open": float(fraction * DRAWER_TRAVEL_M),
                    "distractors": sorted(set(objects) - {"toy", "cabinet", "drawer"})},
        )

    def _inside(self, world: World, scene: Scene) -> tuple[np.ndarray, float]:
        """The toy's centre in the drawer frame and how far it is outside the drawer box (<= 0: inside)."""
        body, link = scene.parts["drawer"]
        T_drawer = pose_to_matrix(world.link_pose(body, link))
        local = (world.body_pose(scene.objects["toy"])[:3] - T_drawer[:3, 3]) @ T_drawer[:3, :3]
        outside = float(np.max(np.maximum(np.asarray(DRAWER_INSIDE_LO) - local, local - np.asarray(DRAWER_INSIDE_HI))))
        return local, outside

    def success(self, world: World, scene: Scene) -> bool:
        _, outside = self._inside(world, scene)
        return bool(outside <= 0.0 and tt.still(world, scene.objects["toy"])[0])

    def failure_reason(self, world: World, scene: Scene) -> str:
        local, outside = self._inside(world, scene)
        if outside > 0.0:
            return (f"the toy's centre is {outside * 100:.1f} cm outside the drawer's box "
                    f"(drawer frame x {local[0]:.3f}, y {local[1]:.3f}, z {local[2]:.3f} m)")
        _, v, w = tt.still(world, scene.objects["toy"])
        return f"the toy is still moving (|v| {v:.3f} m/s, |w| {w:.2f} rad/s)"

    def demonstration(self, scene: Scene, world: World, rng: np.random.Generator) -> list[Waypoint]:
        toy_body = scene.objects["toy"]
        scale = scene.params["toy_scale"]
        toy = tt.Graspable(toy_body, scene.urdfs["toy"], np.asarray(scene.params["toy_corners"]), 0,
                           (TOY_HI[0] - TOY_LO[0]) * scale)
        grasp = tt.top_grasp(world, toy, rng, depth_m=0.040 * scale)      # torso, palm above the head
        body, link = scene.parts["drawer"]
        T_drawer = pose_to_matrix(world.link_pose(body, link))
        q = scene.params["drawer_open"]
        # The middle of the part of the drawer outside the cabinet; the toy's long side along the drawer's y.
        x = 0.5 * (DRAWER_INSIDE_LO[0] + CABINET_FRONT_X + q) + rng.uniform(-0.01, 0.01)
        target_xy = (T_drawer[:3, :3] @ [x, rng.uniform(-0.05, 0.05), 0.0] + T_drawer[:3, 3])[:2]
        drawer_yaw = np.arctan2(T_drawer[1, 0], T_drawer[0, 0])
        toy_yaw = tt.yaw_of(world.body_pose(toy_body))
        turn = min((drawer_yaw + np.pi / 2 - toy_yaw, drawer_yaw - np.pi / 2 - toy_yaw),
                   key=lambda a: abs((a + np.pi) % (2 * np.pi) - np.pi)) + rng.normal(0, np.radians(4))
        floor = T_drawer[2, 3] + DRAWER_INSIDE_LO[2]
        place = tt.upright_place_pose(world, toy, target_xy, floor, turn, rng)
        rim = T_drawer[2, 3] + 0.29                       # top of the drawer's front panel
        toy_below_tcp = grasp[2] - toy.bottom_z(world)
        carry = rim + toy_below_tcp + CARRY_CLEARANCE_M + rng.uniform(0.0, 0.03)
        return tt.pick_and_place(world, rng, toy_body, grasp, place, grip_width=toy.width,
                                 attach="toy", master="drawer", carry_height=carry)
