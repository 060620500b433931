"""Resources: the reasoner backend, the video library, MLflow tracking, evaluation settings."""

from __future__ import annotations

import os
from pathlib import Path

import dagster as dg

from vlmimic_pipeline.io.ingest import find_videos, video_partition_key
from vlmimic_pipeline.paths import DAGSTER_HOME, DATASETS, PROJECT_ROOT


class ReasonerResource(dg.ConfigurableResource):
    """Which reasoning backend answers the stages' queries (DESIGN §5), behind the response cache.

    For `openai`, unset fields fall back to the openai SDK's variables when the backend is built
    (OPENAI_BASE_URL, OPENAI_API_KEY, VLMIMIC_VLM_MODEL); pass the key as `dg.EnvVar("OPENAI_API_KEY")`.
    The cache is off for `geometric` under `auto` (it is cheap, and a code change must show).
    """

    backend: str = "geometric"
    model: str | None = None
    base_url: str | None = None
    api_key: str | None = None
    dialect: str = "openai"
    cache_dir: str = str(DAGSTER_HOME / "reasoner_cache")
    cache_mode: str = "auto"          # auto | read_write | replay | off

    @classmethod
    def from_environment(cls, backend: str) -> "ReasonerResource":
        """For the command line: settings from the variables of docs/reasoners.md, the key as an EnvVar."""
        settings = {"backend": backend, "dialect": os.environ.get("VLMIMIC_VLM_DIALECT", "openai"),
                    "cache_mode": os.environ.get("VLMIMIC_REASONER_CACHE_MODE", "auto")}
        if os.environ.get("VLMIMIC_REASONER_CACHE"):
            settings["cache_dir"] = os.environ["VLMIMIC_REASONER_CACHE"]
        if os.environ.get("OPENAI_API_KEY"):
            settings["api_key"] = dg.EnvVar("OPENAI_API_KEY")
        return cls(**settings)

    def get(self):
        from vlmimic_pipeline.reasoning.protocol import make_reasoner

        config = {}
        if self.backend == "openai":
            config = {"model": self.model, "base_url": self.base_url, "api_key": self.api_key,
                      "dialect": self.dialect}
        mode = self.cache_mode if self.cache_mode != "auto" else ("off" if self.backend == "geometric" else "read_write")
        inner = make_reasoner(self.backend, **config)       # building one makes no request
        if mode == "off":
            return inner
        from vlmimic_pipeline.reasoning.cache import CachingReasoner, ResponseCache

        return CachingReasoner(inner, ResponseCache(Path(self.cache_dir)), mode=mode)


class VideoLibrary(dg.ConfigurableResource):
    """Folders holding demonstration videos; a partition key names one file in them."""

    roots: list[str] = [str(DATASETS / "demos"), str(DATASETS / "incoming"), str(DATASETS / "converted")]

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
    baseline_cache: str = str(DATASETS / "baselines")     # trained baseline policies (a cache, not an artifact)
    bench_results: str = str(PROJECT_ROOT / "bench" / "results.json")   # the report's performance section
