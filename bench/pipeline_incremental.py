"""Benchmark: incremental cost of the asset graph (GraphRunner.run_all, as `vlmimic run` does).

    nice .venv/bin/python bench/pipeline_incremental.py [--videos 50] [--fps 8]

With N ingested tiny videos (alternating open_drawer / put_block_on_plate, recorded once and cached),
on a fresh ephemeral Dagster instance and temp artifact root, tracker and baseline cache:
1. a full run_all (EvaluationSettings(trials=1), scenarios open_drawer@seen, put_block_on_plate@seen);
2. an unchanged rerun: its cost as a fraction of the full run (target < 5 %);
3. one more video: the fraction of per-video work recomputed, by materialised per-video partitions
   and by time (target < 5 %), plus what the aggregates cost on top.
Writes figures to bench/results.json under "pipeline_incremental".
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections import defaultdict
from pathlib import Path

from demos import CACHE, demo
from results import merge, ratio

TASKS = ("open_drawer", "put_block_on_plate")
SCENARIOS = ["open_drawer@seen", "put_block_on_plate@seen"]


def record_videos(count: int, fps: float, folder: Path) -> list[Path]:
    paths, seed = [], 1
    while len(paths) < count:
        for task in TASKS:
            if len(paths) < count:
                try:
                    paths.append(demo(task, seed, fps=fps, folder=folder))
                except Exception as error:  # noqa: BLE001  a failed demonstration leaves no file; take the next seed
                    print(f"  {task} seed {seed}: not recorded ({type(error).__name__}: {error})")
        seed += 1
    return paths


def main() -> None:
    import dagster as dg

    from vlmimic_pipeline.definitions import build_definitions
    from vlmimic_pipeline.defs.io_managers import BundleIOManager
    from vlmimic_pipeline.defs.resources import (
        EvaluationSettings,
        MlflowTracker,
        VideoLibrary,
    )
    from vlmimic_pipeline.defs.runner import GraphRunner
    from vlmimic_pipeline.io.ingest import video_partition_key

    parser = argparse.ArgumentParser()
    parser.add_argument("--videos", type=int, default=50)
    parser.add_argument("--fps", type=float, default=8.0)
    args = parser.parse_args()

    videos_folder = CACHE / f"incremental@{args.fps:g}"
    started = time.perf_counter()
    paths = record_videos(args.videos + 1, args.fps, videos_folder)
    record_s = time.perf_counter() - started
    base, added = paths[:-1], paths[-1]
    print(f"{len(base)} + 1 videos in {videos_folder} ({record_s:.0f} s to record or find)")

    class TimedRunner(GraphRunner):
        """GraphRunner that also times each materialise call (fresh checks included) by kind."""

        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            self.seconds = defaultdict(float)

        def materialise(self, keys, partition, label):
            started = time.perf_counter()
            try:
                return super().materialise(keys, partition, label)
            finally:
                self.seconds["per_video" if label.startswith("video") else "aggregate"] += time.perf_counter() - started

    root = Path(tempfile.mkdtemp(prefix="vlmimic-incremental-"))
    store = BundleIOManager(root=str(root / "artifacts"))
    tracker = MlflowTracker(tracking_uri=f"sqlite:///{root / 'mlflow.db'}", artifact_root=str(root / "mlflow"),
                            experiment="bench-incremental")
    defs = build_definitions(io_manager=store, library=VideoLibrary(roots=[str(videos_folder)]), tracker=tracker,
                             evaluation=EvaluationSettings(trials=1, baseline_cache=str(root / "baselines")))
    instance = dg.DagsterInstance.ephemeral()
    keys = [video_partition_key(p) for p in base]

    def run(video_keys):
        runner = TimedRunner(defs, instance)
        started = time.perf_counter()
        summary = runner.run_all(video_keys, scenario_keys=SCENARIOS)
        return summary, time.perf_counter() - started, dict(runner.seconds)

    full, full_s, full_parts = run(keys)
    rerun, rerun_s, _ = run(keys)
    more, more_s, more_parts = run(keys + [video_partition_key(added)])

    def per_video(summary) -> list[str]:
        return [m for m in summary.materialised if m.split("[")[1].startswith("video")]

    full_pv, more_pv = per_video(full), per_video(more)
    figures = {
        "videos": len(base), "fps": args.fps, "record_or_find_s": record_s,
        "full": {"wall_s": full_s, "materialised": len(full.materialised), "per_video_materialised": len(full_pv),
                 "failed": full.failed, "per_video_s": full_parts.get("per_video", 0.0),
                 "aggregate_s": full_parts.get("aggregate", 0.0), "dagster_runs": len(full.dagster_run_ids)},
        "unchanged_rerun": {"wall_s": rerun_s, "materialised": len(rerun.materialised),
                            "up_to_date": len(rerun.up_to_date), "dagster_runs": len(rerun.dagster_run_ids)},
        "add_one": {"wall_s": more_s, "materialised": len(more.materialised), "per_video_materialised": len(more_pv),
                    "failed": more.failed, "per_video_s": more_parts.get("per_video", 0.0),
                    "aggregate_s": more_parts.get("aggregate", 0.0),
                    "aggregates_materialised": sorted(m for m in more.materialised if m not in more_pv)},
        # the figures with targets (< 0.05)
        "rerun_vs_full_time": ratio(rerun_s, full_s),
        "add_one_per_video_partitions_fraction": ratio(len(more_pv), len(full_pv)),
        "add_one_per_video_time_fraction": ratio(more_parts.get("per_video", 0.0), full_parts.get("per_video", 0.0)),
        "add_one_total_vs_full_time": ratio(more_s, full_s),
        "target_fraction": 0.05,
    }
    figures["meets_targets"] = all(v is not None and v < 0.05 for v in (
        figures["rerun_vs_full_time"], figures["add_one_per_video_partitions_fraction"],
        figures["add_one_per_video_time_fraction"]))
    print(f"full run: {full_s:.1f} s, {len(full.materialised)} materialised ({len(full_pv)} per-video), "
          f"{len(full.failed)} failed; per-video {full_parts.get('per_video', 0):.1f} s, "
          f"aggregates {full_parts.get('aggregate', 0):.1f} s")
    print(f"unchanged rerun: {rerun_s:.2f} s = {100 * figures['rerun_vs_full_time']:.2f} % of the full run, "
          f"{len(rerun.materialised)} materialised")
    print(f"add one video: {len(more_pv)}/{len(full_pv)} per-video partitions "
          f"({100 * figures['add_one_per_video_partitions_fraction']:.2f} %), per-video time "
          f"{100 * figures['add_one_per_video_time_fraction']:.2f} %; whole run {more_s:.1f} s "
          f"({100 * figures['add_one_total_vs_full_time']:.1f} % of full, aggregates {more_parts.get('aggregate', 0):.1f} s)")
    print(f"wrote {merge('pipeline_incremental', figures)}")


if __name__ == "__main__":
    main()
