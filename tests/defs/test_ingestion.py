"""The ingestion sensor: new videos in `incoming/` become partitions and runs; bad ones are quarantined."""

from __future__ import annotations

import shutil

import dagster as dg
import pytest

from vlmimic_pipeline.defs.ingestion import IngestionSettings
from vlmimic_pipeline.defs.io_managers import BundleIOManager
from vlmimic_pipeline.defs.resources import VideoLibrary
from vlmimic_pipeline.definitions import PER_VIDEO, build_definitions, incoming_videos_sensor
from vlmimic_pipeline.io.ingest import video_partition_key


@pytest.fixture
def dropped(tiny_demos, tmp_path):
    incoming, quarantine = tmp_path / "incoming", tmp_path / "quarantine"
    incoming.mkdir()
    for path in tiny_demos.values():
        shutil.copy(path, incoming / path.name)
    (incoming / "broken.mcap").write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 40)     # magic, then nothing valid
    return incoming, quarantine, tiny_demos


def tick(instance, incoming, quarantine):
    settings = IngestionSettings(incoming=str(incoming), quarantine=str(quarantine))
    return incoming_videos_sensor(dg.build_sensor_context(instance=instance, resources={"ingestion": settings}))


def test_two_new_videos_become_two_partitions_and_two_successful_runs(dropped, tmp_path):
    incoming, quarantine, demos = dropped
    instance = dg.DagsterInstance.ephemeral()
    result = tick(instance, incoming, quarantine)
    expected = sorted(video_partition_key(p) for p in demos.values())
    assert sorted(r.partition_key for r in result.run_requests) == expected
    assert sorted(result.dynamic_partitions_requests[0].partition_keys) == expected
    # the corrupt file is moved aside with a reason a person can read; the good ones stay
    assert not (incoming / "broken.mcap").exists()
    reason = (quarantine / "broken.mcap.reason.txt").read_text()
    assert "broken.mcap" in reason and len(reason.splitlines()) == 1
    instance.add_dynamic_partitions("videos", expected)
    defs = build_definitions(io_manager=BundleIOManager(root=str(tmp_path / "artifacts")),
                             library=VideoLibrary(roots=[str(incoming)]))
    assets = list(defs.assets) + list(defs.asset_checks)
    for request in result.run_requests:
        run = dg.materialize(assets, selection=PER_VIDEO, partition_key=request.partition_key, instance=instance,
                             resources=defs.resources)
        assert run.success


def test_a_second_tick_over_the_same_files_requests_nothing(dropped):
    incoming, quarantine, _ = dropped
    instance = dg.DagsterInstance.ephemeral()
    first = tick(instance, incoming, quarantine)
    instance.add_dynamic_partitions("videos", first.dynamic_partitions_requests[0].partition_keys)
    second = tick(instance, incoming, quarantine)
    assert second.run_requests == [] and second.dynamic_partitions_requests == []


def test_definitions_schedule_the_bank_daily():
    defs = build_definitions()
    schedule = defs.resolve_schedule_def("daily_knowledge_bank")
    assert schedule.cron_schedule == "0 3 * * *" and schedule.job_name == "bank_indexing_job"
