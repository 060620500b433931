"""The project's definitions with a Dask-executed copy of the per-video job, importable by Dask workers.

A worker rebuilds the job from this module (`dg.build_reconstructable_job`), so everything it needs
arrives as JSON-serialisable arguments: the artifact root and the folders of the video library.
"""

from __future__ import annotations

import dagster as dg
from dagster_dask import dask_executor

from vlmimic_pipeline.defs.io_managers import BundleIOManager
from vlmimic_pipeline.defs.resources import VideoLibrary
from vlmimic_pipeline.definitions import PER_VIDEO, build_definitions

DASK_JOB = "video_grounding_dask_job"

# the same selection as `video_grounding_job`; only the executor differs (its cluster comes from run config)
dask_job = dg.define_asset_job(DASK_JOB, selection=PER_VIDEO, executor_def=dask_executor,
                               description="Ground and learn from one video partition, steps on a Dask cluster.")


def dask_definitions(artifact_root: str, library_roots: list[str]) -> dg.Definitions:
    """The unchanged definitions (resources pointed at the given folders) plus the Dask job."""
    base = build_definitions(io_manager=BundleIOManager(root=artifact_root), library=VideoLibrary(roots=library_roots))
    return dg.Definitions.merge(base, dg.Definitions(jobs=[dask_job]))


def video_grounding_on_dask(artifact_root: str, library_roots: list[str]) -> dg.JobDefinition:
    return dask_definitions(artifact_root, library_roots).get_job_def(DASK_JOB)


def reconstructable_dask_job(artifact_root: str, library_roots: list[str]):
    """What `dg.execute_job` needs: a pointer the Dask workers resolve by importing this module."""
    return dg.build_reconstructable_job(__name__, video_grounding_on_dask.__name__,
                                        reconstructable_kwargs={"artifact_root": artifact_root,
                                                                "library_roots": library_roots})
