"""Baselines evaluated beside the method on the same scenarios and evaluation seeds.

- ``open_loop_replay``: one demonstration from the knowledge bank (its grasp in the object frame and its
  slave keypoints in the master frame) replayed verbatim in the new scene: no constraint learning, no
  adaptation to other sizes or layouts.
- ``behaviour_cloning``: an MLP policy per task trained with torch on state-only demonstrations (the
  paper's "obs-act, 100 demos" rows), rolled out closed-loop from simulator state.
- ``code_as_policies``: hand-written primitive programs per task that learn nothing from the videos
  (`_cap_programs.py`).

Every baseline runs on the Panda with the same planner and controller as the method; replay and
code-as-policies also go through the method's `SkillExecutor` and see the scene through the same camera
and perception. Success is judged from simulator state by the task, as for the method.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable, Iterator

import numpy as np
import pandas as pd

from vlmimic_pipeline.evaluation.episodes import (
    EPISODE_COLUMNS, SETTLE_STEPS, EpisodeResult, build_episode_world, evaluation_seeds, observe_scene,
    scene_properties)
from vlmimic_pipeline.execution.skill_executor import ExecutionConfig, SkillExecutor, StepReport
from vlmimic_pipeline.perception.objects import ObjectProperties
from vlmimic_pipeline.registry import Registry
from vlmimic_pipeline.skills.grasp import GraspRegion

BASELINES = Registry("baseline")
Progress = Callable[[str], None] | None


class BaselineError(RuntimeError):
    """A baseline cannot run on a scenario (no bank, no demonstration, no program); the message says why."""


# ---- the episode rig shared by every baseline -------------------------------------------------------
@dataclass
class EpisodeRig:
    """One evaluation episode's world with the method's planner, controller and executor."""

    task: object
    world: object
    scene: object
    panda: object
    camera: object
    planner: object
    controller: object
    executor: SkillExecutor
    segmenter: str

    def observe(self) -> dict[str, ObjectProperties]:
        """The objects perception finds in one camera frame (what the method sees)."""
        return scene_properties(observe_scene(self.world, self.camera), self.world.instance_labels(), self.segmenter)

    def ignore(self, *labels: str) -> set[int]:
        """Bodies the gripper may touch during a step: its objects and their articulated parts (as the method)."""
        bodies = {self.scene.objects[name] for name in labels if name in self.scene.objects}
        return bodies | {body for label, (body, _) in self.scene.parts.items() if label in labels}

    def run_pair(self, description: str, region: GraspRegion, code: str, slave: str, master: str,
                 seen: dict[str, ObjectProperties] | None = None) -> StepReport:
        """The method's grasp + manipulation step on perceived objects ``slave`` and ``master``."""
        seen = self.observe() if seen is None else seen
        missing = [name for name in (slave, master) if name not in seen]
        if missing:
            return StepReport(description, False, f"{missing} not visible")
        return self.executor.run_pair(description, region, code, seen[slave], seen[master],
                                      self.ignore(slave, master))


@contextmanager
def episode_rig(task_id: str, env: str, seed: int, *, object_pool=None, segmenter: str = "instances",
                execution: ExecutionConfig = ExecutionConfig()) -> Iterator[EpisodeRig]:
    """The scene of evaluation seed ``seed`` built exactly as `run_episode` builds it."""
    from vlmimic_pipeline.execution.controller import Controller
    from vlmimic_pipeline.execution.planner import JointSpacePlanner
    from vlmimic_pipeline.sim.tasks import get_task

    world, scene, panda, camera = build_episode_world(task_id, env, seed, object_pool)
    with world:
        obstacles = sorted({world.table, *scene.objects.values()})
        planner = JointSpacePlanner(world.client, panda, obstacles, timeout_s=execution.planning_timeout_s,
                                    seed=seed % 2**31)
        controller = Controller(world.client, panda)
        executor = SkillExecutor(panda, planner, controller, execution, np.random.default_rng([seed, 1]))
        yield EpisodeRig(get_task(task_id), world, scene, panda, camera, planner, controller, executor, segmenter)


def _judge(rig: EpisodeRig, reason: str, planning_s: float) -> EpisodeResult:
    rig.controller.hold(SETTLE_STEPS)
    success = bool(rig.task.success(rig.world, rig.scene))
    if success:
        reason = ""
    elif not reason:
        reason = f"executed, but the task's success condition is not met ({rig.task.failure_reason(rig.world, rig.scene)})"
    return EpisodeResult(success, reason, planning_s, rig.controller.steps_taken, 1)


