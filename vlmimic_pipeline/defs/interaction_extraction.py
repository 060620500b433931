"""Stage `interaction_extraction`: object models, pose tracks, grasps and slave-in-master trajectories."""

import dagster as dg

from vlmimic_pipeline.defs.common import InteractionsConfig, PerceptionResource
from vlmimic_pipeline.defs.partitions import videos
from vlmimic_pipeline.grounding.interactions import InteractionConfig, extract_interactions
from vlmimic_pipeline.grounding.observation import observe_video
from vlmimic_pipeline.io.records import interactions_bundle, open_video

RIGID_GRASP_M = 0.01


@dg.asset(partitions_def=videos, group_name="interaction_extraction", kinds={"parquet", "open3d"},
          code_version="interactions-4")
def interactions(raw_video, subtasks, config: InteractionsConfig, perception: PerceptionResource) -> dg.Output:
    """Grasp poses in the object frame and keypointed trajectories of the slave in the master's frame."""
    observation = observe_video(open_video(raw_video), perception.config())
    result = extract_interactions(observation, subtasks.tables["subtasks"], InteractionConfig(**config.model_dump()))
    bundle = interactions_bundle(result)
    table = bundle.tables["interactions"]
    return dg.Output(bundle, metadata={
        "interactions": len(table), "perception": result.perception, "hand": result.hand,
        "mean_track_fitness": float(table["track_fitness"].mean()) if len(table) else 0.0,
        "max_grasp_rigidity_m": float(table["grasp_rigidity_m"].max()) if len(table) else 0.0})


@dg.asset_check(asset=interactions)
def grasps_are_rigid(interactions) -> dg.AssetCheckResult:
    """While held, the hand should stay put in the object's frame; drift means tracking went wrong."""
    table = interactions.tables["interactions"]
    worst = float(table["grasp_rigidity_m"].max()) if len(table) else float("nan")
    return dg.AssetCheckResult(passed=len(table) > 0 and worst <= RIGID_GRASP_M,
                               metadata={"worst_rigidity_m": worst, "limit_m": RIGID_GRASP_M})
