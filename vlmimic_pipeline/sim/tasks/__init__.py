"""Task registry; importing this package registers every task module."""

from vlmimic_pipeline.sim.tasks.base import (
    TASKS, Scene, Task, Waypoint, build_scene, get_task, object_pose, register_task, replay_scene, task_ids,
)
from vlmimic_pipeline.sim.tasks import open_drawer, put_block_on_plate  # noqa: F401  (registration)

__all__ = ["TASKS", "Scene", "Task", "Waypoint", "build_scene", "get_task", "object_pose", "register_task",
           "replay_scene", "task_ids"]
