"""The ingestion sensor under bad files, replayed ticks, concurrent additions and its own failures."""

from __future__ import annotations

import threading
from pathlib import Path

import dagster as dg
import pytest

from tests.reliability import mcap_cases as mc
from tests.reliability.test_bad_inputs import CONTRACT, FLIPS, NOT_MCAP
from vlmimic_pipeline.definitions import incoming_videos_sensor
from vlmimic_pipeline.defs import ingestion
from vlmimic_pipeline.defs.ingestion import IngestionSettings, scan_incoming
from vlmimic_pipeline.io.ingest import quarantine, video_partition_key

BAD = {**{f"contract-{i}": make() for i, (make, _) in enumerate(CONTRACT.values())},
       **{f"flip-{i}": mc.flip(mc.REFERENCE, offset) for i, (offset, _) in enumerate(FLIPS.values())},
       **{f"notmcap-{i}": data for i, (data, _) in enumerate(NOT_MCAP.values())}}


class ListLog:
    def __init__(self):
        self.lines: list[tuple[str, str]] = []

    def __getattr__(self, level):
        return lambda message: self.lines.append((level, message))


@pytest.fixture
def folders(tmp_path):
    incoming, quarantined = tmp_path / "incoming", tmp_path / "quarantine"
    incoming.mkdir()
    return incoming, quarantined


def good(folder: Path, name: str, seed: int) -> Path:
    return mc.write_tiny(folder / name, seed=seed)


def tick(instance, incoming, quarantined, cursor=None):
    settings = IngestionSettings(incoming=str(incoming), quarantine=str(quarantined))
    context = dg.build_sensor_context(instance=instance, resources={"ingestion": settings}, cursor=cursor)
    return incoming_videos_sensor(context)


def apply(instance, result) -> None:
    """What the sensor daemon does with a result: register the partitions it asks for."""
    for request in result.dynamic_partitions_requests:
        instance.add_dynamic_partitions(request.partitions_def_name, list(request.partition_keys))


def test_sensor_quarantines_every_bad_input_and_keeps_the_good_one(folders, record_case):
    incoming, quarantined = folders
    keep = [good(incoming, "good_a.mcap", 1), good(incoming, "good_b.mcap", 2)]
    for name, data in BAD.items():
        (incoming / f"{name}.mcap").write_bytes(data)
    expected = sorted(video_partition_key(p) for p in keep)
    result = tick(dg.DagsterInstance.ephemeral(), incoming, quarantined)
    assert sorted(r.partition_key for r in result.run_requests) == expected
    assert sorted(p.name for p in incoming.iterdir()) == ["good_a.mcap", "good_b.mcap"]
    for name in BAD:
        reason = (quarantined / f"{name}.mcap.reason.txt").read_text()
        assert reason.count("\n") == 1 and reason.startswith(str(incoming / f"{name}.mcap") + ": ")
        assert (quarantined / f"{name}.mcap").read_bytes() == BAD[name]
    record_case("bad input", f"{len(BAD)} bad files and 2 good ones dropped into incoming/ for one sensor tick",
                f"{len(BAD)} moved to quarantine/ each with a one-line reason file naming it; "
                f"2 partitions requested ({', '.join(expected)})")


def test_a_replayed_tick_gives_one_partition_and_the_same_run_keys(folders, record_case):
    incoming, quarantined = folders
    good(incoming, "demo.mcap", 3)
    instance = dg.DagsterInstance.ephemeral()
    first = tick(instance, incoming, quarantined)
    replay = tick(instance, incoming, quarantined)            # the same tick again, before it was applied
    assert [r.run_key for r in first.run_requests] == [r.run_key for r in replay.run_requests]
    apply(instance, first)
    apply(instance, replay)
    assert instance.get_dynamic_partitions("videos") == [video_partition_key(incoming / "demo.mcap")]
    after = tick(instance, incoming, quarantined, cursor=first.cursor)
    assert after.run_requests == [] and after.dynamic_partitions_requests == []
    record_case("concurrency", "the same sensor tick evaluated twice (replayed) before its result was applied",
                f"identical run keys {[r.run_key for r in first.run_requests]}; one partition after applying both; "
                "the next tick requests nothing")


