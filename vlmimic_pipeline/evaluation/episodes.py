"""Evaluation episodes: build a randomised scene, observe it, execute the adapted skill, check success.

Only this module (with sim/) reads simulator state, and only to judge success; the skill sees the
scene through the camera and the grounding perception.
"""

from __future__ import annotations

import hashlib
import time
from dataclasses import dataclass, field, replace
from typing import Iterable, Literal, NamedTuple

import numpy as np
import pandas as pd
from pydantic import BaseModel, Field

from vlmimic_pipeline.adaptation.planning import AdaptedSkill, points_in_box
from vlmimic_pipeline.execution.skill_executor import ExecutionConfig, SkillExecutor
from vlmimic_pipeline.grounding.observation import hidden_below, join_pieces_behind
from vlmimic_pipeline.io.mcap_video import VideoFrame
from vlmimic_pipeline.perception.objects import ObjectProperties, estimate_properties, reach_down
from vlmimic_pipeline.perception.pointcloud import backproject_world
from vlmimic_pipeline.perception.segmentation import HAND_LABELS, IGNORED_LABELS, make_segmenter, observe_frame

SETTLE_STEPS = 120
EPISODE_COLUMNS = ["task", "env", "variant", "seed", "success", "failure_reason", "planning_time_s", "steps",
                   "attempts", "reasoner", "perception"]


class EpisodeConfig(BaseModel):
    segmenter: str = "instances"
    execution: ExecutionConfig = ExecutionConfig()
    adapt_iterations: int = Field(4, ge=0)     # N_I: comparison rounds per step before executing it
    failure_rounds: int = Field(2, ge=0)       # retries of a failed step after failure reasoning
    grasp_grid: tuple[int, int] = (3, 3)       # m x n cells of the grasp adaptation's two views
    # Table 4 (d): what the manipulation comparison looks at (adaptation/iterative.py)
    comparison: Literal["both", "keypoint", "visual"] = "both"
    # a step the executor reports done is checked by perception when set: the slave must be seen within
    # this distance of the trajectory's end, else it counts as a failed attempt (missed target, slip)
    outcome_tolerance_m: float | None = None

    def with_variant(self, variant) -> "EpisodeConfig":
        """This config with the adapter settings a variant sets (`adapt_iterations`, `failure_rounds`,
        `comparison`)."""
        return self.model_copy(update={key: getattr(variant, key)
                                       for key in ("adapt_iterations", "failure_rounds", "comparison")
                                       if getattr(variant, key, None) is not None})


def evaluation_seeds(task_id: str, env: str, trials: int, seed: int = 0) -> list[int]:
    """Trial seeds from a namespace of their own ("eval:"), so they never repeat a demo's seed."""
    out = []
    for index in range(trials):
        digest = hashlib.sha256(f"eval:{seed}:{task_id}:{env}:{index}".encode()).digest()
        out.append(int.from_bytes(digest[:4], "little") | 1 << 32)   # demo seeds stay below 2**32
    return out


def observe_scene(world, camera, index: int = 0) -> VideoFrame:
    """One RGB-D frame of the scene with the simulator's instance masks, as a recording would hold."""
    rgb, depth, instances = world.render(camera)
    return VideoFrame(index=index, stamp_ns=0, color=rgb, depth_m=depth, K=camera.K,
                      T_world_camera=camera.T_world_camera, hand_pose=None, hand_aperture_m=None,
                      instances=instances)


SHARED_PIXELS = 12     # an instance under this many of a seen object's pixels is seen as part of it


