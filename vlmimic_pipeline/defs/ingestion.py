"""Operations: a sensor that ingests videos dropped into `datasets/incoming/`, a daily schedule for the bank."""

from __future__ import annotations

import dagster as dg

from vlmimic_pipeline.defs.partitions import videos
from vlmimic_pipeline.io.ingest import find_videos, quarantine, video_partition_key
from vlmimic_pipeline.io.mcap_video import DemoVideo, VideoFormatError
from vlmimic_pipeline.paths import DATASETS


class IngestionSettings(dg.ConfigurableResource):
    """Where new videos arrive and where rejected ones go (each with a reason file)."""

    incoming: str = str(DATASETS / "incoming")
    quarantine: str = str(DATASETS / "quarantine")


def new_video_partitions(instance: dg.DagsterInstance, settings: IngestionSettings, log) -> list[str]:
    """Partition keys of the valid videos not yet registered; invalid ones are quarantined on the way."""
    keys: list[str] = []
    for path in find_videos([settings.incoming]):
        try:
            DemoVideo(path)
        except VideoFormatError as error:
            target = quarantine(path, settings.quarantine, str(error))
            log.warning(f"quarantined {target}: {error.reason}")
            continue
        key = video_partition_key(path)       # content-addressed: the same file twice is one partition
        if key not in keys and not instance.has_dynamic_partition(videos.name, key):
            keys.append(key)
    return keys


def ingestion_definitions(video_job: dg.UnresolvedAssetJobDefinition, bank_job: dg.UnresolvedAssetJobDefinition):
    """The sensor and schedule, bound to the grounding and bank jobs of the definitions."""

    @dg.sensor(job=video_job, minimum_interval_seconds=30, default_status=dg.DefaultSensorStatus.RUNNING)
    def incoming_videos(context: dg.SensorEvaluationContext, ingestion: IngestionSettings) -> dg.SensorResult:
        """Each new video in `datasets/incoming/` becomes a partition and a grounding + learning run."""
        keys = new_video_partitions(context.instance, ingestion, context.log)
        return dg.SensorResult(
            run_requests=[dg.RunRequest(run_key=key, partition_key=key) for key in keys],
            dynamic_partitions_requests=[videos.build_add_request(keys)] if keys else [])

    daily_bank = dg.ScheduleDefinition(
        name="daily_knowledge_bank", job=bank_job, cron_schedule="0 3 * * *",
        default_status=dg.DefaultScheduleStatus.RUNNING,
        description="Rebuild the knowledge bank from every grounded video; adaptation, evaluation and the "
                    "report follow it (their automation conditions are eager).")
    return incoming_videos, daily_bank
