"""The one Definitions object: assets, checks, resources, jobs and the executor."""

import dagster as dg

from vlmimic_pipeline.defs import (adaptation, bank_indexing, constraint_learning, interaction_extraction,
                                   keyframes, segmentation, sim_evaluation, task_recognition)
from vlmimic_pipeline.defs.common import PerceptionResource
from vlmimic_pipeline.defs.ingestion import IngestionSettings, ingestion_definitions
from vlmimic_pipeline.defs.io_managers import BundleIOManager
from vlmimic_pipeline.defs.resources import EvaluationSettings, MlflowTracker, ReasonerResource, VideoLibrary
from vlmimic_pipeline.paths import DATASETS

STAGES = (keyframes, task_recognition, segmentation, interaction_extraction, constraint_learning, bank_indexing,
          adaptation, sim_evaluation)

PER_VIDEO = dg.AssetSelection.groups("keyframes", "task_recognition", "segmentation", "interaction_extraction",
                                     "constraint_learning")

video_grounding_job = dg.define_asset_job("video_grounding_job", selection=PER_VIDEO,
                                          description="Ground and learn from one video partition.")
bank_indexing_job = dg.define_asset_job("bank_indexing_job", selection=dg.AssetSelection.groups("bank_indexing"))
adaptation_job = dg.define_asset_job("adaptation_job", selection=dg.AssetSelection.groups("adaptation"))
sim_evaluation_job = dg.define_asset_job("sim_evaluation_job", selection=dg.AssetSelection.assets("sim_evaluation"))
report_job = dg.define_asset_job("report_job", selection=dg.AssetSelection.assets("evaluation_report"))


incoming_videos_sensor, daily_bank_schedule = ingestion_definitions(video_grounding_job, bank_indexing_job)


def default_resources() -> dict:
    """The embedded defaults (DESIGN §9 swaps these for servers without touching the assets)."""
    return {"io_manager": BundleIOManager(root=str(DATASETS / "artifacts")), "library": VideoLibrary(),
            "reasoner": ReasonerResource(), "perception": PerceptionResource(), "tracker": MlflowTracker(),
            "evaluation": EvaluationSettings(), "ingestion": IngestionSettings()}


def build_definitions(**resources) -> dg.Definitions:
    """The graph with the default resources, any of them replaced by keyword (e.g. ``library=...``)."""
    unknown = set(resources) - set(default_resources())
    if unknown:
        raise ValueError(f"unknown resource key(s): {', '.join(sorted(unknown))}")
    return dg.Definitions(
        assets=dg.load_assets_from_modules(STAGES),
        asset_checks=dg.load_asset_checks_from_modules(STAGES),
        resources={**default_resources(), **resources},
        jobs=[video_grounding_job, bank_indexing_job, adaptation_job, sim_evaluation_job, report_job],
        sensors=[incoming_videos_sensor], schedules=[daily_bank_schedule],
        executor=dg.multiprocess_executor,
    )


defs = build_definitions()