def test_two_concurrent_additions_of_the_same_file_give_one_partition(folders, record_case):
    incoming, quarantined = folders
    data = mc.write_tiny(incoming.parent / "source.mcap", seed=4).read_bytes()
    instance = dg.DagsterInstance.ephemeral()
    results, barrier = [], threading.Barrier(2)

    def add_and_tick(sub: str):
        folder = incoming / sub
        folder.mkdir()
        barrier.wait()
        (folder / "demo.mcap").write_bytes(data)          # the same file, dropped twice at once
        results.append(tick(instance, incoming, quarantined))

    threads = [threading.Thread(target=add_and_tick, args=(sub,)) for sub in ("a", "b")]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    requested = {r.partition_key for result in results for r in result.run_requests}
    for result in results:
        apply(instance, result)
    assert requested == {video_partition_key(incoming / "a" / "demo.mcap")}
    assert instance.get_dynamic_partitions("videos") == sorted(requested)
    assert not quarantined.exists() or not any(quarantined.iterdir())
    record_case("concurrency", "the same file added twice at once (two folders of incoming/) while two sensor "
                               "ticks ran concurrently", f"one partition {sorted(requested)}; nothing quarantined")


def test_a_file_still_being_written_is_left_for_the_next_tick(folders, record_case):
    incoming, quarantined = folders
    data = mc.REFERENCE
    instance = dg.DagsterInstance.ephemeral()
    with open(incoming / "copying.mcap", "wb") as partial:
        partial.write(data[: len(data) // 2])
        partial.flush()
        during = tick(instance, incoming, quarantined)
        assert during.run_requests == []
        assert (incoming / "copying.mcap").exists() and not quarantined.exists()
        partial.write(data[len(data) // 2:])
    after = tick(instance, incoming, quarantined, cursor=during.cursor)
    assert [r.partition_key for r in after.run_requests] == [video_partition_key(incoming / "copying.mcap")]
    record_case("concurrency", "a video half copied into incoming/ (writer still has it open) during a tick",
                "left in place, not quarantined; the tick after the copy finished requested its partition")


def test_an_unexpected_error_on_one_file_does_not_stop_the_sensor(folders, monkeypatch, record_case):
    incoming, quarantined = folders
    good(incoming, "fine.mcap", 5)
    good(incoming, "trips.mcap", 6)
    real = ingestion.DemoVideo

    def flaky(path):
        if Path(path).name == "trips.mcap":
            raise RuntimeError("simulated bug in the validator")
        return real(path)

    monkeypatch.setattr(ingestion, "DemoVideo", flaky)
    log = ListLog()
    settings = IngestionSettings(incoming=str(incoming), quarantine=str(quarantined))
    scan = scan_incoming(dg.DagsterInstance.ephemeral(), settings, log)
    assert scan.keys == [video_partition_key(incoming / "fine.mcap")]
    assert (incoming / "trips.mcap").exists() and len(scan.errors) == 1
    assert any(level == "error" and "simulated bug" in message for level, message in log.lines)
    result = tick(dg.DagsterInstance.ephemeral(), incoming, quarantined)
    assert [r.partition_key for r in result.run_requests] == scan.keys
    record_case("bad input", "the validator itself raises an unexpected error on one file",
                f"that file left in place and logged ({scan.errors[0].split(': ', 1)[1]}); the other file's "
                "partition requested; the sensor returned normally")


def test_an_unwritable_quarantine_does_not_stop_the_sensor(folders, record_case):
    incoming, quarantined = folders
    quarantined.write_text("a file where the quarantine folder should be")
    good(incoming, "fine.mcap", 7)
    (incoming / "broken.mcap").write_bytes(b"not mcap")
    log = ListLog()
    settings = IngestionSettings(incoming=str(incoming), quarantine=str(quarantined))
    scan = scan_incoming(dg.DagsterInstance.ephemeral(), settings, log)
    assert scan.keys == [video_partition_key(incoming / "fine.mcap")]
    assert (incoming / "broken.mcap").exists() and scan.errors
    record_case("bad input", "a bad file while the quarantine folder cannot be created",
                f"bad file left in incoming/ and logged ({scan.errors[0].split(': ', 1)[1]}); the good file's "
                "partition requested")


def test_quarantine_never_overwrites_an_earlier_rejected_file(tmp_path, record_case):
    folder = tmp_path / "quarantine"
    first, second = tmp_path / "one" / "x.mcap", tmp_path / "two" / "x.mcap"
    for path, text in ((first, b"first"), (second, b"second")):
        path.parent.mkdir()
        path.write_bytes(text)
    a = quarantine(first, folder, "first reason")
    b = quarantine(second, folder, "second\nreason")
    assert (a.read_bytes(), b.read_bytes()) == (b"first", b"second") and a != b
    assert (folder / f"{b.name}.reason.txt").read_text() == "second reason\n"
    assert quarantine(first, folder, "gone") is None       # already moved by someone else
    record_case("concurrency", "two rejected files of the same name; a file another loop already moved",
                f"kept as {a.name} and {b.name}, each with its reason; the vanished one is skipped")
