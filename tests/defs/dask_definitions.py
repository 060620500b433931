"""The project's definitions with a Dask-executed copy of the per-video job, importable by Dask workers.

A worker rebuilds the job from this module (`dg.build_reconstructable_job`), so everything it needs
arrives as JSON-serialisable arguments: the artifact root and the folders of the video library.

The Dask executor itself is `vlmimic_pipeline.defs.executors.run_safe_dask_executor`.
"""

from __future__ import annotations

import dagster as dg

from vlmimic_pipeline.defs.executors import run_safe_dask_executor
from vlmimic_pipeline.defs.io_managers import BundleIOManager
from vlmimic_pipeline.defs.resources import VideoLibrary
from vlmimic_pipeline.definitions import PER_VIDEO, build_definitions

DASK_JOB = "video_grounding_dask_job"


# the same selection as `video_grounding_job`; only the executor differs (its cluster comes from run config)
dask_job = dg.define_asset_job(DASK_JOB, selection=PER_VIDEO, executor_def=run_safe_dask_executor,
                               description="Ground and learn from one video partition, steps on a Dask cluster.")


def dask_definitions(artifact_root: str, library_roots: list[str]) -> dg.Definitions:
    """The unchanged definitions (resources pointed at the given folders) plus the Dask job."""
    base = build_definitions(io_manager=BundleIOManager(root=artifact_root), library=VideoLibrary(roots=library_roots))
    return dg.Definitions.merge(base, dg.Definitions(jobs=[dask_job]))


def video_grounding_on_dask(artifact_root: str, library_roots: list[str]) -> dg.JobDefinition:
    return dask_definitions(artifact_root, library_roots).resolve_job_def(DASK_JOB)


def reconstructable_dask_job(artifact_root: str, library_roots: list[str]):
    """What `dg.execute_job` needs: a pointer the Dask workers resolve by importing this module."""
    return dg.build_reconstructable_job(__name__, video_grounding_on_dask.__name__,
                                        reconstructable_kwargs={"artifact_root": artifact_root,
                                                                "library_roots": library_roots})


def run_partition_on_dask(instance_ref, artifact_root: str, library_roots: list[str], scheduler_address: str,
                          partition: str, run_config: dict | None = None) -> tuple[str, bool]:
    """One run of the Dask job for one partition, orchestrated from the calling process; (run id, success)."""
    config = {"execution": {"config": {"cluster": {"existing": {"address": scheduler_address}}}}, **(run_config or {})}
    with dg.DagsterInstance.from_ref(instance_ref) as instance:
        result = dg.execute_job(reconstructable_dask_job(artifact_root, library_roots), instance, run_config=config,
                                tags={"dagster/partition": partition})
        return result.run_id, result.success
