"""Table 4 (d): the adapter's manipulation comparison on keypoints, on the rendered views, or both
(prints a table and a JSON summary; not a test).

    .venv/bin/python bench/comparison.py --tasks put_block_on_plate,open_drawer,stack_blocks --env unseen \
        --trials 10 [--demos 2]

The skill of each task is learned from ``--demos`` recorded demos (cached in the bench cache, see
bench/demos.py) with privileged perception and the geometric reasoner, and adapted to one scene of the
evaluation environment, as `vlmimic evaluate` does; then every comparison variant runs the same
seeded episodes. Beside success, it reports the true 3-D discrepancy (the keypoint measure) left
after adaptation alone, for the same scenes: what each comparison actually achieves, whatever it
believes (the visual comparison's own figure is a reading of the pictures).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from demos import demo


def skill_for_env(task_id: str, env: str, demos: int):
    from vlmimic_pipeline.adaptation.planning import adapt_skill
    from vlmimic_pipeline.evaluation.episodes import evaluation_seeds, observe_scenario
    from vlmimic_pipeline.grounding.observation import PerceptionConfig
    from vlmimic_pipeline.grounding.pipeline import ground, video_knowledge_of
    from vlmimic_pipeline.io.mcap_video import DemoVideo
    from vlmimic_pipeline.reasoning.protocol import make_reasoner
    from vlmimic_pipeline.skills.bank import build_knowledge_bank

    reasoner = make_reasoner("geometric")
    knowledge = []
    for seed in range(1, demos + 1):
        path = demo(task_id, seed, width=160, height=120)
        knowledge.append(video_knowledge_of(ground(DemoVideo(path), PerceptionConfig(), reasoner), path.stem))
    bank = build_knowledge_bank(knowledge, reasoner)
    _, objects, instruction = observe_scenario(task_id, env, evaluation_seeds(task_id, env, 1)[0])
    return adapt_skill(bank, instruction, dict(sorted(objects.items())), reasoner)


def true_discrepancies(task: str, env: str, trials: int, skill, comparison: str) -> list[float]:
    """Per trial and adaptable step: the 3-D keypoint discrepancy of the adapted trajectory after
    `adapt_step` with ``comparison``, measured by the keypoint comparison (no execution)."""
    import numpy as np

    from vlmimic_pipeline.adaptation.iterative import (
        ADAPTABLE_FAMILIES,
        adapt_manipulation_once,
        adapt_step,
        reference_demo,
    )
    from vlmimic_pipeline.evaluation.episodes import evaluation_seeds, observe_scenario
    from vlmimic_pipeline.reasoning.protocol import make_reasoner

    reasoner, found = make_reasoner("geometric"), []
    for seed in evaluation_seeds(task, env, trials):
        _, seen, _ = observe_scenario(task, env, seed)
        for step in skill.steps:
            if step.manipulation.family not in ADAPTABLE_FAMILIES or not {step.slave, step.master} <= set(seen):
                continue
            slave, master = seen[step.slave], seen[step.master]
            adapted, _ = adapt_step(step, slave, master, reasoner, comparison=comparison,
                                    rng=np.random.default_rng([seed, 2]))
            demo = reference_demo(adapted.manipulation, slave, master)
            answer, _ = adapt_manipulation_once(adapted.manipulation, demo, slave, master, reasoner, "keypoint")
            found.append(answer.discrepancy_m)
    return found


def main() -> None:
    from vlmimic_pipeline.evaluation.episodes import (
        EpisodeConfig,
        evaluation_seeds,
        run_episode,
    )
    from vlmimic_pipeline.evaluation.variants import VARIANTS

    parser = argparse.ArgumentParser()
    parser.add_argument("--tasks", default="put_block_on_plate,open_drawer,stack_blocks")
    parser.add_argument("--env", default="unseen")
    parser.add_argument("--trials", type=int, default=10)
    parser.add_argument("--demos", type=int, default=2)
    parser.add_argument("--adaptation-only", action="store_true", help="skip the episodes")
    args = parser.parse_args()
    say = lambda line: print(line, file=sys.stderr, flush=True)
    variants = [v for v in VARIANTS.values() if v.family == "comparison"]
    results = []
    for task in args.tasks.split(","):
        skill = skill_for_env(task, args.env, args.demos)
        for variant in variants:
            config = EpisodeConfig().with_variant(variant)
            true = true_discrepancies(task, args.env, args.trials, skill, variant.comparison)
            successes, iterations, discrepancies, started = 0, [], [], time.perf_counter()
            for seed in evaluation_seeds(task, args.env, 0 if args.adaptation_only else args.trials):
                result = run_episode(task, args.env, seed, skill, config)
                successes += result.success
                for step in result.adaptation:
                    iterations.append(step["iterations"])
                    if step["discrepancy_m"] is not None:
                        discrepancies.append(step["discrepancy_m"])
                say(f"{task} {variant.name} seed {seed}: {'success' if result.success else result.failure_reason}"
                    f" ({result.adaptation_summary()})")
            results.append({"task": task, "env": args.env, "variant": variant.name, "successes": successes,
                            "trials": 0 if args.adaptation_only else args.trials,
                            "mean_iterations": sum(iterations) / max(len(iterations), 1),
                            "mean_final_discrepancy_mm": 1000 * sum(discrepancies) / len(discrepancies)
                            if discrepancies else None,
                            "true_discrepancy_mm": {"mean": 1000 * sum(true) / len(true), "max": 1000 * max(true),
                                                    "steps": len(true)} if true else None,
                            "seconds": round(time.perf_counter() - started, 1)})
    print(f"{'task':22s} {'variant':20s} success  iterations  own final discrepancy (mm)  "
          f"true 3-D discrepancy mean/max (mm)  seconds")
    for r in results:
        found = "n/a" if r["mean_final_discrepancy_mm"] is None else f"{r['mean_final_discrepancy_mm']:.2f}"
        true = "n/a" if r["true_discrepancy_mm"] is None else \
            f"{r['true_discrepancy_mm']['mean']:.2f} / {r['true_discrepancy_mm']['max']:.2f}"
        print(f"{r['task']:22s} {r['variant']:20s} {r['successes']:3d}/{r['trials']:<3d} {r['mean_iterations']:10.2f}"
              f"  {found:>26s}  {true:>34s}  {r['seconds']:7.1f}")
    print(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
