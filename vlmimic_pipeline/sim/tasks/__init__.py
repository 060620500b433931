"""Task registry; importing this package registers every task module in it (one module per task)."""

import importlib
import pkgutil

from vlmimic_pipeline.sim.tasks.base import (
    TASKS, Scene, Task, Waypoint, build_scene, get_task, object_pose, register_task, replay_scene, task_ids,
)

for _module in pkgutil.iter_modules(__path__):
    if _module.name != "base" and not _module.name.startswith("_"):
        importlib.import_module(f"{__name__}.{_module.name}")

__all__ = ["TASKS", "Scene", "Task", "Waypoint", "build_scene", "get_task", "object_pose", "register_task",
           "replay_scene", "task_ids"]