def observed_objects(frame: VideoFrame, labels: dict[int, str], segmenter_name: str
                     ) -> tuple[dict[str, ObjectProperties], dict[str, str], dict[str, set[str]], dict[str, np.ndarray]]:
    """The objects perception finds in ``frame`` (pieces that go on behind an object of their colour
    joined to it, `join_pieces_behind`; an object seen from some height up, the rest of it hidden behind
    nearer ones, reaching down to the support, `hidden_below`), their points, and, for the planner's
    collision model alone, the simulator instance under most of each one's pixels and every instance
    under some of them (SHARED_PIXELS): the model is the simulator's geometry, and which bodies the
    fingers may touch, or move with what they carry (a block perception saw as part of the drawer it
    lies in), has to be said in its terms. The robot's own pixels are no object: the robot knows where
    its body is from its joints, as grounding knows the recorded gripper. Returns (objects, under,
    within, points)."""
    robot = np.isin(frame.instances, [i for i, label in labels.items() if label in IGNORED_LABELS])
    observation = observe_frame(frame, make_segmenter(segmenter_name), labels, exclude=robot)
    join_pieces_behind(observation)
    objects = {label: estimate_properties(label, points)
               for label, points in observation.points.items() if label not in IGNORED_LABELS and len(points) >= 12}
    if frame.T_world_camera is not None:
        # the support is most of what no object covers
        background = (frame.depth_m > 0) & (observation.instances == 0) & ~robot
        uncovered = backproject_world(frame.depth_m, frame.K, frame.T_world_camera, background, stride=4)
        support_z = float(np.median(uncovered[:, 2]))
        for label in set(hidden_below(observation, support_z)) & set(objects):
            objects[label] = reach_down(objects[label], support_z)
    under, within = {}, {}
    for index, label in enumerate(observation.points, start=1):
        ids = frame.instances[observation.instances == index]
        ids = ids[(ids > 0) & ~np.isin(ids, [i for i, name in labels.items() if name in IGNORED_LABELS])]
        if label in objects and ids.size:
            counts = np.bincount(ids)
            under[label] = labels.get(int(counts.argmax()), "")
            within[label] = {labels.get(int(i), "") for i in np.flatnonzero(counts >= SHARED_PIXELS)} - {""}
    return objects, under, within, {label: observation.points[label] for label in objects}


def scene_properties(frame: VideoFrame, labels: dict[int, str], segmenter_name: str) -> dict[str, ObjectProperties]:
    return observed_objects(frame, labels, segmenter_name)[0]


def build_episode_world(task_id: str, env: str, seed: int, object_pool=None):
    """World, scene, Panda and camera of one evaluation episode (the robot at its home pose)."""
    from vlmimic_pipeline.sim.camera import Camera
    from vlmimic_pipeline.sim.panda import Panda
    from vlmimic_pipeline.sim.tasks import build_scene, get_task
    from vlmimic_pipeline.sim.world import World

    world = World()
    scene = build_scene(get_task(task_id), world, np.random.default_rng(seed), env, seed=seed,
                        object_pool=object_pool)
    panda = Panda(world.client)
    panda.reset()
    world.set_instance(panda.body, "robot")
    world.step(SETTLE_STEPS)
    return world, scene, panda, Camera()


class ScenarioView(NamedTuple):
    """One scene of a scenario as the adapter gets it: the camera's frame, the objects perception finds
    in it, and what the user asks for there."""

    frame: VideoFrame
    objects: dict[str, ObjectProperties]
    instruction: str


def observe_scenario(task_id: str, env: str, seed: int, segmenter: str = "instances",
                     object_pool=None) -> ScenarioView:
    """What the camera shows of one scene of a scenario, the objects perception finds in it, and its
    instruction (`Task.instruction`)."""
    from vlmimic_pipeline.sim.tasks import get_task

    world, scene, _, camera = build_episode_world(task_id, env, seed, object_pool)
    with world:
        frame = observe_scene(world, camera)
        return ScenarioView(frame, scene_properties(frame, world.instance_labels(), segmenter),
                            get_task(task_id).instruction(scene))


