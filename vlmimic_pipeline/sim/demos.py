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


def state_vector(tcp_pose, opening: float, object_poses: dict, labels: list[str]) -> list[float]:
    """The state a learned baseline observes: TCP pose7, finger opening, then each object's pose7 in ``labels`` order."""
    values = [float(v) for v in tcp_pose] + [float(opening)]
    for label in labels:
        values += [float(v) for v in object_poses[label]]
    return values


def state_only_trajectories(task_id: str, env: str, count: int, seed: int, object_pool=None,
                            progress: Callable[[str], None] | None = None):
    """``count`` successful demonstrations as obs-action rows, no rendering (the learned baselines' data).

    One row per video-rate step: ``observation`` = `state_vector` of the step, ``action`` = the next
    step's TCP pose7 and opening. Failed demonstrations are skipped (and said so) like rendered ones.
    """
    import pandas as pd

    report = progress or (lambda line: print(line, file=sys.stderr, flush=True))
    rows, kept, attempt = [], 0, 0
    while kept < count:
        if attempt >= count + MAX_EXTRA_ATTEMPTS:
            raise RuntimeError(f"{task_id} ({env}): only {kept} of {count} state-only demonstrations succeeded")
        demo = simulate_demo(task_id, env, demo_seed(seed, task_id, attempt), object_pool=object_pool)
        attempt += 1
        if not demo.success:
            report(f"{task_id} state-only attempt {attempt - 1} discarded: {demo.reason}")
            continue
        labels = sorted(demo.frames[0].object_poses)
        for current, following in zip(demo.frames[:-1], demo.frames[1:]):
            rows.append({"episode": kept, "seed": demo.seed, "step": current.index, "time_s": current.time_s,
                         "observation": state_vector(current.tcp_pose, current.opening, current.object_poses, labels),
                         "action": [float(v) for v in following.tcp_pose] + [float(following.opening)],
                         "held": current.attached or ""})
        kept += 1
    table = pd.DataFrame(rows)
    table.attrs["objects"] = labels
    return table


def write_state_only_demos(task_ids: Iterable[str], per_task: int, env: str, seed: int, out_dir,
                           object_pool=None, progress: Callable[[str], None] | None = None) -> list[Path]:
    """Write ``out_dir/<task>/<task>_<env>_<seed>_state.parquet`` with ``per_task`` obs-action trajectories."""
    import json

    import pyarrow as pa

    from vlmimic_pipeline.io.artifacts import atomic_write_parquet

    report = progress or (lambda line: print(line, file=sys.stderr, flush=True))
    paths = []
    for task_id in task_ids:
        started = time.perf_counter()
        table = state_only_trajectories(task_id, env, per_task, seed, object_pool, report)
        arrow = pa.Table.from_pandas(table, preserve_index=False)
        arrow = arrow.replace_schema_metadata({**(arrow.schema.metadata or {}), b"vlmimic": json.dumps({
            "task": task_id, "env": env, "seed": seed, "objects": table.attrs["objects"],
            "observation": "tcp pose7, opening, then pose7 per object in 'objects' order",
            "action": "next tcp pose7, next opening"}).encode()})
        path = atomic_write_parquet(arrow, Path(out_dir) / task_id / f"{task_id}_{env}_{seed}_state.parquet")
        report(f"{task_id}: {per_task} state-only demos, {len(table)} steps -> {path} "
               f"({time.perf_counter() - started:.1f} s)")
        paths.append(path)
    return paths
