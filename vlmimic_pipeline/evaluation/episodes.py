"""Evaluation episodes: build a randomised scene, observe it, execute the adapted skill, check success.

Only this module (with sim/) reads simulator state, and only to judge success; the skill sees the
scene through the camera and the grounding perception.
"""

from __future__ import annotations

import hashlib
import time
from dataclasses import dataclass

import numpy as np
import pandas as pd
from pydantic import BaseModel

from vlmimic_pipeline.adaptation.planning import AdaptedSkill
from vlmimic_pipeline.execution.skill_executor import ExecutionConfig, SkillExecutor
from vlmimic_pipeline.io.mcap_video import VideoFrame
from vlmimic_pipeline.perception.objects import ObjectProperties, estimate_properties
from vlmimic_pipeline.perception.segmentation import make_segmenter, observe_frame

SETTLE_STEPS = 120
EPISODE_COLUMNS = ["task", "env", "variant", "seed", "success", "failure_reason", "planning_time_s", "steps",
                   "attempts", "reasoner", "perception"]


class EpisodeConfig(BaseModel):
    segmenter: str = "instances"
    execution: ExecutionConfig = ExecutionConfig()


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


def scene_properties(frame: VideoFrame, labels: dict[int, str], segmenter_name: str) -> dict[str, ObjectProperties]:
    observation = observe_frame(frame, make_segmenter(segmenter_name), labels)
    return {label: estimate_properties(label, points)
            for label, points in observation.points.items() if label not in ("robot",) and len(points) >= 12}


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


def observe_scenario(task_id: str, env: str, seed: int, segmenter: str = "instances",
                     object_pool=None) -> tuple[VideoFrame, dict[str, ObjectProperties]]:
    """What the camera shows of one scene of a scenario, and the objects perception finds in it."""
    world, _, _, camera = build_episode_world(task_id, env, seed, object_pool)
    with world:
        frame = observe_scene(world, camera)
        return frame, scene_properties(frame, world.instance_labels(), segmenter)


def variant_skill(knowledge_bank, variant, instruction: str, scene_objects: list[str], reasoner):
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
    attempts: int


def run_episode(task_id: str, env: str, seed: int, skill: AdaptedSkill, config: EpisodeConfig,
                object_pool=None) -> EpisodeResult:
    from vlmimic_pipeline.execution.controller import Controller
    from vlmimic_pipeline.execution.planner import JointSpacePlanner
    from vlmimic_pipeline.sim.tasks import build_scene, get_task

    task = get_task(task_id)
    rng = np.random.default_rng([seed, 1])     # the executor's own stream; the scene uses `seed`
    world, scene, panda, camera = build_episode_world(task_id, env, seed, object_pool)
    with world:
        obstacles = sorted({world.table, *scene.objects.values()})
        planner = JointSpacePlanner(world.client, panda, obstacles, timeout_s=config.execution.planning_timeout_s,
                                    seed=seed % 2**31)
        controller = Controller(world.client, panda)
        executor = SkillExecutor(panda, planner, controller, config.execution, rng)
        planning, reason = 0.0, ""
        for step in skill.steps:
            seen = scene_properties(observe_scene(world, camera), world.instance_labels(), config.segmenter)
            missing = [name for name in (step.slave, step.master) if name not in seen]
            if missing:
                reason = f"{step.description}: {missing} not visible"
                break
            ignore = {scene.objects[name] for name in (step.slave, step.master) if name in scene.objects}
            ignore |= {body for label, (body, _) in scene.parts.items() if label in (step.slave, step.master)}
            report = executor.run_pair(step.description, step.grasp.region,
                                       step.manipulation.code, seen[step.slave], seen[step.master], ignore)
            planning += report.planning_time_s
            if not report.ok:
                reason = f"{step.description}: {report.reason}"
                break
        controller.hold(SETTLE_STEPS)
        success = bool(task.success(world, scene))
        if success:
            reason = ""
        elif not reason:
            reason = "executed, but the task's success condition is not met"
        return EpisodeResult(success, reason, planning, controller.steps_taken, 1)


def run_trials(task_id: str, env: str, skill: AdaptedSkill, config: EpisodeConfig, *, trials: int, seed: int = 0,
               variant: str = "default", perception: str = "privileged", object_pool=None,
               progress=None) -> pd.DataFrame:
    """``trials`` randomised episodes of one scenario as an episode table (one row per episode)."""
    rows = []
    for index, trial_seed in enumerate(evaluation_seeds(task_id, env, trials, seed)):
        started = time.perf_counter()
        result = run_episode(task_id, env, trial_seed, skill, config, object_pool)
        rows.append({"task": task_id, "env": env, "variant": variant, "seed": trial_seed, "success": result.success,
                     "failure_reason": result.failure_reason, "planning_time_s": result.planning_time_s,
                     "steps": result.steps, "attempts": result.attempts, "reasoner": skill.reasoner,
                     "perception": perception})
        if progress:
            progress(f"[{index + 1}/{trials}] {task_id}@{env} seed {trial_seed}: "
                     f"{'success' if result.success else 'failure: ' + result.failure_reason} "
                     f"({time.perf_counter() - started:.1f} s)")
    return pd.DataFrame(rows, columns=EPISODE_COLUMNS)
