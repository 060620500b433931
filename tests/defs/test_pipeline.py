"""Asset tests: the whole graph materialised on tiny synthetic videos, then again with nothing to do."""

from __future__ import annotations

import dagster as dg
import pytest

from tests.conftest import TINY_FPS

from vlmimic_pipeline.defs.io_managers import BundleIOManager
from vlmimic_pipeline.defs.resources import EvaluationSettings, MlflowTracker, VideoLibrary
from vlmimic_pipeline.defs.runner import GraphRunner
from vlmimic_pipeline.definitions import build_definitions
from vlmimic_pipeline.evaluation.tracking import read_runs
from vlmimic_pipeline.io.artifacts import load_bundle
from vlmimic_pipeline.io.ingest import video_partition_key
from vlmimic_pipeline.io.masks import read_mask_video
from vlmimic_pipeline.io.records import bank_from_bundle
from vlmimic_pipeline.sim.recorder import record


@pytest.fixture(scope="module")
def pipeline(tiny_demos, tmp_path_factory):
    root = tmp_path_factory.mktemp("pipeline")
    store = BundleIOManager(root=str(root / "artifacts"))
    tracker = MlflowTracker(tracking_uri=f"sqlite:///{root / 'mlflow.db'}", artifact_root=str(root / "mlflow"),
                            experiment="test-suite")
    defs = build_definitions(io_manager=store, library=VideoLibrary(roots=[str(p.parent) for p in tiny_demos.values()]),
                             tracker=tracker,
                             evaluation=EvaluationSettings(trials=1, baseline_cache=str(root / "baselines")))
    instance = dg.DagsterInstance.ephemeral()
    keys = [video_partition_key(p) for p in tiny_demos.values()]
    scenarios = ["open_drawer@seen", "put_block_on_plate@seen"]
    first = GraphRunner(defs, instance).run_all(keys, scenario_keys=scenarios)
    second = GraphRunner(defs, instance).run_all(keys, scenario_keys=scenarios)
    added = record("put_block_on_plate", "seen", 99, tiny_demos["put_block_on_plate"].parent / "added.mcap",
                   fps=TINY_FPS).path
    third = GraphRunner(defs, instance).run_all(keys + [video_partition_key(added)], scenario_keys=scenarios)
    return {"defs": defs, "store": store, "tracker": tracker, "instance": instance, "keys": keys, "first": first,
            "second": second, "third": third, "added": added, "demos": tiny_demos}


def bundle(pipeline, asset: str, partition=None):
    return load_bundle(pipeline["store"].bundle_folder(dg.AssetKey(asset), partition))


def test_first_run_materialises_everything_without_failure(pipeline):
    assert pipeline["first"].failed == []
    # 8 per-video assets x 2 videos + bank + 2 x (adaptation + evaluation) + report
    assert len(pipeline["first"].materialised) == 8 * 2 + 1 + 2 * 2 + 1


def test_second_run_recomputes_nothing(pipeline):
    assert pipeline["second"].materialised == []
    assert pipeline["second"].dagster_run_ids == []
    assert len(pipeline["second"].up_to_date) == len(pipeline["first"].materialised)


def test_adding_a_video_recomputes_its_partition_and_the_aggregates_only(pipeline):
    added = video_partition_key(pipeline["added"])
    materialised = pipeline["third"].materialised
    per_video = [m for m in materialised if m.split("[")[1].startswith("video")]
    assert len(per_video) == 8 and all(added in m for m in per_video)
    assert sorted(m.split("[")[0] for m in materialised if m not in per_video) == [
        "adapted_skills", "adapted_skills", "evaluation_report", "knowledge_bank", "sim_evaluation", "sim_evaluation"]
    bank = bundle(pipeline, "knowledge_bank").doc
    assert added in bank["videos"] and len(bank["videos"]) == 3


def test_all_asset_checks_pass(pipeline):
    records = pipeline["instance"].event_log_storage.get_event_records(
        dg.EventRecordsFilter(event_type=dg.DagsterEventType.ASSET_CHECK_EVALUATION))
    results = [r.event_log_entry.dagster_event.event_specific_data for r in records]
    failed = [(r.asset_key.to_user_string(), r.check_name) for r in results if not r.passed]
    assert results and failed == []


@pytest.mark.parametrize("task, instruction, family", [
    ("put_block_on_plate", "put the block on the plate", "lift_carry_place"),
    ("open_drawer", "open the drawer", "prismatic"),
])
def test_grounding_and_learning_per_video(pipeline, task, instruction, family):
    key = video_partition_key(pipeline["demos"][task])
    assert bundle(pipeline, "task_recognition", key).doc["instruction"] == instruction
    video_segments = bundle(pipeline, "video_segments", key)
    assert video_segments.tables["segments"]["kept"].sum() == 1
    masks, labels = read_mask_video(video_segments.file_path("masks.mcap"))
    assert len(masks) == video_segments.doc["frames"] and "gripper" in labels.values()
    assert all(m.max() <= max(labels) for m in masks) and masks[0].any()
    manipulation = bundle(pipeline, "manipulation_constraints", key)
    assert manipulation.tables["manipulation_constraints"]["family"].tolist() == [family]
    assert "def generate_trajectory" in manipulation.read_file("trajectory_0.py").decode()
    assert bundle(pipeline, "grasp_constraints", key).file_path("grasp_0.png").stat().st_size > 1000


