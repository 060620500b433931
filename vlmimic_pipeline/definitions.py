"""The one Definitions object: assets, checks, resources, jobs and the executor."""

import dagster as dg

from vlmimic_pipeline.defs import (adaptation, bank_indexing, constraint_learning, interaction_extraction,
                                   keyframes, segmentation, sim_evaluation, task_recognition)
from vlmimic_pipeline.defs.common import PerceptionResource
from vlmimic_pipeline.defs.io_managers import BundleIOManager
from vlmimic_pipeline.defs.resources import EvaluationSettings, MlflowTracker, ReasonerResource, VideoLibrary
from vlmimic_pipeline.paths import DATASETS

STAGES = (keyframes, task_recognition, segmentation, interaction_extraction, constraint_learning, bank_indexing,
          adaptation, sim_evaluation)

PER_VIDEO = dg.AssetSelection.groups("keyframes", "task_recognition", "segmentation", "interaction_extraction",
                                     "constraint_learning")

video_grounding_job = dg.define_asset_job("video_grounding", selection=PER_VIDEO,
                                          description="Ground and learn from one video partition.")
knowledge_bank_job = dg.define_asset_job("knowledge_bank", selection=dg.AssetSelection.groups("bank_indexing"))
adaptation_job = dg.define_asset_job("adaptation", selection=dg.AssetSelection.groups("adaptation"))
evaluation_job = dg.define_asset_job("evaluation", selection=dg.AssetSelection.assets("sim_evaluation"))
report_job = dg.define_asset_job("report", selection=dg.AssetSelection.assets("evaluation_report"))


def resources(artifact_root: str | None = None, video_roots: list[str] | None = None,
              reasoner: str = "geometric") -> dict:
    """The embedded defaults (DESIGN §9 swaps these for servers without touching the assets)."""
    library = VideoLibrary(roots=video_roots) if video_roots else VideoLibrary()
    return {"io_manager": BundleIOManager(root=artifact_root or str(DATASETS / "artifacts")),
            "library": library, "reasoner": ReasonerResource(backend=reasoner), "perception": PerceptionResource(),
            "tracker": MlflowTracker(), "evaluation": EvaluationSettings()}


def build_definitions(**resource_overrides) -> dg.Definitions:
    return dg.Definitions(
        assets=dg.load_assets_from_modules(STAGES),
        asset_checks=dg.load_asset_checks_from_modules(STAGES),
        resources=resources(**resource_overrides),
        jobs=[video_grounding_job, knowledge_bank_job, adaptation_job, evaluation_job, report_job],
        executor=dg.multiprocess_executor,
    )


defs = build_definitions()
