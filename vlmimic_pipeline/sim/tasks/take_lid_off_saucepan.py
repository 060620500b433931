"""Take the lid off a saucepan and put it down beside it."""

from __future__ import annotations

import numpy as np

from vlmimic_pipeline.sim.objects import asset_path
from vlmimic_pipeline.sim.tasks import _tabletop as tt
from vlmimic_pipeline.sim.tasks.base import Scene, Task, Waypoint, register_task
from vlmimic_pipeline.sim.world import World

PAN_RADIUS_M, PAN_HEIGHT_M, HANDLE_REACH_M = 0.09, 0.08, 0.21
LID_RADIUS_M, LID_HALF_THICKNESS_M = 0.095, 0.003
KNOB_CENTRE_M, KNOB_RADIUS_M = 0.028, 0.012          # knob centre height above the lid frame
SEEN_X, SEEN_Y = (0.50, 0.60), (-0.10, 0.04)
PLACE_BOX_X, PLACE_BOX_Y = (0.33, 0.76), (-0.30, 0.30)
MAX_LID_HEIGHT_M = 0.015
MAX_TILT_DEG = 10.0


@register_task("take_lid_off_saucepan", horizon="single")
class TakeLidOffSaucepan(Task):
    """Take the lid off the saucepan.

    Task Description: grasp the lid's black knob from above, lift the lid off the saucepan's rim and put
        it down flat on the table beside the pan.
    Randomizations (seen): pan centre x 0.50..0.60 m, y -0.10..0.04 m, handle pointing within +-30 deg
        of world +y or -y (side chosen at random); the demonstrator's put-down spot is a free table spot
        3-6 cm beside the pan, away from the handle (chosen at build time, kept in the scene params).
    Randomizations (unseen): pan centre x 0.46..0.64 m, y -0.14..0.08 m, handle yaw uniform; pan and lid
        scaled together 0.85..1.1, the pan recoloured; 1-3 distractors (primitives, or pool objects with an
        object pool) clear of the pan, its handle, the put-down spot and the path to it.
    Success Conditions: the lid lies flat (tilt < 10 deg) with its bottom at most 1.5 cm above the table,
        its centre is farther from the pan's axis than the two radii together minus 1 cm (it does not
        overlap the pan), and it is nearly still (|v| < 0.03 m/s, |w| < 0.3 rad/s).
    """

    description = "take the lid off the saucepan"
    subtasks = ("grasp the lid's knob", "lift the lid off and put it on the table")
    environments = ("seen", "unseen")

    def build(self, world: World, rng: np.random.Generator, env: str = "seen", *,
              object_pool=None) -> Scene:
        self.check_env(env)
        unseen = env == "unseen"
        x_range, y_range = ((0.46, 0.64), (-0.14, 0.08)) if unseen else (SEEN_X, SEEN_Y)
        scale = float(rng.uniform(0.85, 1.1)) if unseen else 1.0
        pan_rgba = tt.PALETTE[("red", "blue", "white", "green")[int(rng.integers(4))]] if unseen else None
        while True:
            xy = rng.uniform([x_range[0], y_range[0]], [x_range[1], y_range[1]])
            if unseen:
                handle_yaw = float(rng.uniform(-np.pi, np.pi))
            else:
                handle_yaw = float(np.radians(rng.choice([90.0, -90.0]) + rng.uniform(-30, 30)))
            place = self._put_down_spot(rng, xy, handle_yaw, scale)
            if place is not None:
                break
        pan_path, lid_path = asset_path("saucepan.urdf"), asset_path("saucepan_lid.urdf")
        pan = world.load_object("saucepan", pan_path, [*xy, 0.0005, *tt.yaw_quat(handle_yaw)], scale=scale, rgba=pan_rgba)
        lid_z = (PAN_HEIGHT_M + LID_HALF_THICKNESS_M) * scale + 0.0005
        lid = world.load_object("lid", lid_path, [*xy, lid_z, *tt.yaw_quat(rng.uniform(-np.pi, np.pi))],
                                scale=scale)
        world.set_instance(pan, "saucepan")
        world.set_instance(lid, "lid")
        objects = {"lid": lid, "saucepan": pan}
        urdfs = {"lid": str(lid_path), "saucepan": str(pan_path)}
        if unseen:
            keepout = tt.Keepout()
            keepout.add_disc(xy, (PAN_RADIUS_M + 0.02) * scale)
            handle_end = xy + HANDLE_REACH_M * scale * np.array([np.cos(handle_yaw), np.sin(handle_yaw)])
            keepout.add_path(xy, handle_end, 0.03)
            keepout.add_disc(place, (LID_RADIUS_M + 0.03) * scale)
            keepout.add_path(xy, place, LID_RADIUS_M * scale)
            distractors = tt.add_distractors(world, rng, keepout, object_pool, taken_labels=set(objects))
            objects.update(distractors.objects)
            urdfs.update(distractors.urdfs)
        return Scene(
            task_id=self.id, env=env, seed=None, objects=objects, urdfs=urdfs,
            params={"pan_radius": PAN_RADIUS_M * scale, "lid_radius": LID_RADIUS_M * scale,
                    "lid_half_thickness": LID_HALF_THICKNESS_M * scale, "knob_centre": KNOB_CENTRE_M * scale,
                    "knob_width": 2 * KNOB_RADIUS_M * scale, "put_down_xy": place.tolist(),
                    "distractors": sorted(set(objects) - {"lid", "saucepan"})},
        )

    @staticmethod
    def _put_down_spot(rng, pan_xy, handle_yaw: float, scale: float):
        """A table spot for the lid 3-6 cm beside the pan, at least 70 deg away from the handle, in reach."""
        for _ in range(60):
            angle = rng.uniform(-np.pi, np.pi)
            if abs((angle - handle_yaw + np.pi) % (2 * np.pi) - np.pi) < np.radians(70):
                continue
            distance = (PAN_RADIUS_M + LID_RADIUS_M) * scale + rng.uniform(0.03, 0.06)
            spot = np.asarray(pan_xy) + distance * np.array([np.cos(angle), np.sin(angle)])
            margin = LID_RADIUS_M * scale * 0.5
            if PLACE_BOX_X[0] + margin <= spot[0] <= PLACE_BOX_X[1] - margin and \
                    PLACE_BOX_Y[0] + margin <= spot[1] <= PLACE_BOX_Y[1] - margin:
                return spot
        return None

    def _measure(self, world: World, scene: Scene) -> dict:
        lid, pan = scene.objects["lid"], scene.objects["saucepan"]
        lid_pose = world.body_pose(lid)
        is_still, v, w = tt.still(world, lid)
        return {"height": float(lid_pose[2] - scene.params["lid_half_thickness"]),
                "tilt": tt.tilt_deg(world, lid), "still": is_still, "v": v, "w": w,
                "distance": float(np.linalg.norm(lid_pose[:2] - tt.urdf_pose(world, pan)[:2]))}

    def _clear_distance(self, scene: Scene) -> float:
        return scene.params["pan_radius"] + scene.params["lid_radius"] - 0.01

    def success(self, world: World, scene: Scene) -> bool:
        m = self._measure(world, scene)
        return bool(m["tilt"] < MAX_TILT_DEG and m["height"] <= MAX_LID_HEIGHT_M
                    and m["distance"] >= self._clear_distance(scene) and m["still"])

    def failure_reason(self, world: World, scene: Scene) -> str:
        m = self._measure(world, scene)
        if m["distance"] < self._clear_distance(scene):
            return f"the lid's centre is {m['distance']:.3f} m from the pan's axis: it still overlaps the pan " \
                   f"(needs >= {self._clear_distance(scene):.3f} m)"
        if m["height"] > MAX_LID_HEIGHT_M:
            return f"the lid's bottom is {m['height'] * 100:.1f} cm above the table (allowed 1.5 cm)"
        if m["tilt"] >= MAX_TILT_DEG:
            return f"the lid is tilted {m['tilt']:.0f} deg (allowed {MAX_TILT_DEG:.0f})"
        if not m["still"]:
            return f"the lid is still moving (|v| {m['v']:.3f} m/s, |w| {m['w']:.2f} rad/s)"
        return "the success condition was not met"

    def demonstration(self, scene: Scene, world: World, rng: np.random.Generator) -> list[Waypoint]:
        lid = scene.objects["lid"]
        knob_width, knob_centre = scene.params["knob_width"], scene.params["knob_centre"]
        r, half = scene.params["lid_radius"], scene.params["lid_half_thickness"]
        knob = tt.graspable_from_box(lid, scene.urdfs["lid"], [knob_width, knob_width, 0.02 * knob_width / 0.024])
        knob.corners = knob.corners + np.array([0.0, 0.0, knob_centre])
        grasp = tt.top_grasp(world, knob, rng, depth_m=rng.uniform(0.004, 0.008))
        outline = tt.Graspable(lid, scene.urdfs["lid"], tt.box_corners([-r, -r, -half], [r, r, knob_centre + 0.01]),
                               0, knob_width)
        place_xy = np.asarray(scene.params["put_down_xy"]) + rng.uniform(-0.01, 0.01, size=2)
        place = tt.upright_place_pose(world, outline, place_xy, 0.0, rng.uniform(-0.5, 0.5), rng)
        # Lift well clear of the rim before moving sideways.
        carry = float(tt.urdf_pose(world, lid)[2] + knob_centre + rng.uniform(0.10, 0.14))
        return tt.pick_and_place(world, rng, lid, grasp, place, grip_width=knob_width,
                                 attach="lid", master="saucepan", carry_height=carry)