def test_knowledge_bank_holds_both_tasks(pipeline):
    bank = bundle(pipeline, "knowledge_bank").doc
    assert sorted(e["task"] for e in bank["high_level"]) == ["open the drawer", "put the block on the plate"]
    assert set(bank["grasp"]) == {"grasp the block", "grasp the drawer"}
    assert {"block", "plate", "cabinet", "drawer"} <= set(bank["object_descriptors"])


def test_bank_retrieves_by_paraphrase_and_by_object_image(pipeline):
    bank = bank_from_bundle(bundle(pipeline, "knowledge_bank"))
    assert bank.index.encoder == "minilm"
    assert bank.retrieve_tasks("slide the drawer out")[0]["task"] == "open the drawer"
    assert bank.retrieve_tasks("set the cube onto the dish")[0]["task"] == "put the block on the plate"
    # a vague description, disambiguated by what the object looks like
    block = bank.object_descriptors["block"]
    assert bank.entry_object(bank.retrieve_low_level("grasp it", block, k=1)[0][0]) == "block"


def test_evaluation_rows_and_mlflow_runs(pipeline):
    episodes = bundle(pipeline, "sim_evaluation", "put_block_on_plate@seen__default").tables["episodes"]
    assert len(episodes) == 1 and episodes["variant"].tolist() == ["default"]
    runs = read_runs(pipeline["tracker"].config(), "test-suite")
    evaluation_runs = runs[runs["run_name"] != "evaluation_report"]
    assert len(evaluation_runs) == 4      # both scenarios, in the first run and after the video was added
    assert set(evaluation_runs["tags.dagster_run_id"]) <= set(
        pipeline["first"].dagster_run_ids + pipeline["third"].dagster_run_ids)


def test_report_is_linked_and_lists_both_tasks(pipeline):
    report = bundle(pipeline, "evaluation_report")
    html = report.read_file("index.html").decode()
    assert "put_block_on_plate" in html and "open_drawer" in html and "<img" in html
    record = pipeline["instance"].fetch_materializations(dg.AssetKey("evaluation_report"), limit=1).records[0]
    assert record.asset_materialization.metadata["entry"].value.endswith("index.html")


def test_variants_and_baselines_evaluate_in_their_own_partitions_and_leave_the_default(pipeline, tmp_path):
    # runs last in this module: it adds a variant's materialisations to the shared instance
    instance, keys = pipeline["instance"], pipeline["keys"] + [video_partition_key(pipeline["added"])]
    default_key = dg.MultiPartitionKey({"scenario": "put_block_on_plate@seen", "variant": "default"})
    before = instance.fetch_materializations(
        dg.AssetRecordsFilter(asset_key=dg.AssetKey("sim_evaluation"), asset_partitions=[default_key]), limit=1).records
    variants = ["default", "videos_1", "code_as_policies"]
    summary = GraphRunner(pipeline["defs"], instance).run_all(keys, variants, ["put_block_on_plate@seen"])
    assert summary.failed == []
    assert summary.materialised == ["sim_evaluation[evaluation put_block_on_plate@seen/videos_1]",
                                    "sim_evaluation[evaluation put_block_on_plate@seen/code_as_policies]",
                                    "evaluation_report[report]"]
    after = instance.fetch_materializations(
        dg.AssetRecordsFilter(asset_key=dg.AssetKey("sim_evaluation"), asset_partitions=[default_key]), limit=1).records
    assert after[0].storage_id == before[0].storage_id            # the default's artifact was not touched
    episodes = bundle(pipeline, "sim_evaluation", "put_block_on_plate@seen__videos_1").tables["episodes"]
    assert episodes["variant"].tolist() == ["videos_1"]
    runs = read_runs(pipeline["tracker"].config(), "test-suite")
    assert "1" in set(runs.loc[runs["run_name"] == "put_block_on_plate@seen/videos_1", "params.videos_per_task"])
    baseline = bundle(pipeline, "sim_evaluation", "put_block_on_plate@seen__code_as_policies").tables["episodes"]
    assert baseline["variant"].tolist() == ["code_as_policies"] and baseline["reasoner"].tolist() == ["none"]
    report = bundle(pipeline, "evaluation_report").read_file("report.md").decode()
    assert "Ablation — videos" in report and "Ablation — baseline" in report
