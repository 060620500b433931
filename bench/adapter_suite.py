"""Benchmark: the skill adapter over the task suite (issue 7's targets).

    nice .venv/bin/python bench/adapter_suite.py [--tasks all|ID,ID] [--trials 10]
        [--segmenter instances|pixels] [--demos 5] [--no-ablations] [--no-ycb] [--workers 2]
        [--bank all|evaluated] [--no-merge] [--ablations-only | --ycb-only] [--join EPISODES.json]

Learning: ``--demos`` recorded demonstrations per task (seen environment, cached next to the other
benchmarks' demos; a seed whose demo fails is replaced by the next one), grounded with the chosen
segmenter and the recorded hand pose, with the offline `geometric` reasoner (not a VLM). One knowledge
bank holds every task's videos (all 17 tasks, whatever ``--tasks`` says), as a real bank would, so
retrieval must pick the right task among all of them (``--bank evaluated``: only the evaluated tasks',
for quick checks; such runs are not merged into the results).

Evaluation: ``--trials`` episodes per task and environment on `evaluation_seeds` (their own seed
namespace, never a demo seed): seen, unseen (built-in unseen objects), unseen with the YCB pool for
the pick-and-place family, and on unseen the ablations adapt_iterations 0 (vs the default 4) and
failure_rounds 0 (vs the default 2). Prints per-task and overall success and every failure reason,
merges the figures into bench/results.json under "adapter_suite" (for the instances segmenter;
"adapter_suite_pixels" for pixels), writes docs/adapter.md (instances) or docs/adapter-pixels.md (pixels) and the episode table as JSON
next to the cache. Ctrl-C stops early and summarises the episodes that finished (marked "interrupted").
Episodes run on ``--workers`` spawned processes (the machine is shared: a full run is ~500 episodes).
``--ablations-only`` runs the ablation settings alone, ``--ycb-only`` the unseen YCB cells alone;
``--join`` adds the episode table of an earlier run (its default settings, say), but for the cells
this run ran, before the figures are made, so the parts of a run can be made apart (say which code
each part ran).
"""

from __future__ import annotations

import os

for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

import argparse
import hashlib
import json
import multiprocessing as mp
import sys
import time
from collections import Counter
from pathlib import Path

from demos import CACHE, demo
from results import merge

ROOT = Path(__file__).resolve().parents[1]
YCB = Path(os.environ.get("VLMIMIC_SHARED", ROOT.parent / "shared")) / "objects" / "ycb"
# the tasks that pick an object up and put it somewhere (the paper's pick-and-place family)
PICK_AND_PLACE = ("knife_on_board", "pick_up_cup", "put_block_on_plate", "put_toy_in_drawer", "stack_blocks")
MAX_DEMO_SEEDS = 15
# (setting name, EpisodeConfig overrides); every setting but "default" runs on unseen only
ABLATIONS = {"adapt_iterations_0": {"adapt_iterations": 0}, "failure_rounds_0": {"failure_rounds": 0}}


def grounding_version() -> str:
    """Hash of the code a grounded video depends on: a change there invalidates the cached knowledge."""
    digest = hashlib.sha256()
    for folder in ("grounding", "perception", "io", "reasoning", "skills"):
        for path in sorted((ROOT / "vlmimic_pipeline" / folder).glob("*.py")):
            digest.update(path.name.encode() + path.read_bytes())
    return digest.hexdigest()[:12]


