"""The performance section of the report: the figures `bench/` measured, against issue 10's targets.

Input is ``bench/results.json`` as the bench scripts write it (``bench/results.py merge``): one key
per script. A script that has not been run leaves its rows out; nothing here measures anything.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from vlmimic_pipeline.evaluation.report import MISSING, Table, _figure_png

STAGE_PLOT = "grounding_stage_fps.png"


def load_bench_results(path: Path) -> dict[str, Any]:
    """The parsed results file, or {} when there is none (no benchmark has been run)."""
    path = Path(path)
    if not path.is_file():
        return {}
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as error:
        raise ValueError(f"{path}: not a readable benchmark results file ({error})") from error


def _get(results: dict, *keys):
    value: Any = results
    for key in keys:
        if not isinstance(value, dict) or key not in value:
            return None
        value = value[key]
    return value


# (measure, keys into results.json, format, target as text, test of the target or None, script)
_Row = tuple[str, tuple[str, ...], str, str, Callable[[float], bool] | None, str]
ROWS: tuple[_Row, ...] = (
    ("MCAP frames() throughput / raw decode floor", ("io_decode", "frames_vs_floor_throughput"), "{:.0%}",
     ">= 70 %", lambda v: v >= 0.70, "io_decode.py"),
    ("MCAP open (full validation) + frames / floor", ("io_decode", "open_plus_frames_vs_floor_throughput"),
     "{:.0%}", MISSING, None, "io_decode.py"),
    ("grounding 150 frames 320x240, pixel-only (pixels + gripper_icp), s",
     ("grounding", "gripper_icp", "end_to_end_s"), "{:.2f}", "< 10 s", lambda v: v < 10.0, "grounding.py"),
    ("grounding 150 frames, pixels segmenter + recorded hand, s", ("grounding", "pixels", "end_to_end_s"),
     "{:.2f}", MISSING, None, "grounding.py"),
    ("grounding 150 frames, privileged, s", ("grounding", "privileged", "end_to_end_s"), "{:.2f}",
     MISSING, None, "grounding.py"),
    ("unchanged rerun / full run (time)", ("pipeline_incremental", "rerun_vs_full_time"), "{:.2%}",
     "< 5 %", lambda v: v < 0.05, "pipeline_incremental.py"),
    ("add 1 video to 50: per-video work recomputed", ("pipeline_incremental", "add_one_per_video_time_fraction"),
     "{:.1%}", "< 5 %", lambda v: v < 0.05, "pipeline_incremental.py"),
    ("2 workers vs 1, per-video grounding", ("parallel", "grounding", "speedup"), "{:.2f}x", ">= 1.7x",
     lambda v: v >= 1.7, "parallel.py"),
    ("2 workers vs 1, evaluation episodes", ("parallel", "episodes", "speedup"), "{:.2f}x", ">= 1.7x",
     lambda v: v >= 1.7, "parallel.py"),
    ("OMPL planning, median s", ("sim_speed", "planning", "median_s"), "{:.3f}", "< 0.2 s",
     lambda v: v < 0.2, "sim_speed.py"),
    ("OMPL planning, p95 s", ("sim_speed", "planning", "p95_s"), "{:.3f}", MISSING, None, "sim_speed.py"),
    ("IK, median s", ("sim_speed", "ik", "median_s"), "{:.4f}", MISSING, None, "sim_speed.py"),
    ("episodes per minute per core", ("sim_speed", "episodes_per_minute_per_core"), "{:.1f}", MISSING, None,
     "sim_speed.py"),
    ("MLflow batch logging / episode time", ("overheads", "mlflow", "batch_overhead_vs_episode"), "{:.2%}",
     MISSING, None, "overheads.py"),
    ("Dagster per asset, in-process, s", ("overheads", "dagster", "in_process_per_asset_s"), "{:.3f}", MISSING,
     None, "overheads.py"),
    ("Dagster per asset, multiprocess, s", ("overheads", "dagster", "multiprocess_per_asset_s"), "{:.2f}",
     MISSING, None, "overheads.py"),
)


def benchmark_table(results: dict[str, Any]) -> Table:
    """One row per figure the benchmarks recorded: value, target and whether it is met."""
    rows = []
    for measure, keys, fmt, target, test, script in ROWS:
        value = _get(results, *keys)
        if not isinstance(value, (int, float)):
            continue
        met = MISSING if test is None else ("yes" if test(float(value)) else "no")
        rows.append([measure, fmt.format(value), target, met, f"bench/{script}"])
    machine = results.get("machine") or {}
    note = (f"Measured {results.get('measured_at', 'at an unrecorded time')} on {machine.get('cpus', '?')} cores "
            f"(load average {machine.get('load_avg_1m', '?')} when last written); figures from bench/results.json, "
            "each written by the script named. A shared, loaded machine lowers the speed-ups.")
    if not rows:
        note = "No benchmark figures: run the scripts in bench/ (they write bench/results.json)."
    return Table(title="Performance (issue 10's targets)", columns=["measure", "value", "target", "met", "script"],
                 rows=rows, note=note)


def stage_rates(results: dict[str, Any]) -> dict[str, dict[str, float]]:
    """{perception: {stage: frames per second}} from bench/grounding.py's figures."""
    out: dict[str, dict[str, float]] = {}
    for perception in ("privileged", "pixels", "gripper_icp"):
        stages = _get(results, "grounding", perception, "stages") or {}
        rates = {stage: float(f["frames_per_s"]) for stage, f in stages.items()
                 if isinstance(f, dict) and isinstance(f.get("frames_per_s"), (int, float))}
        if rates:
            out[perception] = rates
    return out


def stage_rate_plot(rates: dict[str, dict[str, float]], decode_fps: float | None) -> bytes:
    """Horizontal bars of frames per second per grounding stage and perception (log scale)."""
    stages = sorted({stage for per in rates.values() for stage in per})
    figure = Figure(figsize=(7.5, 0.45 * len(stages) * max(1, len(rates)) + 1.2), layout="constrained")
    axis = figure.subplots()
    height = 0.8 / max(1, len(rates))
    positions = np.arange(len(stages))
    for index, (perception, per) in enumerate(sorted(rates.items())):
        values = [per.get(stage, np.nan) for stage in stages]
        axis.barh(positions + index * height, values, height=height, label=perception, color=f"C{index}")
    if decode_fps:
        axis.axvline(decode_fps, color="k", linestyle="--", linewidth=1, label="decoding alone")
    axis.set_yticks(positions + height * (len(rates) - 1) / 2, stages)
    axis.set_xscale("log")
    axis.set_xlabel("frames per second (one process)")
    axis.legend(loc="lower right", fontsize=8)
    return _figure_png(figure)