def variant_skill(knowledge_bank, variant, instruction: str, scene_objects, reasoner):
    """(skill, videos used) for a variant that learns differently: its own bank from the default bank's
    grounded videos (a subset, or another learning config), then the same adaptation."""
    from vlmimic_pipeline.adaptation.planning import adapt_skill
    from vlmimic_pipeline.skills.bank import VideoKnowledge, build_knowledge_bank, first_videos_per_task

    if "knowledge" not in knowledge_bank.doc:
        raise ValueError("the knowledge bank predates variant relearning (no 'knowledge'); rebuild it")
    videos = first_videos_per_task([VideoKnowledge.from_dict(d) for d in knowledge_bank.doc["knowledge"]],
                                   variant.videos_per_task)
    bank = build_knowledge_bank(videos, reasoner, variant.learning(), encoder=knowledge_bank.doc["encoder"])
    return adapt_skill(bank, instruction, scene_objects, reasoner), len(videos)


@dataclass
class EpisodeResult:
    success: bool
    failure_reason: str
    planning_time_s: float
    steps: int
    attempts: int                                               # executions of steps, retries included
    adaptation: list[dict] = field(default_factory=list)        # per step: StepAdaptation.as_dict()
    diagnoses: list[str] = field(default_factory=list)          # failure reasoning, in order
    outcomes_m: list = field(default_factory=list)              # perceived slave-to-planned-end distance per check

    def adaptation_summary(self) -> str:
        def found(a: dict) -> str:
            d = a["discrepancies_m"]
            return "discrepancy n/a" if not d else f"discrepancy {d[0] * 100:.1f} -> {d[-1] * 100:.1f} cm"

        return "; ".join(f"step {i + 1}: {a['iterations']} it, {found(a)}" for i, a in enumerate(self.adaptation))


def _tracing_controller(client, panda):
    """A Controller that notes the TCP after each commanded motion and gripper action: the executed
    end-effector trajectory failure reasoning is shown (proprioception, not the objects' state)."""
    from vlmimic_pipeline.execution.controller import Controller
    from vlmimic_pipeline.sim.panda import MAX_GRIPPER_WIDTH

    class TracingController(Controller):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self.trace: list[dict] = []

        def _note(self, event: str, ok: bool) -> None:
            self.trace.append({"event": event, "ok": bool(ok), "tcp": self.panda.tcp_pose().round(4).tolist(),
                               "gripper_width_m": round(float(self.panda.gripper_width()), 4)})

        def follow(self, joint_path, *, speed: float = 1.0) -> bool:
            ok = super().follow(joint_path, speed=speed)
            self._note("move", ok)
            return ok

        def grasp(self, force: float = 60.0) -> float:
            width = super().grasp(force)
            self._note("close gripper", width >= 0.002)
            return width

        def open(self, width: float = MAX_GRIPPER_WIDTH) -> None:
            super().open(width)
            self._note("open gripper", True)

    return TracingController(client, panda)


def _recover(controller, executor, ignore: set[int]) -> None:
    """Let go and back off along the approach (as far as the planner finds valid), so the next attempt
    starts from a free gripper."""
    controller.open()
    executor.retreat(ignore)


MOVES_WITH_TOLERANCE_M = 0.02      # an object whose centre or bottom is this close inside a box lies in/on it


def sightings(objects: dict[str, ObjectProperties], under: dict[str, str], within: dict[str, set[str]]
              ) -> dict[str, ObjectProperties]:
    """{instance: the object one look saw it as, or as a part of} (`observed_objects`' maps; collision
    model only)."""
    out = {instance: objects[name] for name, parts in within.items() if name in objects for instance in parts}
    out.update({instance: objects[name] for name, instance in under.items() if instance and name in objects})
    return out


def out_of_sight(where_last_seen: dict[str, ObjectProperties], seen_now: Iterable[str]
                 ) -> tuple[dict[str, ObjectProperties], dict[str, str]]:
    """The instances of ``where_last_seen`` (`sightings` merged look by look) not in ``seen_now``, as they
    were seen last, under names of their own; and those names' instances: what is out of sight is where
    it was last seen (a block under the one put on it in a drawer), and moves with what it lay in."""
    seen_now = set(seen_now)
    out_of_view = [instance for instance in where_last_seen if instance not in seen_now]
    return ({f"{instance} (out of sight)": where_last_seen[instance] for instance in out_of_view},
            {f"{instance} (out of sight)": instance for instance in out_of_view})


