"""Press a push button down with the fingertips."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from vlmimic_pipeline.sim.objects import asset_path
from vlmimic_pipeline.sim.tasks._articulated import add_distractors, keepout_in, pick_colour, yaw_quat
from vlmimic_pipeline.sim.tasks.base import Scene, Task, Waypoint, frame_from_axes, offset_pose, register_task
from vlmimic_pipeline.sim.world import World

LAYOUT = {"seen": {"x": (0.45, 0.65), "y": (-0.20, 0.20)},
          "unseen": {"x": (0.38, 0.72), "y": (-0.28, 0.28), "scale": (0.8, 1.3)}}
SUCCESS_FRACTION = 0.6
PRESS_FRACTION = (0.8, 0.97)       # how deep the demonstrator pushes, as a fraction of the travel
CAP_HEIGHT_M = 0.02                # the cap's top above its link frame, at scale 1
# Corners of the closed fingertips' pads in the TCP frame (floating_gripper.urdf: pads 2 x 1.8 cm each,
# their ends 7.4 mm past the TCP along the approach).
FINGERTIP_CORNERS = np.array([[sx * 0.01, sy * 0.018, 0.0074] for sx in (-1, 1) for sy in (-1, 1)])
TOUCH_GAP_M = 0.0005               # the lowest fingertip corner stops this far above the cap: no interpenetration
# Where the gripper moves, in the button's coordinates at scale 1 (for distractors).
KEEPOUT = ((-0.16, -0.16), (0.16, 0.16))


@register_task("press_button", horizon="single")
class PressButton(Task):
    """Press the button.

    Task Description: bring the closed fingertips down onto the red cap of the push button (approach
        from above, tilted up to 8 deg) and push it down by most of its 12 mm travel, then lift off.
        The button latches where it is pushed: its joint friction (3 N) is far above the cap's weight and
        there is no spring, so a pressed button stays down (a real push-to-latch button), and success is
        read from the joint position at the end, not from any flag.
    Randomizations (seen): button centre x 0.45..0.65 m, y -0.20..0.20 m, yaw uniform; it starts up; the
        demonstrator presses 80..97 % of the travel, touching the cap within 8 mm of its centre.
    Randomizations (unseen): a resized instance (uniform scale 0.8..1.3: travel 9.6..15.6 mm), another
        colour (one of six, all links), centre x 0.38..0.72 m, y -0.28..0.28 m, and 1-3 distractors on the
        table clear of the gripper's path (from ``object_pool`` when given, else built-in blocks, plates
        and cubes).
    Success Conditions: the button joint is pressed by at least 60 % of its travel.
    """

    description = "press the button"
    subtasks = ("move the fingertips onto the button", "press the button down")
    environments = ("seen", "unseen")

    def build(self, world: World, rng: np.random.Generator, env: str = "seen", *,
              object_pool=None) -> Scene:
        self.check_env(env)
        layout = LAYOUT[env]
        x, y = rng.uniform(*layout["x"]), rng.uniform(*layout["y"])
        yaw = float(rng.uniform(-np.pi, np.pi))
        scale = float(rng.uniform(*layout["scale"])) if "scale" in layout else 1.0
        rgba = pick_colour(rng) if env == "unseen" else None
        path = asset_path("button.urdf")
        body = world.load_object("base", path, [x, y, 0.0, *yaw_quat(yaw)], fixed=True, scale=scale, rgba=rgba)
        world.set_instance(body, "base", links=[-1])
        world.set_instance(body, "button", links=["button"])
        world.set_joint_position(body, "button_joint", 0.0, initial=True)
        objects, urdfs = {"base": body, "button": body}, {"base": str(path), "button": str(path)}
        if env == "unseen":
            lo, hi = (np.asarray(v) * scale for v in KEEPOUT)
            bodies, paths = add_distractors(world, rng, [keepout_in((x, y), yaw, lo, hi)], object_pool=object_pool)
            objects.update(bodies)
            urdfs.update(paths)
        return Scene(
            task_id=self.id, env=env, seed=None, objects=objects, urdfs=urdfs,
            parts={"button": (body, "button")}, joints={"button": (body, "button_joint")},
            params={"success_fraction": SUCCESS_FRACTION, "scale": scale,
                    "travel": float(np.diff(world.joint_limits(body, "button_joint"))[0])},
        )

    def success(self, world: World, scene: Scene) -> bool:
        return world.joint_fraction(*scene.joints["button"]) >= scene.params["success_fraction"]

    def failure_reason(self, world: World, scene: Scene) -> str:
        fraction = world.joint_fraction(*scene.joints["button"])
        return (f"the button is pressed {fraction * scene.params['travel'] * 1000:.1f} mm of its "
                f"{scene.params['travel'] * 1000:.1f} mm travel ({fraction:.0%}), below the "
                f"{scene.params['success_fraction']:.0%} needed")

    def demonstration(self, scene: Scene, world: World, rng: np.random.Generator) -> list[Waypoint]:
        body, link = scene.parts["button"]
        cap = world.link_pose(body, link)
        scale, travel = scene.params["scale"], scene.params["travel"]
        pace = 1.0 / rng.uniform(0.8, 1.2)
        tilt = Rotation.from_euler("zx", [rng.uniform(-np.pi, np.pi), rng.uniform(0.0, 8.0)], degrees=[False, True])
        approach = tilt.apply([0.0, 0.0, -1.0])
        closing = Rotation.from_euler("z", rng.uniform(-np.pi, np.pi)).apply([1.0, 0.0, 0.0])
        top = cap[:3] + np.array([0.0, 0.0, CAP_HEIGHT_M * scale])
        touch = frame_from_axes(approach, closing, top + np.append(rng.uniform(-0.008, 0.008, size=2) * scale, 0.0))
        # Lift the TCP until the tilted fingertips' lowest corner just clears the cap's top, so the pads
        # rest on it rather than inside it when physics takes over after the press.
        lowest = (Rotation.from_quat(touch[3:7]).apply(FINGERTIP_CORNERS)[:, 2]).min()
        touch = offset_pose(touch, [0.0, 0.0, TOUCH_GAP_M - lowest])
        pressed = offset_pose(touch, [0.0, 0.0, -travel * rng.uniform(*PRESS_FRACTION)])
        above = offset_pose(touch, [0.0, 0.0, rng.uniform(0.07, 0.10)])
        start = offset_pose(above, [rng.uniform(-0.10, -0.04), rng.uniform(-0.06, 0.06), rng.uniform(0.08, 0.14)])
        lifted = offset_pose(pressed, [rng.uniform(-0.02, 0.0), rng.uniform(-0.02, 0.02), rng.uniform(0.08, 0.12)])
        closed = 0.0
        return [
            Waypoint(start, 0.04, 0.0, name="start"),
            Waypoint(above, closed, 1.2 * pace, name="above"),
            Waypoint(touch, closed, 0.8 * pace, attach="button", master="base", name="touch"),
            Waypoint(pressed, closed, 0.5 * pace, attach="button", name="press"),
            Waypoint(pressed, closed, rng.uniform(0.2, 0.4) * pace, attach=None, name="let_go"),
            Waypoint(lifted, closed, 0.8 * pace, name="lift"),
        ]
