"""Materialising the whole graph on an instance, recomputing only what is stale.

An asset partition is up to date when its latest materialisation carries the asset's current code
version and no upstream partition it reads was materialised after it (nor did the set of videos
behind an aggregate change). That is the rule Dagster's UI uses for "stale"; here it decides what
`vlmimic run` launches, so a second run over the same videos launches nothing.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import dagster as dg

from vlmimic_pipeline.defs.partitions import DEFAULT_VARIANTS, evaluations, scenarios, variants, videos
from vlmimic_pipeline.paths import DAGSTER_HOME

QUIET = {"loggers": {"console": {"config": {"log_level": "WARNING"}}}}
VIDEO_ASSETS = ("raw_video", "keyframes", "task_recognition", "video_segments", "subtasks", "interactions",
                "grasp_constraints", "manipulation_constraints")


def embedded_instance() -> dg.DagsterInstance:
    """The instance under DAGSTER_HOME (default: the project's dagster_home/, SQLite storage)."""
    DAGSTER_HOME.mkdir(parents=True, exist_ok=True)
    os.environ.setdefault("DAGSTER_HOME", str(DAGSTER_HOME))
    return dg.DagsterInstance.get()


def artifact_folder(asset: str) -> Path:
    """Where the default IO manager keeps an unpartitioned asset's bundle."""
    from vlmimic_pipeline.definitions import default_resources

    return default_resources()["io_manager"].bundle_folder(dg.AssetKey(asset), None)


@dataclass
class RunSummary:
    materialised: list[str] = field(default_factory=list)     # "asset[partition]"
    up_to_date: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)
    dagster_run_ids: list[str] = field(default_factory=list)


@dataclass
class Materialisation:
    storage_id: int
    code_version: str | None
    metadata: dict


def enable_variants(instance: dg.DagsterInstance, names) -> None:
    """Register evaluation variants (by registered name) as partitions of this instance."""
    from vlmimic_pipeline.evaluation.variants import get_variant

    for name in names:
        get_variant(name)           # an unknown name fails here, with the known ones
    instance.add_dynamic_partitions(variants.name, [n for n in names if not instance.has_dynamic_partition(variants.name, n)])


def latest(instance: dg.DagsterInstance, key: dg.AssetKey, partition: str | None) -> Materialisation | None:
    records = instance.fetch_materializations(
        dg.AssetRecordsFilter(asset_key=key, asset_partitions=[partition] if partition is not None else None),
        limit=1).records
    if not records:
        return None
    event = records[0].asset_materialization
    return Materialisation(records[0].storage_id, event.tags.get("dagster/code_version"),
                           {k: v.value for k, v in event.metadata.items()})


class GraphRunner:
    def __init__(self, defs: dg.Definitions, instance: dg.DagsterInstance,
                 progress: Callable[[str], None] = lambda line: None):
        self.defs, self.instance, self.progress = defs, instance, progress
        self.graph = defs.resolve_asset_graph()
        self.assets = list(defs.assets) + list(defs.asset_checks or [])
        self.summary = RunSummary()

    # ---- freshness ---------------------------------------------------------------------------
    def upstream_partitions(self, key: dg.AssetKey, partition: str | None, parent: dg.AssetKey) -> list[str | None]:
        child_def = self.graph.get(key).partitions_def
        parent_def = self.graph.get(parent).partitions_def
        if parent_def is None:
            return [None]
        if child_def == parent_def:
            return [partition]
        if child_def == evaluations and parent_def == scenarios:
            return [partition.keys_by_dimension["scenario"]]
        return list(parent_def.get_partition_keys(dynamic_partitions_store=self.instance))

    def is_fresh(self, key: dg.AssetKey, partition: str | None) -> bool:
        own = latest(self.instance, key, partition)
        node = self.graph.get(key)
        if own is None or own.code_version != node.code_version:
            return False
        for parent in node.parent_keys:
            upstream = self.upstream_partitions(key, partition, parent)
            records = [latest(self.instance, parent, p) for p in upstream]
            if len(upstream) == 1 and records[0] is None:
                return False
            existing = [r for r in records if r is not None]
            # an aggregate is stale when a partition it reads appeared, vanished or changed
            if len(upstream) > 1 and own.metadata.get("upstream_partitions") != len(existing):
                return False
            if any(r.storage_id > own.storage_id for r in existing):
                return False
        return True

    # ---- execution ---------------------------------------------------------------------------
    def materialise(self, keys: list[str], partition: str | dg.MultiPartitionKey | None, label: str) -> bool:
        stale, fresh = [], []
        for name in keys:
            asset_key = dg.AssetKey(name)
            # anything downstream of a stale asset in this batch is stale too
            (fresh if not stale and self.is_fresh(asset_key, partition) else stale).append(name)
        self.summary.up_to_date += [f"{n}[{label}]" for n in fresh]
        if not stale:
            return True
        started = time.perf_counter()
        self.progress(f"{label}: materialising {', '.join(stale)}")
        result = dg.materialize(self.assets, instance=self.instance, resources=self.defs.resources,
                                selection=dg.AssetSelection.assets(*stale), partition_key=partition,
                                raise_on_error=False, tags={"vlmimic/command": "run"}, run_config=QUIET)
        self.summary.dagster_run_ids.append(result.run_id)
        if not result.success:
            failure = next((e for e in result.all_events if e.is_step_failure), None)
            detail = failure.step_failure_data.error.message.strip().splitlines()[-1] if failure and \
                failure.step_failure_data.error else "see the Dagster event log"
            self.summary.failed += [f"{n}[{label}]" for n in stale]
            self.progress(f"{label}: FAILED in {time.perf_counter() - started:.1f} s: {detail}")
            return False
        self.summary.materialised += [f"{n}[{label}]" for n in stale]
        self.progress(f"{label}: done in {time.perf_counter() - started:.1f} s")
        return True

    def run_all(self, video_keys: list[str], variant_names=DEFAULT_VARIANTS, scenario_keys=None) -> RunSummary:
        """Ground and learn every video, rebuild the bank, adapt and evaluate ``scenario_keys`` (all
        scenarios when None) for each variant, then the report."""
        missing = [k for k in video_keys if not self.instance.has_dynamic_partition(videos.name, k)]
        self.instance.add_dynamic_partitions(videos.name, missing)
        enable_variants(self.instance, variant_names)
        for index, key in enumerate(video_keys):
            self.materialise(list(VIDEO_ASSETS), key, f"video {index + 1}/{len(video_keys)} {key}")
        self.materialise(["knowledge_bank"], None, "knowledge bank")
        known = scenarios.get_partition_keys()
        unknown = sorted(set(scenario_keys or ()) - set(known))
        if unknown:
            raise ValueError(f"unknown scenario(s) {', '.join(unknown)}; known: {', '.join(known)}")
        for scenario in (known if scenario_keys is None else scenario_keys):
            if self.materialise(["adapted_skills"], scenario, f"adaptation {scenario}"):
                for variant in variant_names:
                    self.materialise(["sim_evaluation"], dg.MultiPartitionKey({"scenario": scenario, "variant": variant}),
                                     f"evaluation {scenario}/{variant}")
        self.materialise(["evaluation_report"], None, "report")
        return self.summary
