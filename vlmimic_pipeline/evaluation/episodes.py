"""Evaluation episodes: build a randomised scene, observe it, execute the adapted skill, check success.

Only this module (with sim/) reads simulator state, and only to judge success; the skill sees the
scene through the camera and the grounding perception.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel

from vlmimic_pipeline.adaptation.planning import AdaptedSkill
from vlmimic_pipeline.execution.skill_executor import ExecutionConfig, SkillExecutor
from vlmimic_pipeline.io.mcap_video import VideoFrame
from vlmimic_pipeline.perception.objects import ObjectProperties, estimate_properties
from vlmimic_pipeline.perception.segmentation import make_segmenter, observe_frame
from vlmimic_pipeline.skills.grasp import GraspRegion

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
    from vlmimic_pipeline.sim.camera import Camera
    from vlmimic_pipeline.sim.panda import Panda
    from vlmimic_pipeline.sim.tasks import get_task
    from vlmimic_pipeline.sim.world import World

    task = get_task(task_id)
    rng = np.random.default_rng(seed)
    with World() as world:
        scene = task.build(world, rng, env, object_pool=object_pool)
        panda = Panda(world.client)
        panda.reset()
        world.set_instance(panda.body, "robot")
        camera = Camera()
        obstacles = sorted(set(scene.objects.values()))
        planner = JointSpacePlanner(world.client, panda, obstacles, timeout_s=config.execution.planning_timeout_s,
                                    seed=seed % 2**31)
        controller = Controller(world.client, panda)
        executor = SkillExecutor(panda, planner, controller, config.execution, rng)
        world.step(SETTLE_STEPS)
        planning, reason = 0.0, ""
        for step in skill.steps:
            seen = scene_properties(observe_scene(world, camera), world.instance_labels(), config.segmenter)
            missing = [name for name in (step.slave, step.master) if name not in seen]
            if missing:
                reason = f"{step.description}: {missing} not visible"
                break
            ignore = {scene.objects[name] for name in (step.slave, step.master) if name in scene.objects}
            ignore |= {body for label, (body, _) in scene.parts.items() if label in (step.slave, step.master)}
            report = executor.run_pair(step.description, GraspRegion.from_dict(step.grasp.region.as_dict()),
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