def put_down(where_last_seen: dict[str, ObjectProperties], instance: str, released: ObjectProperties) -> None:
    """The robot let go of ``instance`` as ``released``: it falls onto the highest box seen under it
    (`dropped`), and lies there until a look sees it again (`out_of_sight`). A block set in a drawer
    drawn out less far stays hidden behind the drawer's front; remembered on the table, where it was
    seen last, or in the air over the drawer, where the fingers opened, it would be no cargo of the
    drawer but an obstacle in it the fingers meet on the push."""
    if instance:
        others = [props for name, props in where_last_seen.items() if name != instance]
        where_last_seen[instance] = dropped(released, others)


def _half_height(props: ObjectProperties) -> float:
    """Half the object's box's extent along the world's z."""
    return float(np.abs(props.T_world_object[2, :3]) @ props.extents / 2)


def _inside(props: ObjectProperties, point: np.ndarray, tolerance_m: float = 0.0) -> bool:
    """Whether ``point`` (world) lies in the object's box grown by ``tolerance_m``."""
    return points_in_box(point[None], props.T_world_object, props.extents + 2 * tolerance_m) > 0


def dropped(released: ObjectProperties, supports: Iterable[ObjectProperties]) -> ObjectProperties:
    """``released`` lowered onto the highest top of the ``supports`` under its centre that is not above its
    bottom: let go above an open drawer's rim, a block falls in. Unchanged over none of them (the table
    is no cargo of anything, so resting on it or above it is the same to the collision model)."""
    centre = released.T_world_object[:3, 3]
    bottom = centre[2] - _half_height(released)
    tops = [props.T_world_object[2, 3] + _half_height(props) for props in supports
            if _inside(props, np.array([centre[0], centre[1], props.T_world_object[2, 3]]))]
    tops = [top for top in tops if top <= bottom + MOVES_WITH_TOLERANCE_M]
    if not tops:
        return released
    T = released.T_world_object.copy()
    T[2, 3] -= bottom - max(tops)
    return replace(released, T_world_object=T)


def _moving_with(world, scene, slave_instance: str, slave: ObjectProperties, seen: dict[str, ObjectProperties],
                 instance_of: dict[str, str], exclude, seen_in_slave: set[str] = frozenset()
                 ) -> set[tuple[int, int | None]]:
    """(body, link) pairs of the collision model that move with the slave while it is carried: its own
    link and the links hanging from it when it is a part of a fixed body (a drawer and its handle), and
    the bodies perception sees lying in or on it (a block in the drawer, one on a carried tray), or sees
    as part of it (``seen_in_slave``: the instances under the slave's pixels, but those of the
    ``exclude``d objects; a colour segmenter takes a small block in a drawer for a part of the drawer).
    Link None: the whole body."""
    import pybullet as p

    moving: set[tuple[int, int | None]] = set()
    if slave_instance in scene.parts:
        body, link = scene.parts[slave_instance]
        root = world.link_index(body, link)
        parent = {j: p.getJointInfo(body, j, physicsClientId=world.client)[16]
                  for j in range(p.getNumJoints(body, physicsClientId=world.client))}
        for j in parent:
            k = j
            while k not in (-1, root):
                k = parent[k]
            if k == root:
                moving.add((body, j))
    for name, props in seen.items():
        label = instance_of.get(name, "")
        if name in exclude or label not in scene.objects or label == slave_instance:
            continue
        centre = props.T_world_object[:3, 3]
        # in it (its centre in the slave's box) or on it (the middle of its bottom on the slave's top)
        bottom = centre - np.array([0.0, 0.0, _half_height(props)])
        if any(_inside(slave, point, MOVES_WITH_TOLERANCE_M) for point in (centre, bottom)):
            moving.add((scene.objects[label], None))
    # the slave's own body is no cargo (the cabinet a drawer slides in), nor what it moves against
    own_body = scene.parts[slave_instance][0] if slave_instance in scene.parts else scene.objects.get(slave_instance)
    excluded = {instance_of.get(name, "") for name in exclude}
    moving |= {(scene.objects[label], None) for label in seen_in_slave - excluded
               if label in scene.objects and scene.objects[label] != own_body}
    return moving