def learn_task(job) -> dict:
    """Ground ``demos`` demos of a task: {"task", "knowledge": [VideoKnowledge dicts], "errors": [...]}."""
    from vlmimic_pipeline.grounding.observation import PerceptionConfig
    from vlmimic_pipeline.grounding.pipeline import ground, video_knowledge_of
    from vlmimic_pipeline.io.mcap_video import DemoVideo
    from vlmimic_pipeline.reasoning.protocol import make_reasoner
    from vlmimic_pipeline.sim.recorder import DemoFailed

    task_id, demos, segmenter, version = job
    reasoner = make_reasoner("geometric")
    knowledge, errors = [], []
    for seed in range(1, MAX_DEMO_SEEDS + 1):
        if len(knowledge) + len(errors) == demos:
            break
        try:
            path = demo(task_id, seed)
        except DemoFailed as error:            # the demonstrator failed: no video, take the next seed
            print(f"  {task_id}: demo seed {seed} failed ({error}); next seed", file=sys.stderr)
            continue
        cached = CACHE / "knowledge" / f"{path.stem}-{segmenter}-{version}.json"
        if cached.exists():
            doc = json.loads(cached.read_text())
        else:
            try:
                grounding = ground(DemoVideo(path), PerceptionConfig(segmenter=segmenter), reasoner)
                doc = {"knowledge": video_knowledge_of(grounding, path.stem).as_dict()}
            except Exception as error:         # noqa: BLE001 - a video that cannot be grounded is a finding
                doc = {"error": f"{type(error).__name__}: {error}"}
            cached.parent.mkdir(parents=True, exist_ok=True)
            cached.write_text(json.dumps(doc))
        if "error" in doc:
            errors.append(f"{path.name}: {doc['error']}")
        else:
            knowledge.append(doc["knowledge"])
    return {"task": task_id, "knowledge": knowledge, "errors": errors}


def plan_scenario(bank, task_id: str, env: str, trials: int, segmenter: str, pool) -> dict:
    """The adapted skill for a scenario (planned on the first trial's scene, as `vlmimic evaluate`)."""
    from vlmimic_pipeline.adaptation.planning import adapt_skill
    from vlmimic_pipeline.evaluation.episodes import evaluation_seeds, observe_scenario
    from vlmimic_pipeline.reasoning.protocol import make_reasoner

    probe = evaluation_seeds(task_id, env, trials)[0]
    _, objects, instruction = observe_scenario(task_id, env, probe, segmenter, object_pool=pool)
    try:
        skill = adapt_skill(bank, instruction, dict(sorted(objects.items())), make_reasoner("geometric"))
    except (ValueError, StopIteration) as error:
        return {"error": f"adaptation: {type(error).__name__}: {error}"}
    return {"skill": skill.as_dict(), "retrieved": skill.retrieved_task}


def run_one(job) -> dict:
    from vlmimic_pipeline.adaptation.planning import AdaptedSkill
    from vlmimic_pipeline.evaluation.episodes import EpisodeConfig, run_episode

    started = time.perf_counter()
    row = {k: job[k] for k in ("task", "env", "pool", "setting", "seed")}
    config = EpisodeConfig(segmenter=job["segmenter"]).model_copy(update=ABLATIONS.get(job["setting"], {}))
    try:
        result = run_episode(job["task"], job["env"], job["seed"], AdaptedSkill.from_dict(job["skill"]), config,
                             object_pool=str(YCB) if job["pool"] == "ycb" else None)
        row.update(success=result.success, failure_reason=result.failure_reason, attempts=result.attempts,
                   diagnoses=result.diagnoses)
    except Exception as error:                 # noqa: BLE001 - a crash is a failed episode with its reason
        row.update(success=False, failure_reason=f"crash: {type(error).__name__}: {error}", attempts=0,
                   diagnoses=[])
    row["wall_s"] = round(time.perf_counter() - started, 2)
    return row


def rate(rows: list[dict]) -> float | None:
    return None if not rows else sum(r["success"] for r in rows) / len(rows)


def fmt(value: float | None) -> str:
    return "  -  " if value is None else f"{value:.2f}"


