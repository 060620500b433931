"""Stage `sim_evaluation`: randomised episodes per (scenario, variant), MLflow runs, the report."""

import tempfile
import warnings
from pathlib import Path

import dagster as dg
import pandas as pd

from vlmimic_pipeline.adaptation.planning import AdaptedSkill
from vlmimic_pipeline.defs.common import PerceptionResource
from vlmimic_pipeline.defs.io_managers import BundleIOManager
from vlmimic_pipeline.defs.partitions import evaluations, parse_scenario
from vlmimic_pipeline.defs.resources import EvaluationSettings, MlflowTracker, ReasonerResource
from vlmimic_pipeline.evaluation.episodes import EpisodeConfig, run_trials, variant_skill
from vlmimic_pipeline.evaluation.baselines import run_baseline_trials
from vlmimic_pipeline.evaluation.benchmarks import load_bench_results
from vlmimic_pipeline.evaluation.grounding_errors import MEASURES, grounding_error_samples
from vlmimic_pipeline.evaluation.report import build_report
from vlmimic_pipeline.evaluation.tracking import log_evaluation, log_report
from vlmimic_pipeline.evaluation.variants import get_variant, report_labels
from vlmimic_pipeline.execution.skill_executor import ExecutionConfig
from vlmimic_pipeline.io.artifacts import ArtifactBundle, load_bundle
from vlmimic_pipeline.io.records import VIDEO_FILE, bank_from_bundle

SIM_EVALUATION_VERSION = "sim-evaluation-10"
# 10: a carry stopped within 1 cm of its end is done, a step object found again where it stood, a block
# seen as part of the drawer it lies in moves with it; 9: flat pieces (a blade) seen with what they stick
# out of, a pair seen as one cut in two; 8: long-horizon checks as instructed, a carry ending in place
# is done; 7: the toilet and the box stand within reach; 6: step frames turned as demonstrated, slips
# detected

with warnings.catch_warnings():
    warnings.simplefilter("ignore", dg.BetaWarning)     # the mapping is what this graph needs; noted once here
    ONE_SCENARIO = dg.MultiToSingleDimensionPartitionMapping(partition_dimension_name="scenario")


@dg.asset(partitions_def=evaluations, group_name="sim_evaluation", kinds={"pybullet", "ompl", "mlflow"},
          automation_condition=dg.AutomationCondition.eager(),
          code_version=SIM_EVALUATION_VERSION,
          ins={"adapted_skills": dg.AssetIn(partition_mapping=ONE_SCENARIO)})
def sim_evaluation(context: dg.AssetExecutionContext, adapted_skills, knowledge_bank, evaluation: EvaluationSettings,
                   perception: PerceptionResource, reasoner: ReasonerResource, tracker: MlflowTracker) -> dg.Output:
    """N randomised trials of the adapted skill by a Panda in PyBullet; one row per episode."""
    keys = context.partition_key.keys_by_dimension
    task_id, env = parse_scenario(keys["scenario"])
    variant = get_variant(keys["variant"])
    mode = "privileged" if perception.segmenter == "instances" else "pixels"
    config = EpisodeConfig(segmenter=perception.segmenter,
                           execution=ExecutionConfig(grasp_samples=variant.grasp_samples)).with_variant(variant)
    skill = AdaptedSkill.from_dict(adapted_skills.doc)
    if variant.baseline is not None:
        episodes = run_baseline_trials(variant.baseline, task_id, env, trials=evaluation.trials, seed=evaluation.seed,
                                       bank=bank_from_bundle(knowledge_bank), object_pool=evaluation.object_pool,
                                       work_dir=Path(evaluation.baseline_cache), progress=context.log.info,
                                       segmenter=perception.segmenter)
    else:
        if variant.relearns:     # learned again from the same grounded videos; the default's artifacts stay
            skill, bank_videos = variant_skill(knowledge_bank, variant, skill.instruction,
                                               adapted_skills.doc["scene_objects"], reasoner.get())
            context.log.info(f"{variant.name}: bank relearned from {bank_videos} videos")
        episodes = run_trials(task_id, env, skill, config, trials=evaluation.trials,
                              seed=evaluation.seed, variant=variant.name, perception=mode,
                              object_pool=evaluation.object_pool, progress=context.log.info,
                              reasoner=reasoner.get())
    run_id = log_evaluation(
        tracker.config(), experiment=tracker.experiment, run_name=f"{keys['scenario']}/{variant.name}",
        episodes=episodes, params={"task": task_id, "env": env, "variant": variant.name, "trials": evaluation.trials,
                                   "reasoner": variant.reasoner, "perception": str(episodes["perception"].iloc[0])
                                   if len(episodes) else mode, "seed": evaluation.seed, "baseline": variant.baseline,
                                   "family": variant.family, "videos_per_task": variant.videos_per_task,
                                   "grasp_grouping": variant.learning().grasp_grouping,
                                   "representation": variant.learning().representation,
                                   "comparison": config.comparison},
        tags={"dagster_run_id": context.run.run_id, "partition": str(context.partition_key),
              "code_version": SIM_EVALUATION_VERSION})
    rate = float(episodes["success"].mean()) if len(episodes) else 0.0
    return dg.Output(ArtifactBundle(tables={"episodes": episodes}, doc={"mlflow_run_id": run_id}),
                     metadata={"success_rate": rate, "trials": len(episodes), "mlflow_run_id": run_id,
                               "mean_planning_time_s": float(episodes["planning_time_s"].mean())})


