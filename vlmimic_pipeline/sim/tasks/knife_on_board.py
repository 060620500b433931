"""Lay a knife on a cutting board."""

from __future__ import annotations

import numpy as np

from vlmimic_pipeline.geometry import pose_to_matrix
from vlmimic_pipeline.sim.objects import asset_path
from vlmimic_pipeline.sim.tasks import _tabletop as tt
from vlmimic_pipeline.sim.tasks.base import Scene, Task, Waypoint, register_task
from vlmimic_pipeline.sim.world import World

BOARD_SIZE = (0.32, 0.18, 0.02)
HANDLE_SIZE = (0.10, 0.022, 0.018)
# The knife's outline in its URDF frame (handle centre): handle back end to blade tip, bottom to top.
KNIFE_LO, KNIFE_HI = (-0.05, -0.014, -0.009), (0.20, 0.014, 0.009)
SEEN_BOARD_X, SEEN_BOARD_Y = (0.52, 0.62), (0.05, 0.18)
SEEN_KNIFE_X, SEEN_KNIFE_Y = (0.36, 0.48), (-0.24, -0.10)


@register_task("knife_on_board", horizon="single")
class KnifeOnBoard(Task):
    """Put the knife on the cutting board.

    Task Description: grasp the knife by its black handle from above, carry it over the green cutting
        board and lay it flat on the board, along the board's length.
    Randomizations (seen): board centre x 0.52..0.62 m, y 0.05..0.18 m, its length within +-20 deg
        of world x; knife handle centre x 0.36..0.48 m, y -0.24..-0.10 m, blade pointing away from the
        robot within +-40 deg of world x.
    Randomizations (unseen): the sides swapped at random (board on the left or right), board yaw
        +-35 deg, board scaled 0.9..1.15 and recoloured, knife scaled 0.85..1.1, knife yaw +-55 deg;
        1-3 distractors (primitives, or pool objects with an object pool) clear of board, knife and path.
    Success Conditions: every corner of the knife's outline lies within the board's top face (in the
        board frame, xy), the knife's bottom is -0.5..1.5 cm from the board's top face, and the knife
        is nearly still (|v| < 0.03 m/s, |w| < 0.3 rad/s).
    """

    description = "put the knife on the cutting board"
    subtasks = ("grasp the knife by its handle", "lay the knife on the cutting board")
    environments = ("seen", "unseen")

    def build(self, world: World, rng: np.random.Generator, env: str = "seen", *,
              object_pool=None) -> Scene:
        self.check_env(env)
        unseen = env == "unseen"
        board_xy = rng.uniform([SEEN_BOARD_X[0], SEEN_BOARD_Y[0]], [SEEN_BOARD_X[1], SEEN_BOARD_Y[1]])
        knife_xy = rng.uniform([SEEN_KNIFE_X[0], SEEN_KNIFE_Y[0]], [SEEN_KNIFE_X[1], SEEN_KNIFE_Y[1]])
        board_yaw = np.radians(rng.uniform(-20, 20))
        knife_yaw = np.radians(rng.uniform(-40, 40))
        board_scale = knife_scale = 1.0
        board_rgba = None
        if unseen:
            board_xy[0] += rng.uniform(-0.06, 0.06)
            knife_xy[0] += rng.uniform(-0.04, 0.08)
            if rng.random() < 0.5:                     # board on the robot's right, knife on its left
                board_xy[1], knife_xy[1] = -board_xy[1], -knife_xy[1]
            board_yaw = np.radians(rng.uniform(-35, 35))
            knife_yaw = np.radians(rng.uniform(-55, 55))
            board_scale, knife_scale = float(rng.uniform(0.9, 1.15)), float(rng.uniform(0.85, 1.1))
            board_rgba = tt.PALETTE[("white", "yellow", "blue", "black")[int(rng.integers(4))]]
        board_path, knife_path = asset_path("cutting_board.urdf"), asset_path("knife.urdf")
        board_size = np.asarray(BOARD_SIZE) * board_scale
        board = world.load_object("cutting_board", board_path, [*board_xy, board_size[2] / 2, *tt.yaw_quat(board_yaw)],
                                  scale=board_scale, rgba=board_rgba)
        knife = world.load_object("knife", knife_path,
                                  [*knife_xy, HANDLE_SIZE[2] * knife_scale / 2 + 0.001, *tt.yaw_quat(knife_yaw)],
                                  scale=knife_scale)
        world.set_instance(knife, "knife")
        world.set_instance(board, "cutting_board")
        objects = {"knife": knife, "cutting_board": board}
        urdfs = {"knife": str(knife_path), "cutting_board": str(board_path)}
        if unseen:
            keepout = tt.Keepout()
            keepout.add_disc(board_xy, 0.5 * float(np.hypot(*board_size[:2])) + 0.02)
            keepout.add_disc(knife_xy, 0.22 * knife_scale)
            keepout.add_path(knife_xy, board_xy, 0.12)
            distractors = tt.add_distractors(world, rng, keepout, object_pool, taken_labels=set(objects))
            objects.update(distractors.objects)
            urdfs.update(distractors.urdfs)
        corners = tt.box_corners(np.asarray(KNIFE_LO) * knife_scale, np.asarray(KNIFE_HI) * knife_scale)
        return Scene(
            task_id=self.id, env=env, seed=None, objects=objects, urdfs=urdfs,
            params={"board_size": board_size.tolist(), "knife_corners": corners.tolist(),
                    "handle_width": HANDLE_SIZE[1] * knife_scale, "handle_height": HANDLE_SIZE[2] * knife_scale,
                    "distractors": sorted(set(objects) - {"knife", "cutting_board"})},
        )

    def _measure(self, world: World, scene: Scene) -> dict:
        knife, board = scene.objects["knife"], scene.objects["cutting_board"]
        half = np.asarray(scene.params["board_size"]) / 2
        corners = tt.corners_in_world(world, knife, scene.params["knife_corners"])
        T_board = pose_to_matrix(tt.urdf_pose(world, board))
        local = (corners - T_board[:3, 3]) @ T_board[:3, :3]
        outside = float(np.max(np.abs(local[:, :2]) - half[:2]))    # > 0: some corner is off the board
        gap = float(local[:, 2].min() - half[2])
        is_still, v, w = tt.still(world, knife)
        return {"outside": outside, "gap": gap, "still": is_still, "v": v, "w": w}

    def success(self, world: World, scene: Scene) -> bool:
        m = self._measure(world, scene)
        return bool(m["outside"] <= 0.0 and -0.005 <= m["gap"] <= 0.015 and m["still"])

    def failure_reason(self, world: World, scene: Scene) -> str:
        m = self._measure(world, scene)
        if m["outside"] > 0.0:
            return f"the knife reaches {m['outside'] * 100:.1f} cm beyond the board's outline"
        if not -0.005 <= m["gap"] <= 0.015:
            return f"the knife's bottom is {m['gap'] * 100:.1f} cm from the board's top (allowed -0.5..1.5 cm)"
        if not m["still"]:
            return f"the knife is still moving (|v| {m['v']:.3f} m/s, |w| {m['w']:.2f} rad/s)"
        return "the success condition was not met"

    def demonstration(self, scene: Scene, world: World, rng: np.random.Generator) -> list[Waypoint]:
        knife_body, board_body = scene.objects["knife"], scene.objects["cutting_board"]
        width, height = scene.params["handle_width"], scene.params["handle_height"]
        handle = tt.graspable_from_box(knife_body, scene.urdfs["knife"], [HANDLE_SIZE[0], width, height])
        handle.corners = tt.box_corners([-0.05 * width / HANDLE_SIZE[1], -width / 2, -height / 2],
                                        [0.05 * width / HANDLE_SIZE[1], width / 2, height / 2])
        grasp = tt.top_grasp(world, handle, rng, depth_m=height * rng.uniform(0.4, 0.6))
        # Blade along the board's long axis, the knife's outline centred on the board (either direction).
        T_board = pose_to_matrix(tt.urdf_pose(world, board_body))
        board_yaw = np.arctan2(T_board[1, 0], T_board[0, 0])
        knife_yaw = tt.yaw_of(tt.urdf_pose(world, knife_body))
        turn = min((board_yaw - knife_yaw, board_yaw + np.pi - knife_yaw),
                   key=lambda a: abs((a + np.pi) % (2 * np.pi) - np.pi)) + rng.normal(0, np.radians(3))
        outline = tt.Graspable(knife_body, scene.urdfs["knife"], np.asarray(scene.params["knife_corners"]), 1, width)
        board_top = T_board[2, 3] + scene.params["board_size"][2] / 2
        place_xy = T_board[:2, 3] + T_board[:2, :2] @ rng.uniform([-0.012, -0.012], [0.012, 0.012])
        place = tt.upright_place_pose(world, outline, place_xy, board_top, turn, rng)
        return tt.pick_and_place(world, rng, knife_body, grasp, place, grip_width=width,
                                 attach="knife", master="cutting_board")