def _to_view_pose(planner, controller, panda, q_view) -> bool:
    """Move the empty arm back to the pose the scene was first observed from, so the next look sees
    what the last step's end pose hides (the arm between the camera and the table). The robot's own
    pixels are no object, so an occluded object would otherwise be missing or cut down to the part in
    view. False (the arm stays) when no collision-free path is found."""
    if np.max(np.abs(panda.q() - q_view)) < 1e-3:
        return True
    if planner.why_invalid(panda.q()):
        _free_start(planner, controller, panda)
    plan = planner.plan(panda.q(), q_view)
    return bool(plan.ok and controller.follow(plan.path))


# (back along the approach, up): short moves that free a refused start, tried in order
FREEING_MOVES_M = ((0.04, 0.0), (0.08, 0.0), (0.0, 0.06), (0.0, 0.12), (0.04, 0.06), (-0.06, 0.06))


def _free_start(planner, controller, panda) -> bool:
    """A short straight TCP move to a valid configuration, for a start the planner refuses (fingers
    still within its margin of what they let go, a retreat that folded the arm onto itself): back
    along the approach (TCP -z) and/or up (world +z), or forward and up, away from the robot's base.
    False when none of them is valid."""
    from vlmimic_pipeline.geometry import matrix_to_pose, pose_to_matrix

    T = pose_to_matrix(panda.tcp_pose())
    for back, up in FREEING_MOVES_M:
        target = T.copy()
        target[:3, 3] += -T[:3, 2] * back + np.array([0.0, 0.0, up])
        q = panda.ik(matrix_to_pose(target), panda.q(), restarts=0)
        if q is None or np.max(np.abs(q - panda.q())) > 1.0 or not planner.is_valid(q):
            continue
        controller.move_tcp_linear(matrix_to_pose(target))
        if not planner.why_invalid(panda.q()):
            return True
    return False