@dg.asset_check(asset=sim_evaluation)
def every_trial_recorded(sim_evaluation, evaluation: EvaluationSettings) -> dg.AssetCheckResult:
    episodes = sim_evaluation.tables["episodes"]
    unexplained = int(((~episodes["success"]) & (episodes["failure_reason"] == "")).sum())
    return dg.AssetCheckResult(passed=len(episodes) == evaluation.trials and unexplained == 0,
                               metadata={"episodes": len(episodes), "expected": evaluation.trials,
                                         "failures_without_reason": unexplained})


def stage_timings(context: dg.AssetExecutionContext) -> pd.DataFrame:
    """Step seconds of the latest materialisation of every asset partition but this report's,
    with the asset's group as its stage: what the report's per-stage section plots."""
    # the stage modules, imported here because definitions imports this module; a run's own job may
    # hold only the assets it materialises
    from vlmimic_pipeline.definitions import STAGES

    stages = {key: asset.group_names_by_key[key] for asset in dg.load_assets_from_modules(STAGES)
              for key in asset.keys}
    instance = context.instance
    latest: dict[tuple, object] = {}
    for key in stages:
        if key == context.asset_key:
            continue
        cursor = None
        while True:       # newest first: the first record of a partition is its latest materialisation
            page = instance.fetch_materializations(key, limit=1000, cursor=cursor)
            for record in page.records:
                latest.setdefault((key, record.partition_key), record)
            if not page.has_more:
                break
            cursor = page.cursor
    steps: dict[str, dict] = {}
    for record in latest.values():
        if record.run_id not in steps:
            steps[record.run_id] = {s.step_key: s for s in instance.get_run_step_stats(record.run_id)}
    rows = []
    for (key, partition), record in latest.items():
        step = steps[record.run_id].get(record.event_log_entry.step_key)
        if step is not None and step.start_time is not None and step.end_time is not None:
            rows.append({"stage": stages[key], "asset": key.to_user_string(),
                         "partition": partition or "", "seconds": step.end_time - step.start_time})
    return pd.DataFrame(rows, columns=["stage", "asset", "partition", "seconds"])


def grounded_videos(store: BundleIOManager, keys: list[str]) -> dict[str, tuple]:
    """key -> (video, subtasks, pose tracks, hand track) from the stored bundles of each video; a video
    whose bundles are missing (e.g. a failed partition) is left out."""
    out = {}
    for key in keys:
        try:
            video, subtasks, interactions = (load_bundle(store.bundle_folder(dg.AssetKey(asset), key))
                                             for asset in ("raw_video", "subtasks", "interactions"))
        except FileNotFoundError:
            continue
        out[key] = (video.file_path(VIDEO_FILE), subtasks.tables["subtasks"], interactions.tables["pose_tracks"],
                    interactions.tables["hand_track"])
    return out


@dg.asset(group_name="sim_evaluation", kinds={"html", "mlflow"}, code_version="evaluation-report-3",
          automation_condition=dg.AutomationCondition.eager(),
          ins={"sim_evaluation": dg.AssetIn(partition_mapping=dg.AllPartitionMapping())})
def evaluation_report(context: dg.AssetExecutionContext, sim_evaluation, knowledge_bank, tracker: MlflowTracker,
                      evaluation: EvaluationSettings, io_manager: dg.ResourceParam[BundleIOManager]) -> dg.Output:
    """HTML and Markdown report with the per-task success tables and plots, the grounding errors of the
    ingested videos and the seconds per stage, logged to MLflow."""
    if not sim_evaluation:
        raise dg.Failure(description="no sim_evaluation partition has been materialised yet")
    episodes = pd.concat([b.tables["episodes"] for b in sim_evaluation.values()], ignore_index=True)
    run_ids = sorted(b.doc["mlflow_run_id"] for b in sim_evaluation.values())
    reasoners = sorted(set(episodes["reasoner"]))
    # the grounded artifacts of the videos the bank learned from, read from the store rather than as
    # inputs: they are upstream of the bank already, and reading them saves grounding them again
    samples, without_truth = grounding_error_samples(grounded_videos(io_manager, knowledge_bank.doc["videos"]))
    with tempfile.TemporaryDirectory() as scratch:
        paths = build_report(episodes, Path(scratch), context={
            "reasoner": ", ".join(reasoners), "perception": ", ".join(sorted(set(episodes["perception"]))),
            "dagster_run_id": context.run.run_id, "mlflow_run_ids": run_ids}, **report_labels(),
            grounding_samples=samples, videos_without_truth=without_truth, grounding_measures=MEASURES,
            stage_timings=stage_timings(context), bench_results=load_bench_results(Path(evaluation.bench_results)))
        files = {p.name: p.read_bytes() for p in [paths["html"], paths["markdown"], *paths["plots"]]}
        report_run = log_report(tracker.config(), experiment=tracker.experiment, run_name="evaluation_report",
                                files={name: Path(scratch) / name for name in files},
                                tags={"dagster_run_id": context.run.run_id})
    overall = float(episodes["success"].mean()) if len(episodes) else 0.0
    doc = {"mlflow_run_id": report_run, "evaluation_runs": run_ids, "entry_file": paths["html"].name}
    return dg.Output(ArtifactBundle(files=files, doc=doc),
                     metadata={"overall_success_rate": overall, "episodes": len(episodes),
                               "upstream_partitions": len(sim_evaluation),
                               "videos_with_ground_truth": int(samples["video"].nunique()),
                               "mlflow_run_id": report_run})
