"""Record one scripted demonstration as an RGB-D MCAP video with privileged channels and ground truth."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vlmimic_pipeline.sim.camera import Camera
from vlmimic_pipeline.sim.demonstrator import DemoFrame, FloatingGripper, run_demonstration
from vlmimic_pipeline.sim.tasks import Waypoint, build_scene, get_task
from vlmimic_pipeline.sim.world import World

GRIPPER_LABEL = "gripper"


class DemoFailed(RuntimeError):
    """The scripted demonstration did not reach the task's success condition; nothing was written."""


@dataclass
class RecordingSummary:
    path: Path
    frames: int
    duration_s: float
    success: bool
    ground_truth: dict


def ground_truth_segments(frames: list[DemoFrame], waypoints: list[Waypoint]) -> list[dict]:
    """Grasp segment (approach .. contact) and manipulation segment (contact .. release) per held object.

    Contact is the first frame the object is attached (the fingers have closed), release the last
    (they have opened: the demonstrator lets go at the end of the release leg); the next approach
    starts at the first detached frame. Grounding ends its phases at the same instants, seen in the
    gripper's opening (docs/perception.md, "Segment boundaries").
    """
    masters = {w.attach: w.master for w in waypoints if w.attach is not None and w.master is not None}
    segments, approach_start, contact = [], 0, None
    for frame in frames:
        previous = frames[frame.index - 1].attached if frame.index > 0 else None
        if frame.attached is not None and previous is None:
            contact = frame.index
            segments.append({"start_frame": approach_start, "end_frame": contact, "phase": "grasp",
                             "master": frame.attached, "slave": GRIPPER_LABEL})
        elif frame.attached is None and previous is not None:
            segments.append({"start_frame": contact, "end_frame": frame.index - 1, "phase": "manipulation",
                             "master": masters.get(previous), "slave": previous})
            approach_start = frame.index
    if frames and frames[-1].attached is not None:     # still holding at the end
        segments.append({"start_frame": contact, "end_frame": frames[-1].index, "phase": "manipulation",
                         "master": masters.get(frames[-1].attached), "slave": frames[-1].attached})
    return segments


def record(task_id: str, env: str, seed: int, out_path, *, fps: float = 15.0, width: int = 320,
           height: int = 240, object_pool=None, keep_failed: bool = False) -> RecordingSummary:
    """Build the scene for ``seed``, run the demonstrator and write every frame to ``out_path``.

    A demonstration that fails raises `DemoFailed` and leaves no file (unless ``keep_failed``).
    """
    from vlmimic_pipeline.io.mcap_video import DemoVideoWriter   # io is a sibling package; keep sim importable alone

    out_path = Path(out_path)
    task = get_task(task_id)
    camera = Camera(width=width, height=height)
    T_world_camera = camera.T_world_camera
    rng = np.random.default_rng(seed)
    with World() as world:
        scene = build_scene(task, world, rng, env, seed=seed, object_pool=object_pool)
        gripper = FloatingGripper(world, GRIPPER_LABEL)
        waypoints = task.demonstration(scene, world, rng)
        frames: list[DemoFrame] = []
        with DemoVideoWriter(out_path, width=width, height=height, K=camera.K, fps=fps, source="sim") as writer:
            writer.set_instance_labels(world.instance_labels())
            for frame in run_demonstration(world, scene, waypoints, gripper, fps=fps):
                rgb, depth, instances = world.render(camera)
                writer.add_frame(int(round(frame.index * 1e9 / fps)), rgb, depth, T_world_camera,
                                 hand_pose=frame.tcp_pose, hand_aperture_m=frame.opening, instances=instances)
                frames.append(frame)
            document = {
                "task": task_id, "env": env, "seed": int(seed), "instruction": task.instruction(scene),
                "segments": ground_truth_segments(frames, waypoints),
                "scene": scene.description(),
                "objects": [{"name": label, "urdf": scene.urdfs[label],
                             "poses": [[float(v) for v in f.object_poses[label]] for f in frames]}
                            for label in scene.urdfs],
            }
            writer.set_ground_truth(document)
            success = task.success(world, scene)
            if not success and not keep_failed:     # raising inside the writer's block discards its file
                raise DemoFailed(f"{task_id} ({env}, seed {seed}): {task.failure_reason(world, scene)}")
    return RecordingSummary(out_path, len(frames), len(frames) / fps, bool(success), document)


def record_demonstration(task_id: str, env: str, seed: int, out_path, *, fps: float = 15.0, width: int = 320,
                         height: int = 240, object_pool=None) -> Path:
    """Record one demonstration video; returns its path."""
    return record(task_id, env, seed, out_path, fps=fps, width=width, height=height,
                  object_pool=object_pool).path