def run_episode(task_id: str, env: str, seed: int, skill: AdaptedSkill, config: EpisodeConfig,
                object_pool=None, reasoner=None) -> EpisodeResult:
    """One randomised episode: per step, observe, adapt by iterative comparison, execute; after a
    failed attempt, reason about it from a fresh observation and retry with the correction. Before each
    later step and retry the empty arm goes back to the pose the scene was first seen from, so each
    step's objects are found (and bound to its roles) in a view the arm does not block.

    ``reasoner`` answers the adaptation and failure queries (default: the geometric one). The skill sees
    the objects only through observe_scene + perception; simulator object state is read for the final
    success check alone (the planner's collision model aside, as before).
    """
    from vlmimic_pipeline.adaptation.failure import apply_correction, failure_query, step_outcome
    from vlmimic_pipeline.adaptation.iterative import adapt_step
    from vlmimic_pipeline.adaptation.planning import (bind_objects, carve_demonstrated_parts, covered_where_left,
                                                      role_binding, step_objects_oriented)
    from vlmimic_pipeline.execution.planner import JointSpacePlanner
    from vlmimic_pipeline.grounding.support import SUPPORT_LABEL, with_support
    from vlmimic_pipeline.reasoning.protocol import make_reasoner
    from vlmimic_pipeline.sim.tasks import get_task

    reasoner = reasoner if reasoner is not None else make_reasoner("geometric")
    task = get_task(task_id)
    rng = np.random.default_rng([seed, 1])     # the executor's own stream; the scene uses `seed`
    # the adapter's samples have a stream of their own, so changing adapt_iterations leaves the
    # executor's grasp samples as they were (a fair ablation)
    adapter_rng = np.random.default_rng([seed, 2])
    world, scene, panda, camera = build_episode_world(task_id, env, seed, object_pool)
    instruction = task.instruction(scene)      # what is asked here: its objects' colours, not the demos'
    with world:
        obstacles = sorted({world.table, *scene.objects.values()})
        planner = JointSpacePlanner(world.client, panda, obstacles, timeout_s=config.execution.planning_timeout_s,
                                    seed=seed % 2**31)
        controller = _tracing_controller(world.client, panda)
        executor = SkillExecutor(panda, planner, controller, config.execution, rng)
        labels = world.instance_labels()

        under: dict[str, str] = {}          # step object -> simulator instance label (collision model only)
        last_seen: dict[str, ObjectProperties] = {}   # step object -> what played it at the last look
        parts_of: dict[str, set[str]] = {}  # step object -> instances under its pixels (collision model only)
        instance_of: dict[str, str] = {}    # every seen object -> the same (collision model only)
        where_last_seen: dict[str, ObjectProperties] = {}   # `sightings` of all looks (collision model only)
        seen_now: set[str] = set()          # the instances the last look saw (collision model only)
        q_view = panda.q()                  # the scene is planned from what this pose shows

        def look(step=None) -> dict[str, ObjectProperties]:
            objects, instances, within, clouds = observed_objects(observe_scene(world, camera), labels,
                                                                  config.segmenter)
            # the plan's objects are found again by name and size: perception may name them otherwise here
            binding = role_binding(skill, objects, last_seen, instruction)
            sighted = sightings(objects, instances, within)
            where_last_seen.update(sighted)
            seen_now.clear()
            seen_now.update(sighted)
            for role, left in covered_where_left(binding, objects, last_seen).items():
                key = f"{role} (where left)"
                objects[key], binding[role], instances[key] = left, key, under.get(role, "")
            objects, binding, carved = carve_demonstrated_parts(skill, objects, binding, clouds)
            last_seen.update({role: objects[name] for role, name in binding.items()})
            instances.update({part: instances.get(whole, "") for part, whole in carved.items()})
            under.clear()
            under.update({role: instances.get(name, "") for role, name in binding.items()})
            parts_of.clear()
            parts_of.update({role: within.get(name, set()) for role, name in binding.items()})
            seen = bind_objects(skill, objects, binding)
            instance_of.clear()
            instance_of.update({label: instances.get(props.label.removesuffix(" (unbound)"), "")
                                for label, props in seen.items()})
            instance_of.update(under)
            if step is None:
                return seen
            seen = step_objects_oriented(step, seen)
            return with_support(seen, step.slave) if step.master == SUPPORT_LABEL else seen

        planning, reason, attempts = 0.0, "", 0
        adaptation, diagnoses, outcomes = [], [], []
        for index, step in enumerate(skill.steps):
            if index and executor.release_at_end:     # the last step let go: clear the view
                _to_view_pose(planner, controller, panda, q_view)
            seen = look(step)
            missing = [name for name in (step.slave, step.master) if name not in seen]
            if missing:
                reason = f"{step.description}: {missing} not visible"
                break
            touched = {under.get(name, name) for name in (step.slave, step.master)}
            ignore = {scene.objects[name] for name in touched if name in scene.objects}
            ignore |= {body for label, (body, _) in scene.parts.items() if label in touched}
            started = time.perf_counter()
            others = {name: props for name, props in seen.items()
                      if name not in (step.slave, step.master, SUPPORT_LABEL, *HAND_LABELS)}
            current, trace = adapt_step(step, seen[step.slave], seen[step.master], reasoner,
                                        iterations=config.adapt_iterations, grid=config.grasp_grid,
                                        samples=config.execution.grasp_samples, rng=adapter_rng,
                                        comparison=config.comparison, others=others)
            planning += time.perf_counter() - started
            adaptation.append(trace.as_dict())
            execution, history = config.execution, []
            for round_index in range(config.failure_rounds + 1):
                attempts += 1
                executor.config, planner.timeout_s = execution, execution.planning_timeout_s
                controller.trace = []
                hidden, hidden_instances = out_of_sight(where_last_seen, seen_now)
                moving = _moving_with(world, scene, under.get(step.slave, ""), seen[step.slave], {**hidden, **seen},
                                      {**hidden_instances, **instance_of},
                                      exclude=(step.slave, step.master), seen_in_slave=parts_of.get(step.slave, set()))
                report = executor.run_pair(step.description, current.grasp.region, current.manipulation.code,
                                           seen[step.slave], seen[step.master], ignore, moving,
                                           touch=current.grasp.touch)
                planning += report.planning_time_s
                failure = report.reason
                if report.ok and report.released_at is not None:
                    # put down where the fingers let go: the next look finds it there (`role_binding`)
                    last_seen[step.slave] = replace(seen[step.slave], T_world_object=report.released_at)
                    put_down(where_last_seen, under.get(step.slave, ""), last_seen[step.slave])
                if report.ok and config.outcome_tolerance_m is None:
                    reason = ""
                    break
                after = look()
                if report.ok:
                    distance, failure = step_outcome(current, seen, after, config.outcome_tolerance_m)
                    outcomes.append(distance)
                    if not failure:
                        reason = ""
                        break
                answer = reasoner.answer(failure_query(
                    current, failure, before=seen, after=after, end_effector=controller.trace,
                    gripper_width_m=panda.gripper_width(), history=history, best_fraction=report.best_fraction,
                    candidates=report.candidates))
                diagnoses.append(answer.diagnosis)
                history.append(answer.change)
                reason = f"{step.description}: {failure} (diagnosis: {answer.diagnosis})"
                if round_index == config.failure_rounds:
                    break
                corrected = apply_correction(current, execution, answer)
                if corrected is None:          # the reasoner gives up: no change would help
                    break
                current, execution, _ = corrected
                executor.config = execution
                _recover(controller, executor, ignore)
                _to_view_pose(planner, controller, panda, q_view)
                seen = look(step)
                missing = [name for name in (step.slave, step.master) if name not in seen]
                if missing:
                    reason += f"; then {missing} not visible for the retry"
                    break
            if reason:
                break
        controller.hold(SETTLE_STEPS)
        success = bool(task.success(world, scene))
        if success:
            reason = ""
        elif not reason:
            # the judge's own words (simulator state, read here to judge only), after the fact
            reason = f"executed, but the task's success condition is not met ({task.failure_reason(world, scene)})"
        return EpisodeResult(success, reason, planning, controller.steps_taken, attempts, adaptation, diagnoses,
                             outcomes)


