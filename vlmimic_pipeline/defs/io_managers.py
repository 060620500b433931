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
        metadata = {"path": dg.MetadataValue.path(str(folder)), "rows": obj.rows}
        if obj.doc.get("entry_file"):
            # the file a person opens first (e.g. the report's HTML), linked from the materialisation
            metadata["entry"] = dg.MetadataValue.path(str(folder / obj.doc["entry_file"]))
        context.add_output_metadata(metadata)

    def load_input(self, context: dg.InputContext) -> ArtifactBundle | dict[str, ArtifactBundle]:
        asset_key = context.asset_key
        if not context.has_asset_partitions:
            return load_bundle(self.bundle_folder(asset_key, None))
        keys = list(context.asset_partition_keys)
        key = _own_partition(context, keys)
        if key is not None:
            return load_bundle(self.bundle_folder(asset_key, key))
        bundles: dict[str, ArtifactBundle] = {}
        for key in keys:
            folder = self.bundle_folder(asset_key, key)
            try:
                bundles[key] = load_bundle(folder)
            except FileNotFoundError:
                # An unmaterialised (e.g. failed) partition must not block the aggregate; say so.
                context.log.warning(f"{asset_key.to_user_string()} partition {key!r} has no bundle at {folder}")
        return bundles


def _own_partition(context: dg.InputContext, keys: list[str]) -> str | None:
    """The one upstream partition a partitioned run reads (its own partition, as for an asset check,
    or one dimension of a multi-partition), else None: an unpartitioned aggregate gets a dict."""
    if not context.has_partition_key:
        return None
    if context.partition_key in keys:
        return context.partition_key
    return keys[0] if len(keys) == 1 else None
