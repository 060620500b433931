import json
from pathlib import Path

import dagster as dg
import numpy as np
import pandas as pd
import pyarrow as pa
import pytest

from vlmimic_pipeline.defs.io_managers import BundleIOManager, partition_folder_name
from vlmimic_pipeline.io import artifacts
from vlmimic_pipeline.io.artifacts import (
    ArtifactBundle,
    atomic_copy,
    atomic_write_bytes,
    atomic_write_parquet,
    load_bundle,
    read_parquet,
    save_bundle,
)

POSE_SCHEMA = pa.schema([
    ("frame", pa.int64()),
    ("time_ns", pa.int64()),
    ("xyz", pa.list_(pa.float64(), 3)),
    ("quat_xyzw", pa.list_(pa.float64(), 4)),
])


def pose_table(rows: int = 3) -> pd.DataFrame:
    return pd.DataFrame({
        "frame": np.arange(rows),
        "time_ns": np.arange(rows) * 100_000_000,
        "xyz": [[0.5, 0.01 * i, 0.2] for i in range(rows)],
        "quat_xyzw": [[0.0, 0.0, 0.0, 1.0]] * rows,
    })


def test_atomic_write_bytes_and_copy(tmp_path):
    target = atomic_write_bytes(tmp_path / "sub" / "a.bin", b"first")
    atomic_write_bytes(target, b"second")
    assert target.read_bytes() == b"second"
    copy = atomic_copy(target, tmp_path / "b.bin")
    assert copy.read_bytes() == b"second"
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["a.bin", "b.bin", "sub"]  # no temp files left


def test_parquet_with_schema_round_trip(tmp_path):
    path = atomic_write_parquet(pose_table(), tmp_path / "poses.parquet", POSE_SCHEMA)
    import pyarrow.parquet as pq
    assert pq.read_schema(path).remove_metadata().equals(POSE_SCHEMA)
    table = read_parquet(path)
    assert list(table.columns) == POSE_SCHEMA.names
    np.testing.assert_allclose(np.stack(table["xyz"]), [[0.5, 0.01 * i, 0.2] for i in range(3)])


@pytest.mark.parametrize("change", ["missing_column", "extra_column"])
def test_parquet_schema_mismatch_is_refused(tmp_path, change):
    table = pose_table()
    table = table.drop(columns="quat_xyzw") if change == "missing_column" else table.assign(extra=1)
    with pytest.raises(ValueError, match="schema"):
        atomic_write_parquet(table, tmp_path / "poses.parquet", POSE_SCHEMA)
    assert not any(tmp_path.iterdir())


def test_bundle_round_trip(tmp_path):
    source = tmp_path / "mesh.obj"
    source.write_text("v 0 0 0\n")
    bundle = ArtifactBundle(
        tables={"poses": pose_table(), "scores": pd.DataFrame({"score": [0.1, 0.9]})},
        files={"png/a.png": b"\x89PNG fake", "mesh.obj": source},
        doc={"segments": 2, "perception": "pixels"},
    )
    folder = save_bundle(bundle, tmp_path / "artifacts" / "interactions" / "v1", schemas={"poses": POSE_SCHEMA})
    assert bundle.path == folder and bundle.file_path("png/a.png") == folder / "png" / "a.png"
    loaded = load_bundle(folder)
    assert loaded.doc == {"segments": 2, "perception": "pixels"}
    assert sorted(loaded.tables) == ["poses", "scores"]
    pd.testing.assert_frame_equal(loaded.tables["scores"], pd.DataFrame({"score": [0.1, 0.9]}))
    assert loaded.read_file("png/a.png") == b"\x89PNG fake"
    assert loaded.read_file("mesh.obj") == b"v 0 0 0\n"
    assert loaded.file_path("mesh.obj") == folder / "mesh.obj"
    assert json.loads((folder / "doc.json").read_text())["segments"] == 2
    assert loaded.rows == 5


class Unserialisable:
    pass


@pytest.mark.parametrize("failure", ["bad_table", "bad_doc", "bad_file"])
def test_failed_save_keeps_previous_bundle(tmp_path, failure):
    folder = tmp_path / "asset" / "p1"
    save_bundle(ArtifactBundle(tables={"t": pd.DataFrame({"a": [1, 2]})}, doc={"version": 1}), folder)
    broken = ArtifactBundle(tables={"t": pd.DataFrame({"a": [3]})}, doc={"version": 2})
    if failure == "bad_table":  # the second table fails to serialise after the first is written
        broken.tables["z"] = pd.DataFrame({"obj": [Unserialisable()]})
    elif failure == "bad_doc":
        broken.doc["x"] = Unserialisable()
    else:
        broken.files["missing.bin"] = tmp_path / "does-not-exist.bin"
    with pytest.raises((pa.ArrowException, TypeError, ValueError, FileNotFoundError)):
        save_bundle(broken, folder)
    kept = load_bundle(folder)
    assert kept.doc == {"version": 1}
    assert kept.tables["t"]["a"].tolist() == [1, 2]
    assert sorted(p.name for p in folder.parent.iterdir()) == ["p1"]  # no staging folder left behind


