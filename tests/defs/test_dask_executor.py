"""Scale-out: the per-video job of the unchanged definitions, both tiny demos at once on a two-worker Dask cluster."""

from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor

import dagster as dg
import pytest
from distributed import Client, LocalCluster

from tests.defs.dask_definitions import run_partition_on_dask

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
    (root / "dagster_home").mkdir()
    keys = {task: video_partition_key(path) for task, path in tiny_demos.items()}
    roots = sorted({str(p.parent) for p in tiny_demos.values()})
    with dg.instance_for_test(temp_dir=str(root / "dagster_home")) as instance, \
            LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                         dashboard_address=None) as cluster, Client(cluster) as client:
        worker_pids = set(client.run(os.getpid).values())
        instance.add_dynamic_partitions("videos", list(keys.values()))
        # one run per partition (a bundle holds one partition), each orchestrated from its own process,
        # as a run launcher would; the steps of both go to the same two workers
        with ProcessPoolExecutor(max_workers=len(keys), mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = {task: pool.submit(run_partition_on_dask, instance.get_ref(), artifacts, roots,
                                         cluster.scheduler_address, key, QUIET) for task, key in keys.items()}
            runs = {task: future.result(timeout=240) for task, future in futures.items()}
        yield {"instance": instance, "keys": keys, "runs": runs, "worker_pids": worker_pids,
               "store": BundleIOManager(root=artifacts),
               "steps": {task: step_intervals(instance, run_id) for task, (run_id, _) in runs.items()}}


def test_both_runs_succeed_with_every_step_on_a_dask_worker(dask_runs):
    assert {task: ok for task, (_, ok) in dask_runs["runs"].items()} == {task: True for task in dask_runs["keys"]}
    first, second = dask_runs["steps"].values()
    # both runs executed the whole plan (every asset and its checks), each step to its end
    assert set(first) == set(second) and set(first) > set(VIDEO_ASSETS)
    assert all("end" in step for steps in (first, second) for step in steps.values())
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
    instance, key, run_id = dask_runs["instance"], dask_runs["keys"][task], dask_runs["runs"][task][0]
    materialised = {(e.dagster_event.asset_key.to_user_string(), e.dagster_event.partition)
                    for e in instance.all_logs(run_id, of_type=dg.DagsterEventType.ASSET_MATERIALIZATION)}
    assert materialised == {(asset, key) for asset in VIDEO_ASSETS}
    checks = [e.dagster_event.event_specific_data
              for e in instance.all_logs(run_id, of_type=dg.DagsterEventType.ASSET_CHECK_EVALUATION)]
    assert checks and all(c.passed for c in checks)
    instruction = load_bundle(dask_runs["store"].bundle_folder(dg.AssetKey("task_recognition"), key)).doc["instruction"]
    assert instruction == task.replace("_", " ").replace("put block on plate", "put the block on the plate") \
        .replace("open drawer", "open the drawer")
