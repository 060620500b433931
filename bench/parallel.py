"""Benchmark: two worker processes against one, for per-video grounding and evaluation episodes.

    nice .venv/bin/python bench/parallel.py [--videos 12] [--episodes 20]

Per-video: grounding/pipeline.ground (privileged perception, geometric reasoner) over cached demos.
Episodes: evaluation/episodes.run_episode over evaluation seeds of open_drawer with a skill learned
from 2 cached demos. Each pool is started and warmed (imports done) before its clock starts, so the
figure is the steady-state speed-up a long run sees. The machine is shared: the load average is
recorded next to the figures. Target: 1.7x with two workers. Jobs differ in length (a drawer demo
grounds in half the time of a block demo; an episode with failure rounds runs longer), so with a
handful of jobs the last one runs alone: 4 videos gave 1.33x and 6 episodes 1.44x on an idle
machine, 12 videos 1.84x and 20 episodes 1.91x. The defaults are the latter. Writes bench/results.json "parallel".
"""

from __future__ import annotations

import os

# One BLAS thread per process: the figures are per core (and per worker), and OpenBLAS's own
# threads on an already busy machine made small (N, 3) @ (3, 3) products up to 26x slower here.
# Set OPENBLAS_NUM_THREADS yourself to measure otherwise; the value used is recorded.
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

import argparse
import multiprocessing as mp
import time

from demos import demo
from results import merge, ratio
from skills import skill_for


def _warm(_=None) -> int:
    import vlmimic_pipeline.evaluation.episodes
    import vlmimic_pipeline.grounding.pipeline  # noqa: F401
    return os.getpid()


def _ground(path: str) -> int:
    from vlmimic_pipeline.grounding.observation import PerceptionConfig
    from vlmimic_pipeline.grounding.pipeline import ground
    from vlmimic_pipeline.io.mcap_video import DemoVideo
    from vlmimic_pipeline.reasoning.protocol import make_reasoner

    return len(ground(DemoVideo(path), PerceptionConfig(), make_reasoner("geometric")).subtasks)


def _episode(job) -> bool:
    from vlmimic_pipeline.evaluation.episodes import EpisodeConfig, run_episode

    task_id, seed, skill = job
    return bool(run_episode(task_id, "seen", seed, skill, EpisodeConfig()).success)


def _cpu_timed(job):
    fn, argument = job
    started = time.process_time()
    return fn(argument), time.process_time() - started


def timed_pool(workers: int, fn, jobs) -> tuple[float, float, list]:
    """(wall s, CPU s the jobs used, results) of mapping ``fn`` over ``jobs`` on ``workers`` processes."""
    context = mp.get_context("spawn")     # no inherited PyBullet or OMPL state in the workers
    with context.Pool(workers) as pool:
        pool.map(_warm, range(workers * 2))
        started = time.perf_counter()
        out = pool.map(_cpu_timed, [(fn, job) for job in jobs], chunksize=1)
        wall = time.perf_counter() - started
    return wall, sum(cpu for _, cpu in out), [result for result, _ in out]


def main() -> None:
    from vlmimic_pipeline.evaluation.episodes import evaluation_seeds

    parser = argparse.ArgumentParser()
    parser.add_argument("--videos", type=int, default=12)
    parser.add_argument("--episodes", type=int, default=20)
    args = parser.parse_args()
    tasks = ("open_drawer", "put_block_on_plate")
    paths = [str(demo(tasks[i % 2], 1 + i // 2)) for i in range(args.videos)]
    skill = skill_for("open_drawer")
    episodes = [("open_drawer", seed, skill) for seed in evaluation_seeds("open_drawer", "seen", args.episodes)]

    figures = {"blas_threads": os.environ["OPENBLAS_NUM_THREADS"], "videos": len(paths), "episodes": len(episodes),
               "load_avg_before": os.getloadavg()[0]}
    for name, fn, jobs in (("grounding", _ground, paths), ("episodes", _episode, episodes)):
        one, cpu_one, result_one = timed_pool(1, fn, jobs)
        two, cpu_two, result_two = timed_pool(2, fn, jobs)
        # CPU share: how much of `workers` cores the jobs actually got (1.0 = an idle machine); on a
        # shared machine it says whether a low speed-up is the code's or the neighbours'
        figures[name] = {"one_worker_s": one, "two_workers_s": two, "speedup": ratio(one, two),
                         "one_worker_cpu_s": cpu_one, "two_workers_cpu_s": cpu_two,
                         "cpu_share_one_worker": ratio(cpu_one, one), "cpu_share_two_workers": ratio(cpu_two, 2 * two),
                         "same_results": result_one == result_two}
        f = figures[name]
        print(f"{name}: {len(jobs)} jobs, 1 worker {one:.2f} s, 2 workers {two:.2f} s, "
              f"speed-up {f['speedup']:.2f}x (target 1.7x); CPU share obtained {f['cpu_share_one_worker']:.2f} of 1 core,"
              f" {f['cpu_share_two_workers']:.2f} of 2 cores; same results: {result_one == result_two}")
    figures["load_avg_after"] = os.getloadavg()[0]
    figures["target_speedup"] = 1.7
    figures["meets_target"] = all(figures[n]["speedup"] >= 1.7 for n in ("grounding", "episodes"))
    print(f"wrote {merge('parallel', figures)}")


if __name__ == "__main__":
    main()