class Baseline:
    """A named baseline: ``prepare`` once per scenario (may raise `BaselineError`), ``act`` per episode."""

    name = ""
    perception = "privileged"
    execution = ExecutionConfig()

    def prepare(self, task_id: str, env: str, *, bank, work_dir: Path, progress: Progress) -> None:
        pass

    def act(self, rig: EpisodeRig) -> tuple[str, float]:
        """Run the episode; (failure reason or "", planning seconds)."""
        raise NotImplementedError


def run_baseline_trials(name: str, task_id: str, env: str, *, trials: int, seed: int = 0, bank=None,
                        object_pool=None, work_dir: Path, progress=None, options: dict | None = None,
                        segmenter: str = "instances") -> pd.DataFrame:
    """``trials`` episodes of baseline ``name`` on the method's evaluation seeds, as an episode table.

    A baseline that cannot run on the scenario (e.g. no hand-written program for the task) yields a
    failed row per seed with that reason; it never reports a success it did not execute.
    """
    baseline = BASELINES.make(name, **(options or {}))
    perception = baseline.perception
    if perception == "privileged" and segmenter != "instances":
        perception = "pixels"            # camera-based baselines see what the configured segmenter sees
    seeds = evaluation_seeds(task_id, env, trials, seed)
    unavailable = ""
    try:
        baseline.prepare(task_id, env, bank=bank, work_dir=Path(work_dir), progress=progress)
    except BaselineError as error:
        unavailable = str(error)
        if progress:
            progress(f"{name} on {task_id}@{env}: {unavailable}")
    rows = []
    for index, trial_seed in enumerate(seeds):
        started = time.perf_counter()
        if unavailable:
            result = EpisodeResult(False, unavailable, 0.0, 0, 0)
        else:
            with episode_rig(task_id, env, trial_seed, object_pool=object_pool, segmenter=segmenter,
                             execution=baseline.execution) as rig:
                try:
                    reason, planning = baseline.act(rig)
                except BaselineError as error:
                    reason, planning = str(error), 0.0
                result = _judge(rig, reason, planning)
        rows.append({"task": task_id, "env": env, "variant": name, "seed": trial_seed, "success": result.success,
                     "failure_reason": result.failure_reason, "planning_time_s": result.planning_time_s,
                     "steps": result.steps, "attempts": result.attempts, "reasoner": "none",
                     "perception": perception})
        if progress and not unavailable:
            progress(f"[{index + 1}/{trials}] {name} {task_id}@{env} seed {trial_seed}: "
                     f"{'success' if result.success else 'failure: ' + result.failure_reason} "
                     f"({time.perf_counter() - started:.1f} s)")
    return pd.DataFrame(rows, columns=EPISODE_COLUMNS)


# ---- open-loop replay -----------------------------------------------------------------------------
def exact_region(T_object_tcp, extents, width_m: float) -> GraspRegion:
    """A degenerate region holding exactly one grasp (metric position) for an object of ``extents``.

    `GraspRegion.sample` scales normalised positions by the current extents; dividing by the same
    extents here makes the sampled TCP position the demonstrated one in metres (no size adaptation).
    """
    T = np.asarray(T_object_tcp, float)
    position = (T[:3, 3] / (np.asarray(extents, float) / 2)).tolist()
    return GraspRegion(position_low=position, position_high=position, approach=T[:3, 2].tolist(), cone_deg=0.0,
                       closing_axis=T[:3, 1].tolist(), width_low=float(width_m), width_high=float(width_m), support=1)


def literal_trajectory_code(poses) -> str:
    """Trajectory code returning ``poses`` verbatim (passes the sandbox's allow-list like any other)."""
    rows = ",\n    ".join(repr([round(float(v), 6) for v in pose]) for pose in poses)
    return ("POSES = [\n    " + rows + ",\n]\n\n\n"
            "def estimate_parameters(props):\n    return {}\n\n\n"
            "def generate_trajectory(params, props):\n    return [list(pose) for pose in POSES]\n")


@dataclass
class ReplayStep:
    description: str
    slave: str
    master: str
    T_object_tcp: list
    width_m: float
    keypoints: list


