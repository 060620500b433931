"""One of several processes logging to the same embedded (SQLite) MLflow store at the same moment.

    python -m tests.reliability.mlflow_child DB_DIR WORKER RUNS GO_FILE
Prints "ready" once its client is set up, waits for GO_FILE, then logs RUNS evaluation runs, each with
the metrics of a distinct episode table plus per-step metric history.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import pandas as pd


def episodes(worker: int, run: int) -> pd.DataFrame:
    outcomes = [(worker + run + i) % 3 != 0 for i in range(6)]
    return pd.DataFrame({"task": "open_drawer", "env": "seen", "variant": "default", "seed": range(6),
                         "success": outcomes, "failure_reason": "", "planning_time_s": [0.1 * (worker + 1)] * 6,
                         "steps": [10 * (run + 1)] * 6})


def main(db_dir: str, worker: int, runs: int, go: str) -> None:
    from vlmimic_pipeline.evaluation.tracking import (
        TrackingConfig,
        get_client,
        log_evaluation,
    )

    config = TrackingConfig(tracking_uri=f"sqlite:///{db_dir}/mlflow.db", artifact_root=f"{db_dir}/artifacts")
    client = get_client(config)
    print("ready", flush=True)
    while not Path(go).exists():
        time.sleep(0.01)
    for run in range(runs):
        run_id = log_evaluation(config, experiment="concurrent", run_name=f"w{worker}/r{run}",
                                episodes=episodes(worker, run), params={"worker": worker, "run": run},
                                tags={"partition": f"w{worker}|r{run}"})
        for step in range(5):
            client.log_metric(run_id, "step_value", float(worker * 100 + run * 10 + step), step=step)
    print("done", flush=True)


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4])
