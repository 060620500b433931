"""Task base class, scene and waypoint records, and the task registry."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from vlmimic_pipeline.geometry import make_matrix, matrix_to_pose, pose_to_matrix
from vlmimic_pipeline.sim.world import World

ENVIRONMENTS = ("seen", "unseen")


@dataclass
class Scene:
    """What a task built: object bodies by label, their URDFs, articulated parts and task numbers."""

    task_id: str
    env: str
    seed: int | None
    objects: dict[str, int]                 # label -> body id
    urdfs: dict[str, str]                   # label -> URDF path
    parts: dict[str, tuple[int, str]] = field(default_factory=dict)   # label -> (body, link name)
    joints: dict[str, tuple[int, str]] = field(default_factory=dict)  # label -> (body, joint name)
    params: dict[str, Any] = field(default_factory=dict)
    dynamic: bool = False   # physics runs from the first demo frame (particles, objects pushed while held)
    build_log: list[dict] = field(default_factory=list)  # the World calls that built it (see World.replay)
    # the instruction true of this scene where it is not the task's description (an unseen scene
    # recolours or replaces the objects the description names: "put the purple block on the plate")
    instruction: str = ""

    def description(self) -> dict:
        """The scene as JSON-able data (objects, poses, joints, seed) that `replay_scene` rebuilds exactly."""
        return {"task_id": self.task_id, "env": self.env, "seed": self.seed,
                "objects": dict(self.objects), "urdfs": dict(self.urdfs),
                "parts": {k: list(v) for k, v in self.parts.items()},
                "joints": {k: list(v) for k, v in self.joints.items()},
                "params": _jsonable(self.params), "dynamic": self.dynamic, "build_log": list(self.build_log),
                "instruction": self.instruction}


def _jsonable(value):
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def build_scene(task: "Task", world: World, rng: np.random.Generator, env: str = "seen", *,
                seed: int | None = None, object_pool=None) -> Scene:
    """``task.build`` with the scene's seed and build log recorded, so it can be saved and replayed."""
    start = len(world.build_log)
    scene = task.build(world, rng, env, object_pool=object_pool)
    scene.seed = None if seed is None else int(seed)
    scene.build_log = [dict(op) for op in world.build_log[start:]]
    return scene


def replay_scene(world: World, description: dict) -> Scene:
    """Rebuild a saved scene (`Scene.description`) in an empty world; body ids are remapped."""
    bodies = world.replay(description["build_log"])
    return Scene(
        task_id=description["task_id"], env=description["env"], seed=description["seed"],
        objects={k: bodies[int(v)] for k, v in description["objects"].items()},
        urdfs=dict(description["urdfs"]),
        parts={k: (bodies[int(v[0])], v[1]) for k, v in description["parts"].items()},
        joints={k: (bodies[int(v[0])], v[1]) for k, v in description["joints"].items()},
        params=dict(description["params"]), dynamic=bool(description.get("dynamic", False)),
        build_log=[dict(op, body=bodies[op["body"]]) for op in description["build_log"]],
        instruction=description.get("instruction", ""),
    )


@dataclass
class Waypoint:
    """One leg of the demonstrator's plan: move the TCP to ``pose`` over ``duration`` seconds.

    ``opening`` is the finger opening (m) reached at the end; ``attach`` names the object held
    once the waypoint is reached (None = holding nothing); ``master`` names the reference object
    of the manipulation that starts when ``attach`` first grasps an object.
    """

    pose: np.ndarray
    opening: float
    duration: float
    attach: str | None = None
    master: str | None = None
    name: str = ""


def object_pose(world: World, scene: Scene, label: str) -> np.ndarray:
    """World pose of a scene object; an articulated part (e.g. "drawer") reports its link frame."""
    if label in scene.parts:
        body, link = scene.parts[label]
        return world.link_pose(body, link)
    return world.body_pose(scene.objects[label])


def frame_from_axes(approach, closing, position) -> np.ndarray:
    """TCP pose7 with +z along ``approach`` and +y along ``closing`` (orthogonalised against z)."""
    z = np.asarray(approach, dtype=float)
    z /= np.linalg.norm(z)
    y = np.asarray(closing, dtype=float)
    y = y - z * (y @ z)
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    return matrix_to_pose(make_matrix(np.stack([x, y, z], axis=1), position))


def offset_pose(pose7, translation) -> np.ndarray:
    """The same orientation, moved by a world-frame ``translation``."""
    matrix = pose_to_matrix(pose7)
    matrix[:3, 3] += np.asarray(translation, dtype=float)
    return matrix_to_pose(matrix)


class Task:
    """A tabletop task. Subclasses document "Task Description / Randomizations / Success Conditions"."""

    id: str = ""
    horizon: str = "single"
    description: str = ""
    subtasks: tuple[str, ...] = ()
    environments: tuple[str, ...] = ("seen",)   # the environments build() implements

    def build(self, world: World, rng: np.random.Generator, env: str = "seen", *,
              object_pool=None) -> Scene:
        raise NotImplementedError

    def success(self, world: World, scene: Scene) -> bool:
        raise NotImplementedError

    def demonstration(self, scene: Scene, world: World, rng: np.random.Generator) -> list[Waypoint]:
        raise NotImplementedError

    def instruction(self, scene: Scene) -> str:
        """What a user would ask for in this scene: the description, unless the scene says otherwise."""
        return scene.instruction or self.description

    def failure_reason(self, world: World, scene: Scene) -> str:
        """Why `success` is false, in words (tasks say which condition failed, with the numbers)."""
        return "the success condition was not met"

    def check_env(self, env: str) -> None:
        if env not in ENVIRONMENTS:
            raise ValueError(f"unknown environment {env!r}; known: {', '.join(ENVIRONMENTS)}")
        if env not in self.environments:
            raise NotImplementedError(f"task {self.id!r} implements only {', '.join(self.environments)}, not {env!r}")


TASKS: dict[str, type[Task]] = {}


def register_task(task_id: str, horizon: str = "single") -> Callable[[type[Task]], type[Task]]:
    if horizon not in ("single", "long"):
        raise ValueError(f"horizon must be 'single' or 'long', not {horizon!r}")

    def add(cls: type[Task]) -> type[Task]:
        if task_id in TASKS and TASKS[task_id] is not cls:
            raise ValueError(f"task {task_id!r} is already registered by {TASKS[task_id].__name__}")
        cls.id, cls.horizon = task_id, horizon
        TASKS[task_id] = cls
        return cls

    return add


def get_task(task_id: str) -> Task:
    if task_id not in TASKS:
        raise ValueError(f"unknown task {task_id!r}; known: {', '.join(sorted(TASKS))}")
    return TASKS[task_id]()


def task_ids() -> list[str]:
    return sorted(TASKS)