def summarise(rows: list[dict], tasks: list[str], horizons: dict[str, str]) -> dict:
    def pick(**where):
        return [r for r in rows if all(r[k] == v for k, v in where.items())]

    per_task = {}
    for task_id in tasks:
        cells = {"seen": pick(task=task_id, env="seen", pool="builtin", setting="default"),
                 "unseen": pick(task=task_id, env="unseen", pool="builtin", setting="default"),
                 "unseen_ycb": pick(task=task_id, env="unseen", pool="ycb", setting="default"),
                 **{f"unseen_{name}": pick(task=task_id, env="unseen", pool="builtin", setting=name)
                    for name in ABLATIONS}}
        per_task[task_id] = {"horizon": horizons[task_id], **{k: rate(v) for k, v in cells.items()},
                             "episodes": {k: len(v) for k, v in cells.items()}}
    default = [r for r in rows if r["setting"] == "default"]
    ablated = {(r["task"], r["seed"]) for r in rows if r["setting"] != "default"}
    long_rows = [r for r in default if horizons[r["task"]] == "long" and r["pool"] == "builtin"]
    return {
        "tasks": per_task,
        "seen": rate([r for r in default if r["env"] == "seen"]),
        "unseen": rate([r for r in default if r["env"] == "unseen" and r["pool"] == "builtin"]),
        "long_horizon": rate(long_rows),
        "unseen_ycb_pick_and_place": rate([r for r in default if r["pool"] == "ycb"]),
        **{f"unseen_{name}": rate([r for r in rows if r["setting"] == name]) for name in ABLATIONS},
        # the default's unseen episodes on the same tasks and seeds, the baseline each ablation is compared with
        "unseen_default_on_ablated_episodes": rate([r for r in default if r["env"] == "unseen" and r["pool"] == "builtin"
                                                    and (r["task"], r["seed"]) in ablated]),
        "episodes": len(rows),
        "failed_without_reason": sum(1 for r in rows if not r["success"] and not r["failure_reason"]),
        "failure_reasons": dict(Counter(f"{r['task']}@{r['env']}/{r['pool']}/{r['setting']}: {r['failure_reason']}"
                                        for r in rows if not r["success"]).most_common()),
    }


def table(summary: dict) -> str:
    names = ["seen", "unseen", "unseen_ycb", *(f"unseen_{n}" for n in ABLATIONS)]
    lines = ["| task | horizon | " + " | ".join(names) + " |", "|---|---|" + "---|" * len(names)]
    for task_id, row in summary["tasks"].items():
        counts = row.get("episodes", {})
        lines.append(f"| `{task_id}` | {row['horizon']} | "
                     + " | ".join(fmt(row[n]) + (f" ({counts[n]})" if counts.get(n) else "") for n in names) + " |")
    return "\n".join(lines)


DOC = ROOT / "docs" / "adapter.md"
DOC_PIXELS = ROOT / "docs" / "adapter-pixels.md"
PERCEPTION = {"instances": "Perception is privileged with `instances` (the recorded masks and gripper pose)",
              "pixels": "Perception is `pixels`: objects from colour and depth alone, the evaluation scene seen the "
                        "same way; the demos' hand pose is the recorded one"}


def document(summary: dict) -> str:
    """docs/adapter.md from a summary: what was run, the table, the totals and the failure reasons."""
    overall = ["seen", "unseen", "long_horizon", "unseen_ycb_pick_and_place", *(f"unseen_{n}" for n in ABLATIONS),
               "unseen_default_on_ablated_episodes"]
    run = (f"{summary['demos_per_task']} demos per task, {summary['trials']} trials per task and environment "
           f"({summary['ablation_trials']} per ablation), segmenter `{summary['segmenter']}`, hand pose "
           f"`{summary['hand_pose']}`, reasoner {summary['reasoner']}; {summary['episodes']} episodes"
           + (" (**interrupted**: the trials that finished, interleaved across scenarios)" if summary.get("interrupted")
              else ""))
    reasons = "\n".join(f"- {count} x {reason}" for reason, count in summary["failure_reasons"].items())
    learning = "\n".join(f"- `{task}`: {item['videos']} video(s) grounded"
                         + (f"; not grounded: {item['errors'][0]}" if item["errors"] else "")
                         for task, item in summary["learning"].items())
    return f"""# Skill adapter over the task suite

Generated by `{summary['command']}` (see the script's docstring for what it does). {run}.
{PERCEPTION[summary['segmenter']]}; the `geometric` reasoner is not a VLM. Targets (issue 7): seen >= 0.85, unseen >= 0.75, long-horizon >= 0.6, unseen YCB
pick-and-place >= 0.7.

{table(summary)}

| figure | success |
|---|---|
""" + "\n".join(f"| {name} | {fmt(summary[name])} |" for name in overall) + f"""

`unseen_ycb` is the pick-and-place family ({", ".join(f"`{t}`" for t in PICK_AND_PLACE)}) with movable
objects from the YCB pool; a cell's episode count is in brackets. The ablation columns run the first {summary['ablation_trials']} unseen seeds
with `adapt_iterations` 0 (default 4) or `failure_rounds` 0 (default 2);
`unseen_default_on_ablated_episodes` is the default on those same seeds.
Failed episodes without a recorded reason: {summary['failed_without_reason']}.

## Learning

{learning}

## Failure reasons

{reasons}
"""


