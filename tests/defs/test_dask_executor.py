"""Scale-out: the per-video job of the unchanged definitions, both tiny demos at once on a two-worker Dask cluster."""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import dagster as dg
import pytest
from distributed import Client, LocalCluster

from tests.defs.dask_definitions import reconstructable_dask_job

from vlmimic_pipeline.defs.io_managers import BundleIOManager
from vlmimic_pipeline.defs.runner import QUIET, VIDEO_ASSETS
from vlmimic_pipeline.io.artifacts import load_bundle
from vlmimic_pipeline.io.ingest import video_partition_key

STEP_EVENTS = {dg.DagsterEventType.STEP_START, dg.DagsterEventType.STEP_SUCCESS, dg.DagsterEventType.STEP_FAILURE}


def step_intervals(instance: dg.DagsterInstance, run_id: str) -> dict[str, dict]:
    """step key -> start, end (epoch seconds) and the pid that ran it, from the run's event log."""
    steps: dict[str, dict] = {}
    for entry in instance.all_logs(run_id, of_type=STEP_EVENTS):
        event = entry.dagster_event
        step = steps.setdefault(event.step_key, {})
        if event.event_type == dg.DagsterEventType.STEP_START:
            step.update(start=entry.timestamp, pid=event.pid)
        else:
            step["end"] = entry.timestamp
    return steps


def most_steps_running_at_once(intervals: list[tuple[float, float]]) -> int:
    moments = sorted([(start, 1) for start, _ in intervals] + [(end, -1) for _, end in intervals])
    running = peak = 0
    for _, change in moments:       # an end sorts before a start at the same instant: touching is not overlapping
        running += change
        peak = max(peak, running)
    return peak


@pytest.fixture(scope="module")
def dask_runs(tiny_demos, tmp_path_factory):
    root = tmp_path_factory.mktemp("dask")
    artifacts = str(root / "artifacts")
    keys = {task: video_partition_key(path) for task, path in tiny_demos.items()}
    job = reconstructable_dask_job(artifacts, sorted({str(p.parent) for p in tiny_demos.values()}))
    with dg.instance_for_test(temp_dir=str(root / "dagster_home")) as instance, \
            LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                         dashboard_address=None) as cluster, Client(cluster) as client:
        worker_pids = set(client.run(os.getpid).values())
        instance.add_dynamic_partitions("videos", list(keys.values()))
        run_config = {"execution": {"config": {"cluster": {"existing": {"address": cluster.scheduler_address}}}},
                      **QUIET}

        def run(partition: str) -> dg.JobExecutionResult:
            # one run per partition (a bundle holds one partition); each run orchestrates from its own thread
            with dg.DagsterInstance.from_ref(instance.get_ref()) as own_instance:
                return dg.execute_job(job, own_instance, run_config=run_config,
                                      tags={"dagster/partition": partition})

        with ThreadPoolExecutor(max_workers=len(keys)) as pool:
            results = dict(zip(keys, pool.map(run, keys.values())))
        yield {"instance": instance, "keys": keys, "results": results, "worker_pids": worker_pids,
               "store": BundleIOManager(root=artifacts),
               "steps": {task: step_intervals(instance, r.run_id) for task, r in results.items()}}


def test_both_runs_succeed_with_every_step_on_a_dask_worker(dask_runs):
    assert {task: r.success for task, r in dask_runs["results"].items()} == {task: True for task in dask_runs["keys"]}
    pids = {step["pid"] for steps in dask_runs["steps"].values() for step in steps.values()}
    assert os.getpid() not in pids and pids == dask_runs["worker_pids"] and len(pids) == 2


def test_the_two_partitions_ran_in_parallel(dask_runs):
    steps = dask_runs["steps"]
    intervals = [(s["start"], s["end"]) for run in steps.values() for s in run.values()]
    assert most_steps_running_at_once(intervals) == 2
    # a step of one partition overlapped a step of the other, so the runs shared the cluster at the same time
    first, second = (list(run.values()) for run in steps.values())
    assert any(a["start"] < b["end"] and b["start"] < a["end"] for a in first for b in second)


@pytest.mark.parametrize("task", ["put_block_on_plate", "open_drawer"])
def test_every_per_video_asset_materialised(dask_runs, task):
    instance, key, run_id = dask_runs["instance"], dask_runs["keys"][task], dask_runs["results"][task].run_id
    materialised = {(e.dagster_event.asset_key.to_user_string(), e.dagster_event.partition)
                    for e in instance.all_logs(run_id, of_type=dg.DagsterEventType.ASSET_MATERIALIZATION)}
    assert materialised == {(asset, key) for asset in VIDEO_ASSETS}
    checks = [e.dagster_event.event_specific_data
              for e in instance.all_logs(run_id, of_type=dg.DagsterEventType.ASSET_CHECK_EVALUATION)]
    assert checks and all(c.passed for c in checks)
    instruction = load_bundle(dask_runs["store"].bundle_folder(dg.AssetKey("task_recognition"), key)).doc["instruction"]
    assert instruction == task.replace("_", " ").replace("put block on plate", "put the block on the plate") \
        .replace("open drawer", "open the drawer")
