"""Benchmark: constraint learning time per subtask, for every trajectory family.

    .venv/bin/python bench/constraint_learning.py [--demos 5] [--repeat 3]

For each family, learns a manipulation constraint from N synthetic demonstrations (the fixtures of
the family tests) and a grasp constraint from N grasps, with the offline geometric reasoner, and
prints seconds per subtask (best of R). The floor is one sandboxed run of the learned trajectory
code, which every constraint pays once per demo to measure its reproduction error; the ratio column
is learning time over N such runs.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from timing import best_of  # noqa: E402  (bench/ is on sys.path when a script runs)




def main() -> None:
    from tests.skills.test_family_generalisation import LEARNED_FROM
    from vlmimic_pipeline.geometry import make_matrix
    from vlmimic_pipeline.reasoning.protocol import make_reasoner
    from vlmimic_pipeline.skills.constraints import (
        GraspDemo, ManipulationDemo, learn_grasp_constraint, learn_manipulation_constraint)
    from vlmimic_pipeline.skills.families import props_for
    from vlmimic_pipeline.skills.sandbox import run_trajectory_code

    parser = argparse.ArgumentParser()
    parser.add_argument("--demos", type=int, default=5)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    reasoner = make_reasoner("geometric")
    rng = np.random.default_rng(0)
    grasps = [GraspDemo(make_matrix(np.diag([1.0, -1.0, -1.0]), [rng.normal(0, 0.003), 0.0, 0.01]).tolist(),
                        [0.05, 0.05, 0.05], 0.045, f"v{i}") for i in range(args.demos)]
    grasp_s, _ = best_of(args.repeat, lambda: learn_grasp_constraint("block", "grasp the block", grasps, reasoner))
    print(f"grasp constraint from {args.demos} grasps: {grasp_s * 1000:8.1f} ms")
    print(f"{'family':18s} {'learn (ms)':>11s} {'sandbox run (ms)':>17s} {'ratio':>7s}")
    for family, demo in LEARNED_FROM.items():
        demos = [ManipulationDemo(demo["keypoints"], demo["slave_extents"], demo["master_extents"], f"v{i}")
                 for i in range(args.demos)]
        learn_s, record = best_of(args.repeat, lambda: learn_manipulation_constraint(
            "slave", "master", "subtask", demos, reasoner)[0])
        props = props_for(demos[0].keypoints[0], demos[0].slave_extents, demos[0].master_extents)
        run_s, _ = best_of(args.repeat, lambda: run_trajectory_code(record.code, props))
        print(f"{family:18s} {learn_s * 1000:11.1f} {run_s * 1000:17.1f} {learn_s / (args.demos * run_s):7.2f}"
              f"   (learned as {record.family})")


if __name__ == "__main__":
    main()
