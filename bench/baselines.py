"""Success of the baselines per task (prints a table; not a test).

    .venv/bin/python bench/baselines.py --tasks put_block_on_plate,open_drawer --trials 10 \
        --videos 5 --work /tmp/baselines [--baselines open_loop_replay,behaviour_cloning,code_as_policies]

The knowledge bank for `open_loop_replay` is built from ``--videos`` recorded demos per task with the
pipeline's grounding and learning functions (no Dagster); it and the BC weights are cached in --work.
"""

from __future__ import annotations

import argparse
import pickle
import sys
import time
from pathlib import Path


def ground_knowledge(path: Path, reasoner):
    """One video's `VideoKnowledge`, from the same library calls the per-video assets make."""
    from vlmimic_pipeline.grounding.observation import PerceptionConfig
    from vlmimic_pipeline.grounding.pipeline import ground, video_knowledge_of
    from vlmimic_pipeline.io.mcap_video import DemoVideo

    return video_knowledge_of(ground(DemoVideo(path), PerceptionConfig(), reasoner), path.stem)


def bank_for(tasks: list[str], videos: int, work: Path):
    from vlmimic_pipeline.reasoning.protocol import make_reasoner
    from vlmimic_pipeline.sim.demos import generate_demos
    from vlmimic_pipeline.skills.bank import build_knowledge_bank

    cache = work / f"bank_{'_'.join(sorted(tasks))}_{videos}.pkl"
    if cache.exists():
        return pickle.loads(cache.read_bytes())
    paths = generate_demos(tasks, videos, "seen", 0, work / "demos", progress=lambda line: None)
    reasoner = make_reasoner("geometric")
    bank = build_knowledge_bank([ground_knowledge(p, reasoner) for p in paths], reasoner)
    cache.write_bytes(pickle.dumps(bank))
    return bank


def main() -> None:
    from vlmimic_pipeline.evaluation.baselines import BASELINES, run_baseline_trials

    parser = argparse.ArgumentParser()
    parser.add_argument("--tasks", default="put_block_on_plate,open_drawer")
    parser.add_argument("--baselines", default=",".join(sorted(BASELINES)))
    parser.add_argument("--env", default="seen")
    parser.add_argument("--trials", type=int, default=10)
    parser.add_argument("--videos", type=int, default=5)
    parser.add_argument("--demos", type=int, default=100, help="state-only demos for behaviour_cloning")
    parser.add_argument("--work", type=Path, default=Path("/tmp/vlmimic-baselines"))
    args = parser.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)
    tasks = args.tasks.split(",")
    say = lambda line: print(line, file=sys.stderr, flush=True)      # noqa: E731
    bank = bank_for(tasks, args.videos, args.work) if "open_loop_replay" in args.baselines else None
    results = []
    for name in args.baselines.split(","):
        options = {"demos": args.demos} if name == "behaviour_cloning" else None
        for task in tasks:
            started = time.perf_counter()
            table = run_baseline_trials(name, task, args.env, trials=args.trials, bank=bank, work_dir=args.work,
                                        progress=say, options=options)
            results.append((name, task, int(table["success"].sum()), len(table), time.perf_counter() - started,
                            table.loc[~table["success"], "failure_reason"].value_counts().head(2).to_dict()))
    print(f"{'baseline':20s} {'task':22s} success  seconds  main failure reasons")
    for name, task, ok, n, seconds, reasons in results:
        print(f"{name:20s} {task:22s} {ok:3d}/{n:<3d} {seconds:8.1f}  {reasons}")


if __name__ == "__main__":
    main()
