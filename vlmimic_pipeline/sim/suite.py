"""The benchmark suite at a glance: demonstrator success per task and environment, and a contact sheet."""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Iterable

import numpy as np
import pandas as pd

from vlmimic_pipeline.sim.demos import demo_seed, simulate_demo


def scenario_envs(task_id: str, envs: Iterable[str] = ("seen", "unseen")) -> list[str]:
    """The environments of ``envs`` that the task builds."""
    from vlmimic_pipeline.sim.tasks import get_task

    return [env for env in envs if env in get_task(task_id).environments]


def demonstrator_success(task_ids: Iterable[str], seeds: int, envs: Iterable[str] = ("seen", "unseen"),
                         seed: int = 0, object_pool=None,
                         progress: Callable[[str], None] | None = None) -> pd.DataFrame:
    """Scripted-demonstrator outcomes, one row per (task, env, seed), with the failure reason."""
    rows = []
    for task_id in task_ids:
        for env in scenario_envs(task_id, envs):
            for index in range(seeds):
                outcome = simulate_demo(task_id, env, demo_seed(seed, task_id, index), object_pool=object_pool)
                rows.append({"task": task_id, "env": env, "seed": outcome.seed, "success": outcome.success,
                             "reason": outcome.reason, "frames": len(outcome.frames)})
            if progress:
                done = [r for r in rows if r["task"] == task_id and r["env"] == env]
                progress(f"{task_id}@{env}: {sum(r['success'] for r in done)}/{len(done)} demos succeed")
    return pd.DataFrame(rows, columns=["task", "env", "seed", "success", "reason", "frames"])


def success_table(outcomes: pd.DataFrame) -> pd.DataFrame:
    """Success rate per task (rows) and environment (columns)."""
    return outcomes.pivot_table(index="task", columns="env", values="success", aggfunc="mean").sort_index()


def scene_frame(task_id: str, env: str, seed: int, object_pool=None, width: int = 320, height: int = 240,
                at_fraction: float = 0.45) -> np.ndarray:
    """An RGB frame of the demonstration of ``seed``, ``at_fraction`` of the way through its plan."""
    from vlmimic_pipeline.sim.camera import Camera
    from vlmimic_pipeline.sim.demonstrator import FloatingGripper, plan_duration, run_demonstration
    from vlmimic_pipeline.sim.tasks import build_scene, get_task
    from vlmimic_pipeline.sim.world import World

    task = get_task(task_id)
    rng = np.random.default_rng(seed)
    with World() as world:
        scene = build_scene(task, world, rng, env, seed=seed, object_pool=object_pool)
        gripper = FloatingGripper(world, "gripper")
        waypoints = task.demonstration(scene, world, rng)
        stop_s = at_fraction * plan_duration(waypoints)
        for frame in run_demonstration(world, scene, waypoints, gripper):
            if frame.time_s >= stop_s:
                break
        return world.render(Camera(width=width, height=height))[0]


def contact_sheet(task_ids: Iterable[str], path, envs: Iterable[str] = ("seen", "unseen"), seed: int = 0,
                  object_pool=None, tile: tuple[int, int] = (320, 240)) -> Path:
    """A PNG grid: one row per task, one column per environment, each a labelled demo frame."""
    import cv2

    task_ids, envs = list(task_ids), list(envs)
    width, height = tile
    sheet = np.full((len(task_ids) * (height + 24), len(envs) * width, 3), 255, np.uint8)
    for row, task_id in enumerate(task_ids):
        for column, env in enumerate(envs):
            top, left = row * (height + 24), column * width
            if env in scenario_envs(task_id, [env]):
                image = scene_frame(task_id, env, demo_seed(seed, task_id, 0), object_pool, width, height)
                sheet[top + 24:top + 24 + height, left:left + width] = image
                caption = f"{task_id} @ {env}"
            else:
                caption = f"{task_id} @ {env}: not built"
            cv2.putText(sheet, caption, (left + 6, top + 17), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ok, png = cv2.imencode(".png", cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR))
    if not ok:
        raise RuntimeError(f"could not encode the contact sheet {path}")
    from vlmimic_pipeline.io.artifacts import atomic_write_bytes

    atomic_write_bytes(path, png.tobytes())
    return path