@BASELINES.register("open_loop_replay")
class OpenLoopReplay(Baseline):
    """Open-loop replay of one demonstration in the object frame.

    The first video of the retrieved task (its sorted partition keys; the first that holds a demo of
    every step) supplies the grasp (TCP in the grasped object's frame) and the manipulation keypoints
    (slave poses in the master frame). In the new scene they are placed relative to the perceived
    objects and executed literally: the trajectory starts where the demonstrated one started relative
    to the master, whatever the new layout, and nothing is scaled to other object sizes.
    """

    perception = "privileged"
    execution = ExecutionConfig(grasp_samples=1)      # the region holds one grasp (and its finger swap)

    def __init__(self):
        self.steps: list[ReplayStep] = []
        self.video = ""

    def prepare(self, task_id, env, *, bank, work_dir, progress):
        from vlmimic_pipeline.sim.tasks import get_task

        if bank is None or not bank.high_level:
            raise BaselineError("open_loop_replay needs a knowledge bank with demonstrations; none was given")
        entry = bank.retrieve_tasks(get_task(task_id).description)[0]
        pairs, pending = [], None
        for step in entry["steps"]:
            if step["phase"] == "grasp":
                pending = step
            elif pending is not None:
                pairs.append((pending, step))
                pending = None
        if not pairs:
            raise BaselineError(f"the retrieved task {entry['task']!r} has no grasp + manipulation step pair")
        for video in entry["videos"]:
            steps = []
            for grasp_step, step in pairs:
                grasp = bank.grasp.get(grasp_step["knowledge_key"])
                record = bank.manipulation.get(step["knowledge_key"])
                grasp_demo = next((d for d in grasp.demos if d.source == video), None) if grasp else None
                manipulation_demo = next((d for d in record.demos if d.source == video), None) if record else None
                if grasp_demo is None or manipulation_demo is None:
                    break
                steps.append(ReplayStep(step["description"], step["slave"], step["master"],
                                        grasp_demo.T_object_tcp, grasp_demo.width_m, manipulation_demo.keypoints))
            if len(steps) == len(pairs):
                self.steps, self.video = steps, video
                break
        if not self.steps:
            raise BaselineError(f"no video of the retrieved task {entry['task']!r} holds a demo of every step")
        if progress:
            progress(f"open_loop_replay on {task_id}@{env}: replaying video {self.video} of {entry['task']!r}")

    def act(self, rig):
        planning = 0.0
        code = {id(step): literal_trajectory_code(step.keypoints) for step in self.steps}
        for step in self.steps:
            seen = rig.observe()
            if step.slave not in seen:
                return f"{step.description}: {step.slave!r} not visible", planning
            region = exact_region(step.T_object_tcp, seen[step.slave].extents, step.width_m)
            report = rig.run_pair(step.description, region, code[id(step)], step.slave, step.master, seen)
            planning += report.planning_time_s
            if not report.ok:
                return f"{step.description}: {report.reason}", planning
        return "", planning


# ---- code as policies -------------------------------------------------------------------------------
@BASELINES.register("code_as_policies")
class CodeAsPolicies(Baseline):
    """Hand-written primitive programs per task (`_cap_programs.PROGRAMS`); nothing learned from videos.

    The programs see only the perceived scene (object extents and poses from the camera) and act
    through the method's executor (grasp regions and trajectory code written by hand).
    """

    perception = "privileged"
    execution = ExecutionConfig(grasp_samples=6)

    def __init__(self):
        self.program = None

    def prepare(self, task_id, env, *, bank, work_dir, progress):
        from vlmimic_pipeline.evaluation._cap_programs import PROGRAMS

        if task_id not in PROGRAMS:
            raise BaselineError(f"no hand-written program for {task_id}")
        self.program = PROGRAMS[task_id]

    def act(self, rig):
        from vlmimic_pipeline.evaluation._cap_programs import Primitives

        primitives = Primitives(rig)
        reason = self.program(primitives) or ""
        return reason, primitives.planning_s


