"""Benchmark: simulation episodes per minute per core, OMPL planning time, IK time.

    nice .venv/bin/python bench/sim_speed.py [--seeds N] [--episodes N] [--tasks a,b]

Planning: for every task of the registry (`vlmimic tasks`) and N evaluation scenes each, the
demonstrator's pre-grasp TCP poses of that scene; JointSpacePlanner.plan from the Panda's home pose
to the first collision-free IK solution of each (the planner's own ik_solutions). IK: Panda.ik from
home (restarts=0, as the planner calls it) on the same poses. Episodes: run_episode with a skill
learned from 2 cached demos (bench/skills.py) on open_drawer and put_block_on_plate, one process;
"per core" divides by the process CPU time (the trajectory-code sandbox's child processes
are not in it). Target: planning median < 0.2 s.
Writes figures to bench/results.json under "sim_speed".
"""

from __future__ import annotations

import os

# One BLAS/OpenMP thread: the figures are per core (see bench/grounding.py for why it matters here).
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

import argparse
import time

import numpy as np
from results import merge
from skills import skill_for


def _percentiles(values) -> dict:
    if not values:
        return {"n": 0}
    a = np.asarray(values, dtype=float)
    return {"n": int(a.size), "median_s": float(np.median(a)), "p95_s": float(np.percentile(a, 95)),
            "mean_s": float(a.mean()), "max_s": float(a.max())}


def _approach_waypoints(waypoints) -> list:
    """The demonstrator's pre-grasp poses; tasks without one (press, reach) approach from "above"."""
    named = [w for w in waypoints if (w.name or "").startswith("pregrasp")]
    return named or [w for w in waypoints if w.name == "above"]


def planning(task_ids, seeds: int) -> dict:
    from vlmimic_pipeline.evaluation.episodes import (
        build_episode_world,
        evaluation_seeds,
    )
    from vlmimic_pipeline.execution.planner import JointSpacePlanner
    from vlmimic_pipeline.execution.skill_executor import ExecutionConfig
    from vlmimic_pipeline.sim.panda import HOME
    from vlmimic_pipeline.sim.tasks import get_task

    timeout = ExecutionConfig().planning_timeout_s
    plan_times, ik_times, per_task, failures = [], [], {}, []
    home = np.asarray(HOME, dtype=float)
    for task_id in task_ids:
        task = get_task(task_id)
        times = []
        for seed in evaluation_seeds(task_id, "seen", seeds):
            world, scene, panda, _ = build_episode_world(task_id, "seen", seed)
            with world:
                waypoints = task.demonstration(scene, world, np.random.default_rng(seed))
                planner = JointSpacePlanner(world.client, panda, sorted({world.table, *scene.objects.values()}),
                                            timeout_s=timeout, seed=seed % 2**31)
                for waypoint in _approach_waypoints(waypoints):
                    started = time.perf_counter()
                    panda.ik(waypoint.pose, home, restarts=0)
                    ik_times.append(time.perf_counter() - started)
                    goal = next(planner.ik_solutions(waypoint.pose, home), None)
                    if goal is None:
                        failures.append(f"{task_id} seed {seed} {waypoint.name}: no collision-free IK solution")
                        continue
                    result = planner.plan(home, goal)
                    if not result.ok:
                        failures.append(f"{task_id} seed {seed} {waypoint.name}: {result.reason}")
                        continue
                    times.append(result.planning_time_s)
        plan_times += times
        per_task[task_id] = _percentiles(times)
    return {"planning": _percentiles(plan_times), "planning_per_task": per_task, "planning_failures": failures,
            "planning_timeout_s": timeout, "ik": _percentiles(ik_times),
            "planning_median_target_s": 0.2,
            "planning_meets_target": bool(plan_times) and float(np.median(plan_times)) < 0.2}


def episodes(task_ids, count: int) -> dict:
    from vlmimic_pipeline.evaluation.episodes import (
        EpisodeConfig,
        evaluation_seeds,
        run_episode,
    )

    out, walls, cpus, successes = {}, [], [], 0
    for task_id in task_ids:
        skill = skill_for(task_id)
        for seed in evaluation_seeds(task_id, "seen", count):
            wall, cpu = time.perf_counter(), time.process_time()
            result = run_episode(task_id, "seen", seed, skill, EpisodeConfig())
            walls.append(time.perf_counter() - wall)
            cpus.append(time.process_time() - cpu)
            successes += bool(result.success)
        out[task_id] = {"episodes": count, "mean_wall_s": float(np.mean(walls[-count:]))}
    return {"episodes": out, "episode_count": len(walls), "episode_successes": successes,
            # seeds differ a lot (one open_drawer seed takes ~14 s, the others ~1 s): median and max too
            "episode_wall_s": [float(w) for w in walls], "episode_median_wall_s": float(np.median(walls)),
            "episode_max_wall_s": float(np.max(walls)), "episode_mean_wall_s": float(np.mean(walls)), "episode_mean_cpu_s": float(np.mean(cpus)),
            "episodes_per_minute_wall": 60.0 / float(np.mean(walls)),
            "episodes_per_minute_per_core": 60.0 / float(np.mean(cpus))}


def main() -> None:
    from vlmimic_pipeline.sim.tasks import task_ids

    parser = argparse.ArgumentParser()
    parser.add_argument("--seeds", type=int, default=2, help="evaluation scenes per task for planning")
    parser.add_argument("--episodes", type=int, default=3, help="episodes per task")
    parser.add_argument("--tasks", default="", help="planning tasks (default: every registered task)")
    parser.add_argument("--episode-tasks", default="open_drawer,put_block_on_plate")
    args = parser.parse_args()
    figures = planning(args.tasks.split(",") if args.tasks else task_ids(), args.seeds)
    figures["blas_threads"] = os.environ["OPENBLAS_NUM_THREADS"]
    figures.update(episodes(args.episode_tasks.split(","), args.episodes))
    plan, ik = figures["planning"], figures["ik"]
    print(f"planning over {plan['n']} pre-grasp goals: median {plan.get('median_s', float('nan')):.3f} s, "
          f"p95 {plan.get('p95_s', float('nan')):.3f} s (target median < 0.2 s); "
          f"{len(figures['planning_failures'])} goals without a plan")
    for task_id, row in figures["planning_per_task"].items():
        print(f"  {task_id:24s} n={row['n']:2d} median {row.get('median_s', float('nan')):.3f} s")
    print(f"IK over {ik['n']} poses: median {1e3 * ik['median_s']:.1f} ms, p95 {1e3 * ik['p95_s']:.1f} ms")
    print(f"episodes: {figures['episode_count']} ({figures['episode_successes']} successes), "
          f"{figures['episode_mean_wall_s']:.2f} s wall each, {figures['episodes_per_minute_per_core']:.1f} "
          f"episodes/min/core")
    print(f"wrote {merge('sim_speed', figures)}")


if __name__ == "__main__":
    main()
