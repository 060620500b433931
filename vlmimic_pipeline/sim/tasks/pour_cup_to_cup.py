"""Pour beads from one cup into another."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from vlmimic_pipeline.geometry import make_matrix, matrix_to_pose, pose_to_matrix
from vlmimic_pipeline.sim.objects import asset_path
from vlmimic_pipeline.sim.tasks import _tabletop as tt
from vlmimic_pipeline.sim.tasks.base import Scene, Task, Waypoint, frame_from_axes, offset_pose, register_task
from vlmimic_pipeline.sim.world import World

CUP_RADIUS_M, CUP_HEIGHT_M, CUP_WALL_M, CUP_BOTTOM_M = 0.032, 0.085, 0.006, 0.008
PARTICLE_RADIUS_M = 0.007
SUCCESS_FRACTION = 0.6
GRIP_SQUEEZE_M = 0.002      # fingers close 2 mm inside the cup's width: friction holds it while physics runs
# The demonstrator moves a held object once per video frame (15 fps) and physics sub-steps in between, so
# the cup's walls jump each frame; beads stay inside only if a jump stays well below a bead's radius.
MAX_STEP_PER_FRAME_M = 0.0045
FPS = 15.0


def _duration(distance_m: float, minimum_s: float) -> float:
    """Seconds for a min-jerk move of ``distance_m`` whose peak step per frame stays under the limit."""
    return max(minimum_s, 1.875 * distance_m / (MAX_STEP_PER_FRAME_M * FPS))


def _particle_slots(count: int) -> list[tuple[float, float, float]]:
    """Bead centres in the cup's frame: layers of one centre bead and a ring of five, from the bottom up."""
    slots = []
    z = -CUP_HEIGHT_M / 2 + CUP_BOTTOM_M + PARTICLE_RADIUS_M + 0.001
    while len(slots) < count:
        slots.append((0.0, 0.0, z))
        for k in range(5):
            angle = 2 * np.pi * k / 5 + 0.3 * len(slots)
            slots.append((0.0165 * np.cos(angle), 0.0165 * np.sin(angle), z))
        z += 2 * PARTICLE_RADIUS_M + 0.0015
    return slots[:count]


