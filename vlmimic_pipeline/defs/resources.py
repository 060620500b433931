"""Resources: the reasoner backend, the video library, MLflow tracking, evaluation settings."""

from __future__ import annotations

from pathlib import Path

import dagster as dg

from vlmimic_pipeline.io.ingest import find_videos, video_partition_key
from vlmimic_pipeline.paths import DAGSTER_HOME, DATASETS


class ReasonerResource(dg.ConfigurableResource):
    """Which reasoning backend answers the stages' queries (DESIGN §5)."""

    backend: str = "geometric"

    def get(self):
        from vlmimic_pipeline.reasoning.protocol import make_reasoner

        return make_reasoner(self.backend)


class VideoLibrary(dg.ConfigurableResource):
    """Folders holding demonstration videos; a partition key names one file in them."""

    roots: list[str] = [str(DATASETS / "demos"), str(DATASETS / "incoming")]

    def path_for(self, partition_key: str) -> Path:
        stem = partition_key.rsplit("-", 1)[0]
        for path in find_videos(self.roots):
            if path.stem == stem and video_partition_key(path) == partition_key:
                return path
        raise FileNotFoundError(f"no video for partition {partition_key!r} under {', '.join(self.roots)}")


class MlflowTracker(dg.ConfigurableResource):
    """One MLflow experiment per evaluation suite; one run per (scenario, variant)."""

    tracking_uri: str = f"sqlite:///{DAGSTER_HOME / 'mlflow.db'}"
    artifact_root: str = str(DATASETS / "mlflow")
    experiment: str = "vlmimic-benchmark"

    def config(self):
        from vlmimic_pipeline.evaluation.tracking import TrackingConfig

        return TrackingConfig(tracking_uri=self.tracking_uri, artifact_root=self.artifact_root)


class EvaluationSettings(dg.ConfigurableResource):
    """Trials per scenario and the seed namespace of evaluation episodes."""

    trials: int = 10
    seed: int = 0
    object_pool: str | None = None
