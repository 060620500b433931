"""Benchmark: grounding accuracy against ground truth, privileged against pixel-only perception.

    .venv/bin/python bench/grounding_accuracy.py [--tasks a,b,...] [--seeds 1,2,3]
        [--perception privileged,pixels,gripper_icp] [--folder DIR]

Grounds 320x240 15 fps demos of a spread of the suite's tasks (recorded once into the bench cache)
with each perception configuration and measures them with evaluation/grounding_accuracy.py:
privileged (recorded masks and hand pose), pixels (pixel segmenter, recorded hand pose) and
gripper_icp (pixel segmenter and the gripper_icp hand tracker: RGB-D and intrinsics only). Prints
the per-video table, the summary per configuration and per task against issue 4's targets, and
merges them into bench/results.json under "grounding_accuracy".
"""

from __future__ import annotations

import os

for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

import argparse
import sys
from pathlib import Path

import numpy as np
from demos import demo
from results import merge

TASKS = ("put_block_on_plate", "open_drawer", "stack_blocks", "take_lid_off_saucepan", "open_door",
         "pour_cup_to_cup")
PERCEPTIONS = {
    "privileged": {"segmenter": "instances", "hand_pose": "recorded"},
    "pixels": {"segmenter": "pixels", "hand_pose": "recorded"},
    "gripper_icp": {"segmenter": "pixels", "hand_pose": "gripper_icp"},
}
TARGETS = {"boundary_within_2": (">=", 0.90), "object_translation_m": ("<", 0.01),
           "object_rotation_deg": ("<", 5.0), "instruction_accuracy": (">=", 0.95),
           "phase_accuracy": (">=", 0.95), "master_slave_accuracy": (">=", 0.95)}
COLUMNS = ["task", "segments", "boundary_within_2", "phase_accuracy", "master_slave_accuracy", "instruction_ok",
           "object_translation_m", "object_rotation_deg", "gripper_translation_m", "gripper_rotation_deg",
           "hand_missing_fraction", "timings_s", "error"]


def meets(summary: dict) -> dict[str, bool]:
    out = {}
    for figure, (op, bound) in TARGETS.items():
        value = summary[figure]
        out[figure] = bool(np.isfinite(value) and (value >= bound if op == ">=" else value < bound))
    return out


def main() -> None:
    from vlmimic_pipeline.evaluation.grounding_accuracy import accuracy_table, summary
    from vlmimic_pipeline.grounding.observation import PerceptionConfig

    parser = argparse.ArgumentParser()
    parser.add_argument("--tasks", default=",".join(TASKS))
    parser.add_argument("--seeds", default="1,2,3")
    parser.add_argument("--perception", default=",".join(PERCEPTIONS))
    parser.add_argument("--folder", help="demo folder (default: the bench cache, 320x240 at 15 fps)")
    args = parser.parse_args()
    tasks, seeds = args.tasks.split(","), [int(s) for s in args.seeds.split(",")]
    folder = Path(args.folder) if args.folder else None
    paths = [demo(task, seed, folder=folder) for task in tasks for seed in seeds]
    document = {"videos": [str(p) for p in paths], "tasks": tasks, "seeds": seeds,
                "targets": {k: f"{op} {v}" for k, (op, v) in TARGETS.items()}, "perceptions": {}}
    for name in args.perception.split(","):
        config = PerceptionConfig(**PERCEPTIONS[name])
        table = accuracy_table(paths, config, progress=lambda line: print(f"  {line}", file=sys.stderr))
        table.insert(0, "task", [next(t for t in tasks if Path(v).name.startswith(t + "_seen")) for v in table["video"]])
        overall = summary(table)
        per_task = {task: summary(rows) for task, rows in table.groupby("task", sort=False)}
        document["perceptions"][name] = {"config": PERCEPTIONS[name], "summary": overall, "meets_targets": meets(overall),
                                         "per_task": per_task,
                                         "rows": table.drop(columns=["video"]).to_dict("records")}
        print(f"\n[{name}] {PERCEPTIONS[name]}")
        with_names = table.assign(video=[Path(v).stem for v in table["video"]]).set_index("video")
        print(with_names[COLUMNS].to_string(float_format=lambda x: f"{x:.3f}"))
        print("  summary: " + ", ".join(f"{k}={v:.3f}" if isinstance(v, float) else f"{k}={v}"
                                         for k, v in overall.items()))
        print(f"  targets met: {meets(overall)}")
    print(f"wrote {merge('grounding_accuracy', document)}")


if __name__ == "__main__":
    main()