# ---- behaviour cloning --------------------------------------------------------------------------------
@dataclass
class BCConfig:
    demos: int = 100
    demo_seed: int = 0
    hidden: int = 256
    layers: int = 3
    epochs: int = 300
    batch: int = 256
    lr: float = 1e-3
    weight_decay: float = 1e-5
    train_seed: int = 0
    budget_factor: float = 1.5        # step budget = this x the longest demonstration
    max_unreachable: int = 10         # consecutive unreachable predictions end the rollout
    features: str = "pos+rot6d-v3"    # bump when the observation/action encoding or checkpoint changes

    def key(self, task_id: str) -> str:
        rollout_only = ("budget_factor", "max_unreachable")
        digest = hashlib.sha256(json.dumps({k: v for k, v in asdict(self).items() if k not in rollout_only},
                                           sort_keys=True).encode()).hexdigest()[:10]
        return f"{task_id}_{self.demos}demos_{digest}"


def _rot6d(quaternions: np.ndarray) -> np.ndarray:
    """The first two columns of each rotation matrix: a continuous orientation code (no q/-q ambiguity)."""
    from scipy.spatial.transform import Rotation

    matrices = Rotation.from_quat(quaternions).as_matrix()
    return np.concatenate([matrices[:, :, 0], matrices[:, :, 1]], axis=1)