@register_task("pour_cup_to_cup", horizon="single")
class PourCupToCup(Task):
    """Pour the beads from the teal cup into the white cup.

    Task Description: grasp the teal cup (holding 20 light 1.4 cm beads) from the side, lift it, carry
        it beside the wider white cup, tilt it about 120 deg so the beads pour over its rim into the
        white cup, turn it upright again and put it back down where it stood.
    Randomizations (seen): teal cup centre x 0.38..0.48 m, y -0.18..0.0 m; the white cup (the teal cup
        scaled 1.35) 0.13..0.16 m away from it, in a direction within 0..45 deg of world x.
    Randomizations (unseen): teal cup x 0.36..0.50 m, y -0.22..0.06 m, scaled 0.9..1.05 and recoloured;
        the target cup scaled 1.25..1.5 and recoloured, 0.13..0.17 m away within -30..60 deg of world x;
        16..24 beads; 1-3 distractors (primitives, or pool objects with an object pool) clear of both
        cups and the path between them. Physics runs from the first frame (Scene.dynamic).
    Instruction (unseen): both cups' colours ("pour the beads from the green cup into the black cup").
    Success Conditions: at least 60 % of the beads have their centres inside the target cup's inner
        volume (within its inner radius of its axis, between its inner bottom and its rim) and the
        target cup is upright (tilt < 10 deg).
    """

    description = "pour the beads from the teal cup into the white cup"
    subtasks = ("grasp the teal cup", "pour the beads into the white cup")
    environments = ("seen", "unseen")

    def build(self, world: World, rng: np.random.Generator, env: str = "seen", *,
              object_pool=None) -> Scene:
        self.check_env(env)
        unseen = env == "unseen"
        if unseen:
            source_xy = rng.uniform([0.36, -0.22], [0.50, 0.06])
            heading, distance = np.radians(rng.uniform(-30, 60)), rng.uniform(0.13, 0.17)
            source_scale, target_scale = float(rng.uniform(0.9, 1.05)), float(rng.uniform(1.25, 1.5))
            source_rgba = tt.PALETTE[("red", "green", "purple")[int(rng.integers(3))]]
            target_rgba = tt.PALETTE[("yellow", "pink", "cyan", "black")[int(rng.integers(4))]]
            count = int(rng.integers(16, 25))
        else:
            source_xy = rng.uniform([0.38, -0.18], [0.48, 0.0])
            heading, distance = np.radians(rng.uniform(0, 45)), rng.uniform(0.13, 0.16)
            source_scale, target_scale = 1.0, 1.35
            source_rgba, target_rgba = None, tt.PALETTE["white"]
            count = 20
        target_xy = source_xy + distance * np.array([np.cos(heading), np.sin(heading)])
        path = asset_path("cup.urdf")
        source = world.load_object("cup", path, [*source_xy, CUP_HEIGHT_M * source_scale / 2 + 0.0005, 0, 0, 0, 1],
                                   scale=source_scale, rgba=source_rgba)
        target = world.load_object("target_cup", path,
                                   [*target_xy, CUP_HEIGHT_M * target_scale / 2 + 0.0005, 0, 0, 0, 1],
                                   scale=target_scale, rgba=target_rgba)
        world.set_instance(source, "cup")
        world.set_instance(target, "target_cup")
        objects = {"cup": source, "target_cup": target}
        urdfs = {"cup": str(path), "target_cup": str(path)}
        bead_path = asset_path("particle.urdf")
        source_pose = world.body_pose(source)
        particles = []
        for i, slot in enumerate(_particle_slots(count)):
            position = source_pose[:3] + np.asarray(slot) * np.array([source_scale, source_scale, 1.0])
            label = f"particle_{i:02d}"
            body = world.load_object(label, bead_path, [*position, 0, 0, 0, 1])
            world.set_instance(body, "particles")        # one class of thing: perception sees them as one
            objects[label], urdfs[label] = body, str(bead_path)
            particles.append(label)
        if unseen:
            keepout = tt.Keepout()
            keepout.add_disc(source_xy, 0.09)
            keepout.add_disc(target_xy, 0.10)
            keepout.add_path(source_xy - 0.12 * (target_xy - source_xy) / distance, target_xy, 0.08)
            distractors = tt.add_distractors(world, rng, keepout, object_pool, taken_labels=set(objects))
            objects.update(distractors.objects)
            urdfs.update(distractors.urdfs)
        return Scene(
            task_id=self.id, env=env, seed=None, objects=objects, urdfs=urdfs, dynamic=True,
            instruction=(f"pour the beads from the {tt.colour_of(source_rgba)} cup into the "
                         f"{tt.colour_of(target_rgba)} cup") if unseen else "",
            params={"particles": particles, "source_scale": source_scale, "target_scale": target_scale,
                    "success_fraction": SUCCESS_FRACTION,
                    "distractors": sorted(set(objects) - {"cup", "target_cup"} - set(particles))},
        )

    def _count(self, world: World, scene: Scene) -> tuple[int, int, float]:
        s = scene.params["target_scale"]
        T = pose_to_matrix(world.body_pose(scene.objects["target_cup"]))
        inner_r = (CUP_RADIUS_M - CUP_WALL_M) * s
        bottom, rim = (-CUP_HEIGHT_M / 2 + CUP_BOTTOM_M) * s, CUP_HEIGHT_M / 2 * s
        inside = 0
        for label in scene.params["particles"]:
            local = (world.body_pose(scene.objects[label])[:3] - T[:3, 3]) @ T[:3, :3]
            inside += bool(np.hypot(local[0], local[1]) <= inner_r and bottom <= local[2] <= rim)
        return inside, len(scene.params["particles"]), tt.tilt_deg(world, scene.objects["target_cup"])

    def success(self, world: World, scene: Scene) -> bool:
        inside, total, tilt = self._count(world, scene)
        return bool(inside >= scene.params["success_fraction"] * total and tilt < 10.0)

    def failure_reason(self, world: World, scene: Scene) -> str:
        inside, total, tilt = self._count(world, scene)
        if tilt >= 10.0:
            return f"the target cup tipped over ({tilt:.0f} deg from upright)"
        return (f"{inside} of {total} beads ({inside / total:.0%}) are in the target cup "
                f"(needs {scene.params['success_fraction']:.0%})")

    def demonstration(self, scene: Scene, world: World, rng: np.random.Generator) -> list[Waypoint]:
        s, st = scene.params["source_scale"], scene.params["target_scale"]
        radius, half_height = CUP_RADIUS_M * s, CUP_HEIGHT_M * s / 2
        source = world.body_pose(scene.objects["cup"])
        target = world.body_pose(scene.objects["target_cup"])
        towards = target[:2] - source[:2]
        towards /= np.linalg.norm(towards)
        u = np.array([*towards, 0.0])
        pace = 1.0 / rng.uniform(0.85, 1.15)
        # Side grasp: approach along u (towards the target cup), fingers closing horizontally across the cup.
        approach = Rotation.from_euler("z", rng.uniform(-8, 8), degrees=True).apply(u)
        closing = np.cross([0.0, 0.0, 1.0], approach)
        grasp = frame_from_axes(approach, closing, source[:3] + [0, 0, rng.uniform(-0.004, 0.008) * s])
        R_grasp = pose_to_matrix(grasp)[:3, :3]
        width = 2 * radius - GRIP_SQUEEZE_M

        # Tilt about the TCP's y axis (through the cup's centre) so the cup's top swings towards the target.
        tilt = np.radians(rng.uniform(115, 130))
        R_tilted = R_grasp @ Rotation.from_euler("y", tilt).as_matrix()
        lip_cup = np.array([*(radius * towards), half_height])            # the rim point on the target's side
        lip_offset = R_tilted @ (R_grasp.T @ lip_cup)                  # lip relative to the TCP (cup centre)
        target_rim = target[2] + CUP_HEIGHT_M * st / 2
        # At full tilt the lip sits a little short of the target's axis, 1.8-3 cm above its rim (higher, beads bounce out).
        lip_goal = np.array([*(target[:2] - towards * rng.uniform(0.0, 0.01)), target_rim + rng.uniform(0.018, 0.03)])
        pour_centre = lip_goal - lip_offset
        above = np.array([*pour_centre, *grasp[3:7]])
        # Lift until the cup's bottom clears the target's rim, then move over and up to the pouring spot.
        clear_z = target_rim + half_height + rng.uniform(0.008, 0.015)
        lifted = offset_pose(grasp, [0, 0, clear_z - grasp[2]])
        poured = matrix_to_pose(make_matrix(R_tilted, pour_centre))
        put_back = offset_pose(grasp, [*rng.uniform(-0.01, 0.01, size=2), rng.uniform(0.003, 0.006)])
        over_put_back = np.array([*put_back[:2], pour_centre[2], *put_back[3:7]])
        pregrasp = offset_pose(grasp, -approach * rng.uniform(0.10, 0.13))
        start = offset_pose(pregrasp, [rng.uniform(-0.08, -0.02), rng.uniform(-0.05, 0.05), rng.uniform(0.12, 0.18)])
        retreat = offset_pose(put_back, -approach * rng.uniform(0.08, 0.11) + np.array([0, 0, 0.04]))
        open_width = min(tt.OPEN_WIDTH_M, width + 0.012)
        return [
            Waypoint(start, open_width, 0.0, name="start"),
            Waypoint(pregrasp, open_width, 1.0 * pace, name="pregrasp"),
            Waypoint(grasp, open_width, 0.7 * pace, name="grasp"),
            Waypoint(grasp, width, 0.4 * pace, attach="cup", master="target_cup", name="close"),
            Waypoint(lifted, width, pace * _duration(lifted[2] - grasp[2], 0.8), attach="cup", name="lift"),
            Waypoint(above, width, pace * _duration(float(np.linalg.norm(above[:3] - lifted[:3])), 0.8),
                     attach="cup", name="carry"),
            Waypoint(poured, width, pace * _duration(tilt * np.linalg.norm(lip_offset), 1.5), attach="cup", name="tilt"),
            Waypoint(poured, width, 1.1 * pace, attach="cup", name="pour"),
            Waypoint(above, width, 1.5 * pace, attach="cup", name="untilt"),
            Waypoint(over_put_back, width, 1.2 * pace, attach="cup", name="carry_back"),
            Waypoint(put_back, width, 1.0 * pace, attach="cup", name="lower"),
            Waypoint(put_back, open_width, 0.3 * pace, attach=None, name="open"),
            Waypoint(retreat, open_width, 0.6 * pace, name="retreat"),
        ]
