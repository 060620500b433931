"""Four processes logging to one embedded SQLite MLflow store at once lose no run and no metric."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from tests.reliability.mlflow_child import episodes
from vlmimic_pipeline.evaluation.tracking import (
    TrackingConfig,
    episode_metrics,
    get_client,
    read_runs,
)

ROOT = Path(__file__).resolve().parents[2]
WORKERS, RUNS = 4, 2


def test_four_processes_logging_at_once_lose_no_metric(tmp_path, record_case):
    go = tmp_path / "go"
    children = [subprocess.Popen([sys.executable, "-m", "tests.reliability.mlflow_child", str(tmp_path), str(w),
                                  str(RUNS), str(go)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                 text=True, env={**os.environ}) for w in range(WORKERS)]
    try:
        for child in children:
            assert child.stdout.readline().strip() == "ready", child.stderr.read()[-3000:]
        go.touch()                                         # all four start logging at the same moment
        results = [child.communicate(timeout=300) for child in children]
    finally:
        for child in children:
            if child.poll() is None:
                child.kill()
    for child, (out, err) in zip(children, results):
        assert child.returncode == 0 and out.strip() == "done", err[-3000:]
    config = TrackingConfig(tracking_uri=f"sqlite:///{tmp_path}/mlflow.db", artifact_root=f"{tmp_path}/artifacts")
    runs = read_runs(config, "concurrent").set_index("run_name")
    assert len(runs) == WORKERS * RUNS and set(runs["status"]) == {"FINISHED"}
    client = get_client(config)
    missing = []
    for worker in range(WORKERS):
        for run in range(RUNS):
            row = runs.loc[f"w{worker}/r{run}"]
            for key, value in episode_metrics(episodes(worker, run)).items():
                if row.get(f"metrics.{key}") != value:
                    missing.append((worker, run, key))
            history = client.get_metric_history(row["run_id"], "step_value")
            if sorted((m.step, m.value) for m in history) != [(s, float(worker * 100 + run * 10 + s))
                                                               for s in range(5)]:
                missing.append((worker, run, "step_value"))
    assert missing == []
    metrics = WORKERS * RUNS * (len(episode_metrics(episodes(0, 0))) + 5)
    record_case("concurrency", f"{WORKERS} processes logging {RUNS} runs each to one SQLite MLflow store at once",
                f"all {WORKERS * RUNS} runs FINISHED; all {metrics} metric values (aggregates and step history) "
                "read back exactly")
