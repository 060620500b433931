"""Operations: a sensor that ingests videos dropped into `datasets/incoming/`, a daily schedule for the bank.

The sensor is idempotent: partition keys are content-addressed and each run request's run_key is
its partition key, so a replayed tick, two overlapping ticks or the same file dropped twice ask for
one partition and one run. It never stops on a bad file: an invalid video is quarantined with a
reason file, a file still being written is left for the next tick, and an unexpected error on one
file is logged and leaves that file in place while the others go on.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import dagster as dg

from vlmimic_pipeline.defs.partitions import videos
from vlmimic_pipeline.io.convert import find_recordings, ingest_recording
from vlmimic_pipeline.io.ingest import is_being_written, partition_key_for, quarantine
from vlmimic_pipeline.io.mcap_video import DemoVideo, VideoFormatError
from vlmimic_pipeline.paths import DATASETS

FOLDER_SETTLE_S = 2.0      # a recording folder (ROS 2 bag, BundleSDF frames) is complete once this quiet


class IngestionSettings(dg.ConfigurableResource):
    """Where new recordings arrive, where conversions and rejected ones go (each with a reason file).

    Demo MCAPs are ingested as they are; ROS 2 bags and BundleSDF-style folders are converted to the
    demo form under `converted` (a `VideoLibrary` root). settle_seconds: also wait until a file is
    this old, for file systems where the kernel cannot tell that a file is still open for writing
    (leases do not work over NFS).
    """

    incoming: str = str(DATASETS / "incoming")
    quarantine: str = str(DATASETS / "quarantine")
    converted: str = str(DATASETS / "converted")
    settle_seconds: float = 0.0


@dataclass
class IncomingScan:
    keys: list[str] = field(default_factory=list)                # new partitions, in file order
    quarantined: list[str] = field(default_factory=list)         # where rejected files went
    deferred: list[str] = field(default_factory=list)            # still being written
    errors: list[str] = field(default_factory=list)              # left in place, retried next tick
    seen: dict[str, list] = field(default_factory=dict)          # path -> [size, mtime_ns, key]


def scan_incoming(instance: dg.DagsterInstance, settings: IngestionSettings, log,
                  seen: dict[str, list] | None = None) -> IncomingScan:
    """Validate the files in `incoming`; `seen` (from the cursor) skips re-reading unchanged valid files."""
    seen = seen or {}
    scan = IncomingScan()
    for original in find_recordings([settings.incoming]):
        try:
            stat = _signature(original)
            known = seen.get(str(original))
            if known is not None and known[:2] == list(stat):
                key = known[2]
            else:
                if _being_written(original, settings.settle_seconds):
                    scan.deferred.append(str(original))
                    log.info(f"{original}: still being written; left for the next tick")
                    continue
                try:
                    path = ingest_recording(original, settings.converted)
                    video = DemoVideo(path)
                except VideoFormatError as error:
                    target = quarantine(original, settings.quarantine, str(error))
                    if target is not None:
                        scan.quarantined.append(str(target))
                        log.warning(f"quarantined {target}: {error.reason}")
                    continue
                key = partition_key_for(path, video.info.sha256)   # content-addressed: same file, same key
            scan.seen[str(original)] = [*stat, key]
        except Exception as error:  # not the file's fault (permissions, a full disk, a bug): keep going
            scan.errors.append(f"{original}: {type(error).__name__}: {error}")
            log.error(f"{original}: could not ingest ({type(error).__name__}: {error}); left in place, retried next tick")
            continue
        if key not in scan.keys and not instance.has_dynamic_partition(videos.name, key):
            scan.keys.append(key)
    return scan


def _signature(path) -> tuple[int, int]:
    """(size, newest mtime) of a file, or summed over a recording folder's files."""
    path = Path(path)
    if path.is_file():
        stat = path.stat()
        return stat.st_size, stat.st_mtime_ns
    stats = [p.stat() for p in path.rglob("*") if p.is_file()]
    return sum(s.st_size for s in stats), max((s.st_mtime_ns for s in stats), default=path.stat().st_mtime_ns)


def _being_written(path, settle_seconds: float) -> bool:
    path = Path(path)
    if path.is_file():
        return is_being_written(path, settle_seconds)
    quiet = time.time() - _signature(path)[1] / 1e9
    return quiet < max(settle_seconds, FOLDER_SETTLE_S) or any(
        is_being_written(p) for p in path.rglob("*") if p.is_file())


def new_video_partitions(instance: dg.DagsterInstance, settings: IngestionSettings, log) -> list[str]:
    """Partition keys of the valid videos not yet registered; invalid ones are quarantined on the way."""
    return scan_incoming(instance, settings, log).keys


def _cursor_seen(cursor: str | None) -> dict[str, list]:
    try:
        seen = json.loads(cursor) if cursor else {}
    except ValueError:
        return {}                       # an unreadable cursor only costs a re-validation
    return seen if isinstance(seen, dict) else {}


def ingestion_definitions(video_job: dg.UnresolvedAssetJobDefinition, bank_job: dg.UnresolvedAssetJobDefinition):
    """The sensor and schedule, bound to the grounding and bank jobs of the definitions."""

    @dg.sensor(job=video_job, minimum_interval_seconds=30, default_status=dg.DefaultSensorStatus.RUNNING)
    def incoming_videos(context: dg.SensorEvaluationContext, ingestion: IngestionSettings):
        """Each new video in `datasets/incoming/` becomes a partition and a grounding + learning run."""
        try:
            scan = scan_incoming(context.instance, ingestion, context.log, _cursor_seen(context.cursor))
        except Exception as error:  # e.g. the incoming folder is unreadable: skip this tick, not the sensor
            context.log.error(f"ingestion tick failed: {type(error).__name__}: {error}")
            return dg.SkipReason(f"ingestion tick failed: {type(error).__name__}: {error}")
        keys = scan.keys
        return dg.SensorResult(
            run_requests=[dg.RunRequest(run_key=key, partition_key=key) for key in keys],
            dynamic_partitions_requests=[videos.build_add_request(keys)] if keys else [],
            cursor=json.dumps(scan.seen, sort_keys=True))

    daily_bank = dg.ScheduleDefinition(
        name="daily_knowledge_bank", job=bank_job, cron_schedule="0 3 * * *",
        default_status=dg.DefaultScheduleStatus.RUNNING,
        description="Rebuild the knowledge bank from every grounded video; adaptation, evaluation and the "
                    "report follow it (their automation conditions are eager).")
    return incoming_videos, daily_bank