def main() -> None:
    from vlmimic_pipeline.evaluation.episodes import evaluation_seeds
    from vlmimic_pipeline.reasoning.protocol import make_reasoner
    from vlmimic_pipeline.sim.tasks import get_task, task_ids
    from vlmimic_pipeline.skills.bank import VideoKnowledge, build_knowledge_bank

    parser = argparse.ArgumentParser()
    parser.add_argument("--tasks", default="all")
    parser.add_argument("--trials", type=int, default=10)
    parser.add_argument("--demos", type=int, default=5)
    parser.add_argument("--segmenter", choices=("instances", "pixels"), default="instances")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--no-ablations", action="store_true")
    parser.add_argument("--ablation-trials", type=int, default=None,
                        help="trials per task of each ablation (default: --trials); their seeds are the first of the default's")
    parser.add_argument("--no-ycb", action="store_true")
    parser.add_argument("--ycb-only", action="store_true", help="run the unseen YCB pick-and-place cells alone")
    parser.add_argument("--ablations-only", action="store_true", help="run the ablation settings alone")
    parser.add_argument("--join", type=Path, default=None,
                        help="episode table (JSON) of an earlier run of the same code to summarise with this one")
    parser.add_argument("--no-merge", action="store_true", help="print only; leave bench/results.json alone")
    parser.add_argument("--bank", choices=("all", "evaluated"), default="all",
                        help="learn the bank from every task (the benchmark) or only the evaluated ones (quick checks)")
    args = parser.parse_args()
    tasks = task_ids() if args.tasks == "all" else args.tasks.split(",")
    horizons = {t: get_task(t).horizon for t in task_ids()}
    version = grounding_version()
    context = mp.get_context("spawn")       # no inherited PyBullet or OMPL state in the workers
    started = time.perf_counter()
    with context.Pool(args.workers) as pool:
        learned = pool.map(learn_task, [(t, args.demos, args.segmenter, version)
                                        for t in (task_ids() if args.bank == "all" else tasks)], chunksize=1)
        learn_s = time.perf_counter() - started
        videos = [VideoKnowledge.from_dict(k) for item in learned for k in item["knowledge"]]
        learning = {item["task"]: {"videos": len(item["knowledge"]), "errors": item["errors"]} for item in learned}
        for task_id, item in learning.items():
            print(f"learned {task_id}: {item['videos']} video(s)"
                  + (f"; {len(item['errors'])} not grounded: {item['errors'][0]}" if item["errors"] else ""),
                  file=sys.stderr)
        bank = build_knowledge_bank(videos, make_reasoner("geometric"))
        scenarios = [] if args.ablations_only or args.ycb_only else [
            (t, env, "builtin", "default") for env in ("seen", "unseen") for t in tasks]
        if not args.no_ycb and not args.ablations_only:
            scenarios += [(t, "unseen", "ycb", "default") for t in tasks if t in PICK_AND_PLACE]
        if not args.no_ablations and not args.ycb_only:
            scenarios += [(t, "unseen", "builtin", name) for name in ABLATIONS for t in tasks]
        plans, jobs, rows = {}, [], []
        for task_id, env, pool_name, setting in scenarios:
            object_pool = str(YCB) if pool_name == "ycb" else None
            key = (task_id, env, pool_name)
            if key not in plans:
                plans[key] = plan_scenario(bank, task_id, env, args.trials, args.segmenter, object_pool)
            trials = args.trials if setting == "default" or args.ablation_trials is None else args.ablation_trials
            seeds = evaluation_seeds(task_id, env, trials)       # a prefix of the default's seeds
            if "error" in plans[key]:
                rows += [{"task": task_id, "env": env, "pool": pool_name, "setting": setting, "seed": s,
                          "success": False, "failure_reason": plans[key]["error"], "attempts": 0, "diagnoses": [],
                          "wall_s": 0.0} for s in seeds]
                continue
            jobs += [{"task": task_id, "env": env, "pool": pool_name, "setting": setting, "seed": s, "trial": i,
                      "segmenter": args.segmenter, "skill": plans[key]["skill"]} for i, s in enumerate(seeds)]
        # trial by trial across scenarios, so a run stopped early (Ctrl-C) still covers every scenario
        jobs.sort(key=lambda job: job["trial"])
        print(f"{len(jobs)} episodes on {args.workers} workers", file=sys.stderr)
        interrupted = False
        try:
            for index, row in enumerate(pool.imap_unordered(run_one, jobs, chunksize=1)):
                rows.append(row)
                print(f"[{index + 1}/{len(jobs)}] {row['task']}@{row['env']}/{row['pool']}/{row['setting']} "
                      f"{row['seed']}: {'success' if row['success'] else 'failure: ' + row['failure_reason']} "
                      f"({row['wall_s']} s)", file=sys.stderr)
        except KeyboardInterrupt:
            interrupted = True          # summarise the episodes that finished
            pool.terminate()
    planned = len(jobs) + sum(1 for r in rows if r.get("wall_s") == 0.0)
    if args.join is not None:
        ran = {(r["task"], r["env"], r["pool"], r["setting"]) for r in rows}
        joined = [r for r in json.loads(args.join.read_text())
                  if r["task"] in tasks and (r["task"], r["env"], r["pool"], r["setting"]) not in ran]
        rows += joined
        planned += len(joined)
    summary = summarise(rows, tasks, horizons)
    summary.update(segmenter=args.segmenter, bank_tasks=args.bank, interrupted=interrupted,
                   episodes_planned=planned, hand_pose="recorded", reasoner="geometric (offline, not a VLM)",
                   trials=args.trials, ablation_trials=args.ablation_trials or args.trials, demos_per_task=args.demos, learning=learning,
                   retrieved={f"{t}@{e}/{p}": plan.get("retrieved", plan.get("error")) for (t, e, p), plan in plans.items()},
                   wall_s=round(time.perf_counter() - started, 1), learn_wall_s=round(learn_s, 1),
                   command="bench/adapter_suite.py " + " ".join(sys.argv[1:]))
    out = CACHE / "adapter_suite" / f"episodes-{args.segmenter}-{args.tasks.replace(',', '+')[:80]}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(rows, indent=1))
    print(table(summary))
    for name in ("seen", "unseen", "long_horizon", "unseen_ycb_pick_and_place", *(f"unseen_{n}" for n in ABLATIONS),
                 "unseen_default_on_ablated_episodes"):
        print(f"{name}: {fmt(summary[name])}")
    print(f"failed episodes without a reason: {summary['failed_without_reason']}")
    print("failure reasons:")
    for reason, count in summary["failure_reasons"].items():
        print(f"  {count} x {reason}")
    print(f"episodes: {out}; wall {summary['wall_s']} s")
    if not args.no_merge and args.bank == "all":
        merge("adapter_suite" if args.segmenter == "instances" else "adapter_suite_pixels", summary)
        (DOC if args.segmenter == "instances" else DOC_PIXELS).write_text(document(summary))


if __name__ == "__main__":
    main()
