"""Generate a set of demonstration videos for several tasks."""

from __future__ import annotations

import hashlib
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable

from vlmimic_pipeline.sim.recorder import DemoFailed, record


MAX_EXTRA_ATTEMPTS = 10


def demo_seed(seed: int, task_id: str, index: int) -> int:
    """Deterministic per-demo seed from (seed, task, index), stable across processes and machines."""
    digest = hashlib.sha256(f"{seed}:{task_id}:{index}".encode()).digest()
    return int.from_bytes(digest[:4], "little") & 0x7FFFFFFF


@dataclass
class DemoOutcome:
    """A demonstration simulated without rendering: did it succeed, why not, and its frames."""

    task_id: str
    env: str
    seed: int
    success: bool
    reason: str
    frames: list = field(default_factory=list)
    scene: dict = field(default_factory=dict)


def simulate_demo(task_id: str, env: str, seed: int, object_pool=None, fps: float = 15.0) -> DemoOutcome:
    """Run the scripted demonstrator for ``seed`` with physics but no camera (fast; for datasets and tables)."""
    import numpy as np

    from vlmimic_pipeline.sim.demonstrator import FloatingGripper, run_demonstration
    from vlmimic_pipeline.sim.tasks import build_scene, get_task
    from vlmimic_pipeline.sim.world import World

    task = get_task(task_id)
    rng = np.random.default_rng(seed)
    with World() as world:
        scene = build_scene(task, world, rng, env, seed=seed, object_pool=object_pool)
        gripper = FloatingGripper(world, "gripper")
        waypoints = task.demonstration(scene, world, rng)
        frames = list(run_demonstration(world, scene, waypoints, gripper, fps=fps))
        success = bool(task.success(world, scene))
        reason = "" if success else task.failure_reason(world, scene)
    return DemoOutcome(task_id, env, int(seed), success, reason, frames, scene.description())


def generate_demos(task_ids: Iterable[str], per_task: int, env: str, seed: int, out_dir, object_pool=None,
                   progress: Callable[[str], None] | None = None) -> list[Path]:
    """Write ``out_dir/<task>/<task>_<env>_<seed>_<i>.mcap`` for each task and i < per_task.

    A demonstration that does not reach success is discarded with its reason logged, and the next
    attempt index is tried, so every task gets ``per_task`` successful demos (or an error after
    ``per_task + MAX_EXTRA_ATTEMPTS`` attempts).
    """
    task_ids = list(task_ids)
    out_dir = Path(out_dir)
    report = progress or (lambda line: print(line, file=sys.stderr, flush=True))
    total, done, paths = len(task_ids) * per_task, 0, []
    for task_id in task_ids:
        kept, attempt = 0, 0
        while kept < per_task:
            if attempt >= per_task + MAX_EXTRA_ATTEMPTS:
                raise RuntimeError(f"{task_id} ({env}): only {kept} of {per_task} demonstrations succeeded "
                                   f"in {attempt} attempts")
            path = out_dir / task_id / f"{task_id}_{env}_{seed}_{attempt}.mcap"
            started = time.perf_counter()
            try:
                summary = record(task_id, env, demo_seed(seed, task_id, attempt), path, object_pool=object_pool)
            except DemoFailed as failure:
                report(f"{task_id} attempt {attempt} discarded: {failure}")
                attempt += 1
                continue
            attempt += 1
            kept += 1
            done += 1
            report(f"[{done}/{total}] {task_id} demo {kept - 1} -> {path} ({summary.frames} frames, "
                   f"{time.perf_counter() - started:.1f} s)")
            paths.append(path)
    return paths
