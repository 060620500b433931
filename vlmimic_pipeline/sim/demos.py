"""Generate a set of demonstration videos for several tasks."""

from __future__ import annotations

import hashlib
import sys
import time
from pathlib import Path
from typing import Callable, Iterable

from vlmimic_pipeline.sim.recorder import record


def demo_seed(seed: int, task_id: str, index: int) -> int:
    """Deterministic per-demo seed from (seed, task, index), stable across processes and machines."""
    digest = hashlib.sha256(f"{seed}:{task_id}:{index}".encode()).digest()
    return int.from_bytes(digest[:4], "little") & 0x7FFFFFFF


def generate_demos(task_ids: Iterable[str], per_task: int, env: str, seed: int, out_dir, object_pool=None,
                   progress: Callable[[str], None] | None = None) -> list[Path]:
    """Write ``out_dir/<task>/<task>_<env>_<seed>_<i>.mcap`` for each task and i < per_task."""
    task_ids = list(task_ids)
    out_dir = Path(out_dir)
    report = progress or (lambda line: print(line, file=sys.stderr, flush=True))
    total, done, paths = len(task_ids) * per_task, 0, []
    for task_id in task_ids:
        for index in range(per_task):
            path = out_dir / task_id / f"{task_id}_{env}_{seed}_{index}.mcap"
            started = time.perf_counter()
            summary = record(task_id, env, demo_seed(seed, task_id, index), path, object_pool=object_pool)
            done += 1
            note = "" if summary.success else " [demonstration did not reach success]"
            report(f"[{done}/{total}] {task_id} demo {index} -> {path} ({summary.frames} frames, "
                   f"{time.perf_counter() - started:.1f} s){note}")
            paths.append(path)
    return paths