def test_crash_between_renames_leaves_old_bundle_readable(tmp_path, monkeypatch):
    folder = tmp_path / "asset" / "p1"
    save_bundle(ArtifactBundle(doc={"version": 1}), folder)
    real_rename = artifacts.os.rename

    def rename_then_die(src, dst):
        if ".new-" in str(src):
            raise KeyboardInterrupt  # the process dies after moving the old bundle aside
        real_rename(src, dst)

    monkeypatch.setattr(artifacts.os, "rename", rename_then_die)
    monkeypatch.setattr(artifacts, "_swap_in", _swap_without_rollback)
    with pytest.raises(KeyboardInterrupt):
        save_bundle(ArtifactBundle(doc={"version": 2}), folder)
    monkeypatch.undo()
    assert not folder.exists()
    assert load_bundle(folder).doc == {"version": 1}
    save_bundle(ArtifactBundle(doc={"version": 3}), folder)
    assert load_bundle(folder).doc == {"version": 3}
    assert sorted(p.name for p in folder.parent.iterdir()) == ["p1"]  # the aside copy is cleaned up


def _swap_without_rollback(staging: Path, folder: Path, token: str) -> None:
    """The first half of a swap, as a killed process would leave it (no rollback runs)."""
    artifacts.os.rename(folder, folder.parent / f".{folder.name}.old-{token}")
    artifacts.os.rename(staging, folder)


@pytest.mark.parametrize("name", ["../escape.txt", "/abs.txt", "doc.json", "t.parquet"])
def test_bad_file_names_are_refused(tmp_path, name):
    bundle = ArtifactBundle(tables={"t": pd.DataFrame({"a": [1]})}, files={name: b"x"})
    with pytest.raises(ValueError):
        save_bundle(bundle, tmp_path / "b")
    assert not (tmp_path / "b").exists()


# ---- Dagster IO manager

letters = dg.StaticPartitionsDefinition(["a", "b"])


@dg.asset(partitions_def=letters)
def letter_table(context: dg.AssetExecutionContext) -> ArtifactBundle:
    key = context.partition_key
    return ArtifactBundle(tables={"rows": pd.DataFrame({"letter": [key] * (2 if key == "a" else 3)})},
                          doc={"letter": key})


@dg.asset(partitions_def=letters)
def letter_summary(letter_table: ArtifactBundle) -> ArtifactBundle:
    return ArtifactBundle(doc={"count": len(letter_table.tables["rows"]), "letter": letter_table.doc["letter"]})


@dg.asset
def all_letters(letter_table: dict[str, ArtifactBundle]) -> ArtifactBundle:
    counts = {key: len(bundle.tables["rows"]) for key, bundle in letter_table.items()}
    return ArtifactBundle(doc={"counts": counts})


def test_bundle_io_manager_partitioned_and_aggregate(tmp_path):
    resources = {"io_manager": BundleIOManager(root=str(tmp_path))}
    for key in ("a", "b"):
        result = dg.materialize([letter_table, letter_summary], partition_key=key, resources=resources)
        assert result.success
        metadata = result.asset_materializations_for_node("letter_table")[0].metadata
        assert metadata["rows"].value == (2 if key == "a" else 3)
        assert metadata["path"].value == str(tmp_path / "letter_table" / key)
    assert load_bundle(tmp_path / "letter_summary" / "b").doc == {"count": 3, "letter": "b"}
    result = dg.materialize([letter_table.to_source_asset(), all_letters], resources=resources)
    assert result.success
    assert load_bundle(tmp_path / "all_letters" / "__all__").doc == {"counts": {"a": 2, "b": 3}}


def test_bundle_io_manager_multi_partition_folder(tmp_path):
    scenarios = dg.MultiPartitionsDefinition({
        "scenario": dg.StaticPartitionsDefinition(["open_drawer-seen"]),
        "variant": dg.StaticPartitionsDefinition(["default"]),
    })

    @dg.asset(partitions_def=scenarios)
    def episodes() -> ArtifactBundle:
        return ArtifactBundle(tables={"episodes": pd.DataFrame({"success": [True, False]})})

    key = dg.MultiPartitionKey({"scenario": "open_drawer-seen", "variant": "default"})
    assert dg.materialize([episodes], partition_key=key, resources={
        "io_manager": BundleIOManager(root=str(tmp_path))}).success
    folder = tmp_path / "episodes" / partition_folder_name(str(key))
    assert "__" in folder.name and "|" not in folder.name
    assert load_bundle(folder).tables["episodes"]["success"].tolist() == [True, False]


def test_bundle_io_manager_refuses_other_values(tmp_path):
    @dg.asset
    def not_a_bundle() -> dict:
        return {"x": 1}

    result = dg.materialize([not_a_bundle], resources={"io_manager": BundleIOManager(root=str(tmp_path))},
                            raise_on_error=False)
    assert not result.success


def test_aggregate_skips_unmaterialised_partition(tmp_path):
    resources = {"io_manager": BundleIOManager(root=str(tmp_path))}
    assert dg.materialize([letter_table], partition_key="b", resources=resources).success
    assert dg.materialize([letter_table.to_source_asset(), all_letters], resources=resources).success
    assert load_bundle(tmp_path / "all_letters" / "__all__").doc == {"counts": {"b": 3}}
