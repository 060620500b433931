"""Benchmark: MLflow logging overhead per episode, Dagster overhead per asset.

    nice .venv/bin/python bench/overheads.py [--runs 5] [--episodes 10]

MLflow: evaluation/tracking.log_evaluation (params, metrics and tags in log_batch calls, plus the
episode table as an artifact) into a SQLite store in a temp folder, against logging the same
figures one call per metric/param/tag; per episode = per run / episodes in the run, and as a
fraction of one simulated episode's wall time when bench/sim_speed.py has measured it.
Dagster: dg.materialize of one trivial asset and of a chain of 10 (in-process executor), and the
same job on the multiprocess executor (dg.execute_job on a temp instance); per-asset overhead =
(chain - one) / 9, against calling the 10 functions directly. Writes bench/results.json "overheads".
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import dagster as dg
from results import RESULTS, merge, ratio

CHAIN = 10
# Dagster's console logger at DEBUG prints every event; its cost is not what is measured here
QUIET = {"loggers": {"console": {"config": {"log_level": "WARNING"}}}}


def _chain(prefix: str, length: int) -> list:
    """``length`` trivial assets, each adding one to its parent."""
    assets = []
    for index in range(length):
        name = f"{prefix}_{index}"
        if index == 0:
            @dg.asset(name=name)
            def first() -> int:
                return 1
            assets.append(first)
        else:
            parent = f"{prefix}_{index - 1}"

            @dg.asset(name=name, ins={"upstream": dg.AssetIn(parent)})
            def step(upstream: int) -> int:
                return upstream + 1
            assets.append(step)
    return assets


ONE = _chain("one", 1)
TEN = _chain("ten", CHAIN)
defs = dg.Definitions(
    assets=ONE + TEN,
    jobs=[dg.define_asset_job("one_job", selection=[a.key for a in ONE], executor_def=dg.multiprocess_executor),
          dg.define_asset_job("ten_job", selection=[a.key for a in TEN], executor_def=dg.multiprocess_executor)],
)


def _median_time(repeat: int, fn) -> float:
    times = []
    for _ in range(repeat):
        started = time.perf_counter()
        fn()
        times.append(time.perf_counter() - started)
    return statistics.median(times)


def dagster_figures(repeat: int) -> dict:
    def in_process(assets):
        instance = dg.DagsterInstance.ephemeral()
        assert dg.materialize(assets, instance=instance, run_config=QUIET).success

    one = _median_time(repeat, lambda: in_process(ONE))
    ten = _median_time(repeat, lambda: in_process(TEN))
    def add_one(x: int) -> int:
        return x + 1

    direct = _median_time(repeat, lambda: [add_one(i) for i in range(CHAIN)])
    figures = {"in_process_one_asset_s": one, "in_process_chain10_s": ten,
               "in_process_per_asset_s": (ten - one) / (CHAIN - 1), "direct_call_chain10_s": direct}
    with tempfile.TemporaryDirectory(prefix="vlmimic-dagster-") as home:
        instance = dg.DagsterInstance.local_temp(home)
        job_of = {name: dg.reconstructable(_job_one if name == "one_job" else _job_ten) for name in ("one_job", "ten_job")}

        def multiprocess(name):
            with dg.execute_job(job_of[name], instance=instance, run_config=QUIET) as result:
                assert result.success

        mp_repeat = max(1, min(repeat, 3))     # each run spawns a process per step: keep it short
        mp_one = _median_time(mp_repeat, lambda: multiprocess("one_job"))
        mp_ten = _median_time(mp_repeat, lambda: multiprocess("ten_job"))
        instance.dispose()
    figures.update({"multiprocess_one_asset_s": mp_one, "multiprocess_chain10_s": mp_ten,
                    "multiprocess_per_asset_s": (mp_ten - mp_one) / (CHAIN - 1),
                    "multiprocess_vs_in_process_per_asset": ratio((mp_ten - mp_one), (ten - one))})
    return figures


def _job_one():
    return defs.resolve_job_def("one_job")


def _job_ten():
    return defs.resolve_job_def("ten_job")


def _episodes_table(count: int):
    import pandas as pd

    from vlmimic_pipeline.evaluation.episodes import EPISODE_COLUMNS

    rows = [{"task": "open_drawer", "env": "seen", "variant": "default", "seed": i, "success": i % 3 != 0,
             "failure_reason": "" if i % 3 else "grasp slipped", "planning_time_s": 0.1 * i, "steps": 900 + i,
             "attempts": 1, "reasoner": "geometric", "perception": "privileged"} for i in range(count)]
    return pd.DataFrame(rows, columns=EPISODE_COLUMNS)


def mlflow_figures(runs: int, episodes_per_run: int) -> dict:
    from vlmimic_pipeline.evaluation.tracking import (
        TrackingConfig,
        _experiment_id,
        episode_metrics,
        get_client,
        log_evaluation,
    )

    episodes = _episodes_table(episodes_per_run)
    params = {"task": "open_drawer", "env": "seen", "variant": "default", "trials": episodes_per_run, "seed": 0}
    tags = {"command": "bench"}
    with tempfile.TemporaryDirectory(prefix="vlmimic-mlflow-bench-") as folder:
        config = TrackingConfig(tracking_uri=f"sqlite:///{Path(folder) / 'mlflow.db'}",
                                artifact_root=str(Path(folder) / "artifacts"))
        # first call creates the schema (alembic migrations): timed apart, it is paid once per store
        started = time.perf_counter()
        log_evaluation(config, experiment="bench", run_name="warm-up", episodes=episodes, params=params, tags=tags)
        first_s = time.perf_counter() - started
        batch = _median_time(runs, lambda: log_evaluation(config, experiment="bench", run_name="batch",
                                                          episodes=episodes, params=params, tags=tags))
        client = get_client(config)
        experiment_id = _experiment_id(client, config, "bench")

        def per_metric():
            run_id = client.create_run(experiment_id, run_name="per-metric").info.run_id
            for key, value in episode_metrics(episodes).items():
                client.log_metric(run_id, key, value)
            for key, value in params.items():
                client.log_param(run_id, key, str(value))
            for key, value in tags.items():
                client.set_tag(run_id, key, str(value))
            with tempfile.TemporaryDirectory() as staging:
                path = Path(staging) / "episodes.parquet"
                episodes.to_parquet(path, index=False)
                client.log_artifact(run_id, str(path))
            client.set_terminated(run_id, status="FINISHED")

        single = _median_time(runs, per_metric)
    figures = {"episodes_per_run": episodes_per_run, "first_call_with_schema_s": first_s,
               "batch_per_run_s": batch, "per_metric_per_run_s": single,
               "batch_per_episode_s": batch / episodes_per_run, "per_metric_per_episode_s": single / episodes_per_run,
               "per_metric_vs_batch": ratio(single, batch)}
    try:       # the floor for "per episode": one simulated episode, if sim_speed has measured it
        episode_s = json.loads(RESULTS.read_text())["sim_speed"]["episode_mean_wall_s"]
        figures["episode_wall_s_from_sim_speed"] = episode_s
        figures["batch_overhead_vs_episode"] = ratio(batch / episodes_per_run, episode_s)
    except (FileNotFoundError, KeyError, json.JSONDecodeError):
        pass
    return figures


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--episodes", type=int, default=10)
    args = parser.parse_args()
    figures = {"mlflow": mlflow_figures(args.runs, args.episodes), "dagster": dagster_figures(args.runs)}
    m, d = figures["mlflow"], figures["dagster"]
    print(f"MLflow (SQLite): log_evaluation {1e3 * m['batch_per_run_s']:.0f} ms per run of {m['episodes_per_run']} "
          f"episodes = {1e3 * m['batch_per_episode_s']:.1f} ms per episode; per-metric calls "
          f"{1e3 * m['per_metric_per_run_s']:.0f} ms ({m['per_metric_vs_batch']:.2f}x); schema creation "
          f"{m['first_call_with_schema_s']:.2f} s once"
          + (f"; {100 * m['batch_overhead_vs_episode']:.1f} % of an episode" if "batch_overhead_vs_episode" in m else ""))
    print(f"Dagster in-process: 1 asset {1e3 * d['in_process_one_asset_s']:.0f} ms, per extra asset "
          f"{1e3 * d['in_process_per_asset_s']:.0f} ms; multiprocess: 1 asset {1e3 * d['multiprocess_one_asset_s']:.0f} ms,"
          f" per extra asset {1e3 * d['multiprocess_per_asset_s']:.0f} ms "
          f"({d['multiprocess_vs_in_process_per_asset']:.1f}x); direct calls {1e6 * d['direct_call_chain10_s']:.0f} us")
    print(f"wrote {merge('overheads', figures)}")


if __name__ == "__main__":
    main()
