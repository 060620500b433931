"""Dagster IO manager storing every asset's ArtifactBundle as a folder (DESIGN §4.2)."""

from __future__ import annotations

import importlib
from pathlib import Path

import dagster as dg
import pyarrow as pa

from vlmimic_pipeline.io.artifacts import ArtifactBundle, load_bundle, save_bundle

UNPARTITIONED = "__all__"


def partition_folder_name(partition_key: str) -> str:
    """Folder name of a partition: multi-partition keys 'a|b' become 'a__b'."""
    name = str(partition_key).replace("|", "__")
    if not name or name in (".", "..") or "/" in name or "\\" in name or name == UNPARTITIONED:
        raise ValueError(f"partition key {partition_key!r} cannot name a folder")
    return name


def table_schemas(asset_name: str) -> dict[str, pa.Schema]:
    """Parquet schemas registered for an asset in vlmimic_pipeline.io.schemas.SCHEMAS, else {}."""
    try:
        module = importlib.import_module("vlmimic_pipeline.io.schemas")
    except ModuleNotFoundError as error:
        if error.name != "vlmimic_pipeline.io.schemas":
            raise  # the module exists but is broken: say so rather than write unchecked tables
        return {}
    return dict(getattr(module, "SCHEMAS", {}).get(asset_name, {}))


class BundleIOManager(dg.ConfigurableIOManager):
    """Stores ArtifactBundles at <root>/<asset key path>/<partition or __all__>/, atomically."""

    root: str = "datasets/artifacts"

    def _asset_folder(self, asset_key: dg.AssetKey) -> Path:
        return Path(self.root).joinpath(*asset_key.path)

    def bundle_folder(self, asset_key: dg.AssetKey, partition_key: str | None) -> Path:
        name = UNPARTITIONED if partition_key is None else partition_folder_name(partition_key)
        return self._asset_folder(asset_key) / name

    def handle_output(self, context: dg.OutputContext, obj: ArtifactBundle) -> None:
        if not isinstance(obj, ArtifactBundle):
            raise TypeError(
                f"{context.asset_key.to_user_string()}: BundleIOManager stores ArtifactBundle values, "
                f"got {type(obj).__name__}"
            )
        partition_key = None
        if context.has_asset_partitions:
            keys = list(context.asset_partition_keys)
            if len(keys) != 1:
                raise ValueError(
                    f"{context.asset_key.to_user_string()}: one bundle cannot hold {len(keys)} partitions; "
                    "run backfills one partition per run"
                )
            partition_key = keys[0]
        folder = self.bundle_folder(context.asset_key, partition_key)
        save_bundle(obj, folder, schemas=table_schemas(context.asset_key.path[-1]))
        context.add_output_metadata({"path": dg.MetadataValue.path(str(folder)), "rows": obj.rows})

    def load_input(self, context: dg.InputContext) -> ArtifactBundle | dict[str, ArtifactBundle]:
        asset_key = context.asset_key
        if not context.has_asset_partitions:
            return load_bundle(self.bundle_folder(asset_key, None))
        keys = list(context.asset_partition_keys)
        if _same_partition(context, keys):
            return load_bundle(self.bundle_folder(asset_key, keys[0]))
        bundles: dict[str, ArtifactBundle] = {}
        for key in keys:
            folder = self.bundle_folder(asset_key, key)
            try:
                bundles[key] = load_bundle(folder)
            except FileNotFoundError:
                # An unmaterialised (e.g. failed) partition must not block the aggregate; say so.
                context.log.warning(f"{asset_key.to_user_string()} partition {key!r} has no bundle at {folder}")
        return bundles


def _same_partition(context: dg.InputContext, keys: list[str]) -> bool:
    """Whether the consumer is partitioned like the upstream asset and reads just its own partition."""
    if len(keys) != 1:
        return False
    try:
        downstream_def = context.step_context.entity_partitions_def
        upstream_def = context.asset_partitions_def
    except Exception:  # a hand-built InputContext has no step: fall back on the run's partition key
        return context.has_partition_key and context.partition_key == keys[0]
    return downstream_def is not None and downstream_def == upstream_def