def run_trials(task_id: str, env: str, skill: AdaptedSkill, config: EpisodeConfig, *, trials: int, seed: int = 0,
               variant: str = "default", perception: str = "privileged", object_pool=None,
               progress=None, reasoner=None) -> pd.DataFrame:
    """``trials`` randomised episodes of one scenario as an episode table (one row per episode)."""
    rows = []
    for index, trial_seed in enumerate(evaluation_seeds(task_id, env, trials, seed)):
        started = time.perf_counter()
        result = run_episode(task_id, env, trial_seed, skill, config, object_pool, reasoner)
        rows.append({"task": task_id, "env": env, "variant": variant, "seed": trial_seed, "success": result.success,
                     "failure_reason": result.failure_reason, "planning_time_s": result.planning_time_s,
                     "steps": result.steps, "attempts": result.attempts, "reasoner": skill.reasoner,
                     "perception": perception})
        if progress:
            progress(f"[{index + 1}/{trials}] {task_id}@{env} seed {trial_seed}: "
                     f"{'success' if result.success else 'failure: ' + result.failure_reason} "
                     f"({result.attempts} attempt(s); adaptation {result.adaptation_summary() or 'none'}; "
                     f"{time.perf_counter() - started:.1f} s)")
    return pd.DataFrame(rows, columns=EPISODE_COLUMNS)