def _quat_from_rot6d(code: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    a, b = code[:3], code[3:6]
    x = a / max(np.linalg.norm(a), 1e-9)
    b = b - x * (x @ b)
    y = b / max(np.linalg.norm(b), 1e-9)
    return Rotation.from_matrix(np.stack([x, y, np.cross(x, y)], axis=1)).as_quat()


def encode_observations(observations: np.ndarray) -> np.ndarray:
    """[tcp pose7, opening, pose7 per object] -> positions, 6-D orientations and the opening."""
    observations = np.atleast_2d(np.asarray(observations, float))
    parts = [observations[:, :3], _rot6d(observations[:, 3:7]), observations[:, 7:8]]
    for start in range(8, observations.shape[1], 7):
        parts += [observations[:, start:start + 3], _rot6d(observations[:, start + 3:start + 7])]
    return np.concatenate(parts, axis=1)


def encode_actions(observations: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """Targets: TCP position delta, next orientation (6-D), next opening."""
    return np.concatenate([actions[:, :3] - observations[:, :3], _rot6d(actions[:, 3:7]), actions[:, 7:8]], axis=1)


class BCPolicy:
    """A trained MLP with its normalisation and what the rollout needs (object labels, thresholds)."""

    def __init__(self, model, stats: dict, labels: list[str], opening_threshold: float, max_demo_steps: int,
                 losses: list[float], max_step_m: float, start: dict):
        self.model, self.stats, self.labels = model, stats, labels
        self.opening_threshold, self.max_demo_steps, self.losses = opening_threshold, max_demo_steps, losses
        self.max_step_m, self.start = max_step_m, start

    def start_pose(self, object_poses: dict) -> np.ndarray:
        """Where the demonstrations start, for this scene: the mean start in the anchoring object's frame."""
        from vlmimic_pipeline.geometry import pose_to_matrix

        T_object = pose_to_matrix(object_poses[self.start["anchor"]])
        position = T_object[:3, :3] @ np.asarray(self.start["offset"]) + T_object[:3, 3]
        return np.concatenate([position, self.start["quat"]])

    def act(self, observation) -> tuple[np.ndarray, float]:
        """(target TCP pose7, predicted opening) for one raw observation."""
        import torch

        x = (encode_observations(observation) - self.stats["x_mean"]) / self.stats["x_std"]
        with torch.no_grad():
            y = self.model(torch.as_tensor(x, dtype=torch.float32)).numpy()[0]
        y = y * self.stats["y_std"] + self.stats["y_mean"]
        observation = np.asarray(observation, float)
        # no step longer than the demonstrations' longest: off the data a policy can ask for any jump
        delta = y[:3] * min(1.0, self.max_step_m / max(float(np.linalg.norm(y[:3])), 1e-9))
        target = np.concatenate([observation[:3] + delta, _quat_from_rot6d(y[3:9])])
        return target, float(y[9])


def _mlp(inputs: int, outputs: int, hidden: int, layers: int):
    import torch

    modules, width = [], inputs
    for _ in range(layers - 1):
        modules += [torch.nn.Linear(width, hidden), torch.nn.ReLU()]
        width = hidden
    modules.append(torch.nn.Linear(width, outputs))
    return torch.nn.Sequential(*modules)


def demo_start(table: pd.DataFrame) -> dict:
    """The demonstrations' start TCP pose, anchored to the object it is most consistent with.

    Demos start near what they grasp first; a rollout that starts elsewhere (the Panda's home) sees
    states no demo covered. The anchor is the object in whose frame the start position varies least.
    """
    from scipy.spatial.transform import Rotation

    labels = list(table.attrs["objects"])
    first = np.stack(table.groupby("episode")["observation"].first())
    tcp, best = first[:, :7], None
    for index, label in enumerate(labels):
        pose = first[:, 8 + 7 * index: 15 + 7 * index]
        rotations = Rotation.from_quat(pose[:, 3:7])
        offsets = rotations.inv().apply(tcp[:, :3] - pose[:, :3])
        spread = float(offsets.std(axis=0).sum())
        if best is None or spread < best[0]:
            best = (spread, label, offsets.mean(axis=0))
    quats = tcp[:, 3:7] * np.sign(tcp[:, 3:7] @ tcp[0, 3:7])[:, None]       # one hemisphere, then average
    mean = quats.mean(axis=0)
    return {"anchor": best[1], "offset": best[2].tolist(), "quat": (mean / np.linalg.norm(mean)).tolist(),
            "spread_m": best[0]}


def train_bc_policy(table: pd.DataFrame, config: BCConfig, progress: Progress = None) -> tuple[dict, list[float]]:
    """Train on an obs-action table (`state_only_trajectories`); (checkpoint dict, loss per epoch)."""
    import torch

    torch.set_num_threads(1)              # the machine's cores are shared; training is small
    torch.manual_seed(config.train_seed)
    observations, actions = np.stack(table["observation"]), np.stack(table["action"])
    x, y = encode_observations(observations), encode_actions(observations, actions)
    stats = {"x_mean": x.mean(0), "x_std": x.std(0) + 1e-6, "y_mean": y.mean(0), "y_std": y.std(0) + 1e-6}
    xs = torch.as_tensor((x - stats["x_mean"]) / stats["x_std"], dtype=torch.float32)
    ys = torch.as_tensor((y - stats["y_mean"]) / stats["y_std"], dtype=torch.float32)
    model = _mlp(xs.shape[1], ys.shape[1], config.hidden, config.layers)
    optimiser = torch.optim.Adam(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    generator = torch.Generator().manual_seed(config.train_seed)
    losses = []
    for epoch in range(config.epochs):
        order, total = torch.randperm(len(xs), generator=generator), 0.0
        for start in range(0, len(xs), config.batch):
            batch = order[start:start + config.batch]
            loss = torch.nn.functional.mse_loss(model(xs[batch]), ys[batch])
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            total += loss.item() * len(batch)
        losses.append(total / len(xs))
        if progress and (epoch + 1) % max(1, config.epochs // 5) == 0:
            progress(f"behaviour_cloning epoch {epoch + 1}/{config.epochs}: loss {losses[-1]:.4f}")
    openings = np.stack(table["observation"])[:, 7]
    checkpoint = {"state_dict": model.state_dict(), "stats": stats, "inputs": xs.shape[1], "outputs": ys.shape[1],
                  "labels": list(table.attrs["objects"]), "losses": losses,
                  "opening_threshold": float((openings.max() + openings.min()) / 2),
                  "max_demo_steps": int(table.groupby("episode").size().max()),
                  "max_step_m": float(np.linalg.norm(y[:, :3], axis=1).max()), "config": asdict(config),
                  "start": demo_start(table)}
    return checkpoint, losses


def load_or_train_bc(task_id: str, config: BCConfig, work_dir: Path, progress: Progress = None) -> tuple[BCPolicy, bool]:
    """The policy for ``task_id`` from the cache under ``work_dir`` (keyed by task, demo count and the
    training config's hash), trained and stored on a miss; (policy, trained now)."""
    import torch

    from vlmimic_pipeline.sim.demos import state_only_trajectories

    path = Path(work_dir) / "behaviour_cloning" / f"{config.key(task_id)}.pt"
    trained = False
    if path.exists():
        checkpoint = torch.load(path, weights_only=False)
    else:
        started = time.perf_counter()
        try:
            table = state_only_trajectories(task_id, "seen", config.demos, config.demo_seed,
                                            progress=progress or (lambda line: None))
        except (RuntimeError, NotImplementedError) as error:     # too few successful demos / no seen scenes
            raise BaselineError(f"behaviour_cloning has no training data for {task_id}: {error}") from None
        collected = time.perf_counter() - started
        checkpoint, losses = train_bc_policy(table, config, progress)
        path.parent.mkdir(parents=True, exist_ok=True)
        scratch = path.with_suffix(".tmp")
        torch.save(checkpoint, scratch)
        scratch.replace(path)                 # atomic: a killed run leaves no half-written weights
        trained = True
        if progress:
            progress(f"behaviour_cloning {task_id}: {config.demos} demos, {len(table)} steps collected in "
                     f"{collected:.1f} s, trained {config.epochs} epochs in {time.perf_counter() - started - collected:.1f} s, "
                     f"loss {losses[0]:.4f} -> {losses[-1]:.4f}; weights {path}")
    model = _mlp(checkpoint["inputs"], checkpoint["outputs"], config.hidden, config.layers)
    model.load_state_dict(checkpoint["state_dict"])
    model.eval()
    return BCPolicy(model, checkpoint["stats"], checkpoint["labels"], checkpoint["opening_threshold"],
                    checkpoint["max_demo_steps"], checkpoint["losses"], checkpoint["max_step_m"],
                    checkpoint["start"]), trained


@BASELINES.register("behaviour_cloning")
class BehaviourCloning(Baseline):
    """Behaviour cloning from 100 state-only demos per task (the paper's "obs-act, 100 demos" rows).

    Perception is ``state``: like the paper's obs-act baselines, the policy observes the simulator's
    state (TCP pose, finger opening, object poses), not the camera. The rollout starts where the
    demonstrations start relative to the objects (`demo_start`), reached by a planned motion. Each policy step moves the TCP to
    the predicted pose with the controller's straight-line move and closes / opens the gripper when the
    predicted opening crosses the midpoint of the demonstrated openings; the rollout stops at success or
    after ``budget_factor`` x the longest demonstration's steps.
    """

    perception = "state"

    def __init__(self, **config):
        self.config = BCConfig(**config)
        self.policy: BCPolicy | None = None

    def prepare(self, task_id, env, *, bank, work_dir, progress):
        self.policy, _ = load_or_train_bc(task_id, self.config, work_dir, progress)

    def act(self, rig):
        from vlmimic_pipeline.sim.demos import state_vector
        from vlmimic_pipeline.sim.tasks import object_pose

        policy, scene = self.policy, rig.scene
        missing = [label for label in policy.labels if label not in scene.urdfs]
        if missing:
            raise BaselineError(f"behaviour_cloning was trained with objects {policy.labels}; the scene lacks {missing}")
        budget = int(math.ceil(self.config.budget_factor * policy.max_demo_steps))
        # begin where the demonstrations begin (relative to the objects), reached by a planned motion;
        # where the Panda cannot get there, the rollout starts from its home pose
        start = policy.start_pose({label: object_pose(rig.world, scene, label) for label in policy.labels})
        q_start = rig.panda.ik(start)
        plan = None if q_start is None else rig.planner.plan(rig.panda.q(), q_start)
        started_at_demo_start = bool(plan is not None and plan.ok and rig.controller.follow(plan.path))
        closed, unreachable, in_a_row = False, 0, 0
        for _ in range(budget):
            poses = {label: object_pose(rig.world, scene, label) for label in policy.labels}
            observation = state_vector(rig.panda.tcp_pose(), rig.panda.gripper_width(), poses, policy.labels)
            target, opening = policy.act(observation)
            if rig.controller.move_tcp_linear(target, tol_pos=0.02):
                in_a_row = 0
            else:
                unreachable, in_a_row = unreachable + 1, in_a_row + 1
                if in_a_row >= self.config.max_unreachable:
                    return (f"the policy left the reachable workspace: {in_a_row} predicted poses in a row "
                            f"not reached (TCP at {np.round(rig.panda.tcp_pose()[:3], 3).tolist()})"), 0.0
            if opening < policy.opening_threshold and not closed:
                rig.controller.grasp()
                closed = True
            elif opening >= policy.opening_threshold and closed:
                rig.controller.open()
                closed = False
            if rig.task.success(rig.world, scene):
                return "", 0.0
        where = "the demonstrations' start" if started_at_demo_start else "home (the demonstrations' start is unreachable)"
        return (f"no success within the step budget of {budget} policy steps from {where} "
                f"({unreachable} predicted poses not reached)"), 0.0
