"""Benchmark: end-to-end success with pixel perception against privileged perception, same episodes.

    .venv/bin/python bench/perception_comparison.py --tasks ID,ID [--no-merge]

Reads the episode tables two `bench/adapter_suite.py` runs left next to the cache (one with
``--segmenter instances``, one with ``--segmenter pixels``, the same ``--tasks``, trials and bank, so
both learn from the same demonstration videos and are evaluated on the same seeds), pairs their
episodes by task, environment, object pool, setting and seed, and prints per task and environment
the success of each and the difference in points (issue 4: pixels within 5 points of privileged).
Merges the figures into bench/results.json under "perception_comparison".
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict

from demos import CACHE
from results import merge


def episodes(segmenter: str, tasks: str) -> dict[tuple, bool]:
    path = CACHE / "adapter_suite" / f"episodes-{segmenter}-{tasks.replace(',', '+')[:80]}.json"
    if not path.exists():
        sys.exit(f"{path}: no such episode table; run bench/adapter_suite.py --segmenter {segmenter} "
                 f"--tasks {tasks} first")
    rows = json.loads(path.read_text())
    return {(r["task"], r["env"], r["pool"], r["setting"], r["seed"]): bool(r["success"]) for r in rows}


def compare(privileged: dict[tuple, bool], pixels: dict[tuple, bool]) -> dict:
    """Success of each perception on the episodes both ran, per (task, env) and per env overall."""
    shared = sorted(set(privileged) & set(pixels))
    cells: dict[tuple, list[tuple[bool, bool]]] = defaultdict(list)
    for key in shared:
        task, env, pool, setting, _ = key
        if pool == "builtin" and setting == "default":
            cells[(task, env)].append((privileged[key], pixels[key]))
            cells[("all", env)].append((privileged[key], pixels[key]))

    def rates(pairs):
        n = len(pairs)
        a, b = sum(p for p, _ in pairs) / n, sum(q for _, q in pairs) / n
        return {"episodes": n, "privileged": round(a, 3), "pixels": round(b, 3), "points": round(100 * (b - a), 1)}

    return {f"{task}@{env}": rates(pairs) for (task, env), pairs in sorted(cells.items())}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--tasks", required=True, help="the --tasks both adapter_suite runs were given")
    parser.add_argument("--no-merge", action="store_true")
    args = parser.parse_args()
    figures = compare(episodes("instances", args.tasks), episodes("pixels", args.tasks))
    print("| task | env | episodes | privileged | pixels | points |\n|---|---|---|---|---|---|")
    for key, row in figures.items():
        task, env = key.split("@")
        print(f"| `{task}` | {env} | {row['episodes']} | {row['privileged']:.2f} | {row['pixels']:.2f} "
              f"| {row['points']:+.1f} |")
    if not args.no_merge:
        merge("perception_comparison", {"tasks": args.tasks.split(","), "cells": figures,
                                        "command": "bench/perception_comparison.py " + " ".join(sys.argv[1:])})


if __name__ == "__main__":
    main()
