"""The evaluation report as the graph materialises it, and `vlmimic report` copying it out: the four
table families, the grounding errors of the ingested videos, seconds per stage, real PNGs."""

from __future__ import annotations

import html
import re

import dagster as dg
import pytest

from vlmimic_pipeline.definitions import build_definitions
from vlmimic_pipeline.defs.io_managers import BundleIOManager
from vlmimic_pipeline.defs.resources import (
    EvaluationSettings,
    MlflowTracker,
    VideoLibrary,
)
from vlmimic_pipeline.defs.runner import GraphRunner
from vlmimic_pipeline.evaluation.report import STAGES
from vlmimic_pipeline.io.artifacts import load_bundle
from vlmimic_pipeline.io.ingest import video_partition_key

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def store(tiny_demos, tmp_path_factory) -> BundleIOManager:
    root = tmp_path_factory.mktemp("report-graph")
    store = BundleIOManager(root=str(root / "artifacts"))
    defs = build_definitions(
        io_manager=store, library=VideoLibrary(roots=[str(p.parent) for p in tiny_demos.values()]),
        tracker=MlflowTracker(tracking_uri=f"sqlite:///{root / 'mlflow.db'}", artifact_root=str(root / "mlflow"),
                              experiment="report-test"),
        evaluation=EvaluationSettings(trials=1, baseline_cache=str(root / "baselines")))
    summary = GraphRunner(defs, dg.DagsterInstance.ephemeral()).run_all(
        [video_partition_key(p) for p in tiny_demos.values()], ["default", "code_as_policies", "comparison_visual"],
        ["put_block_on_plate@seen", "put_block_on_plate@unseen"])
    assert summary.failed == []
    return store


@pytest.fixture(scope="module")
def copied(store, tmp_path_factory, monkeypatch_module):
    from vlmimic_pipeline import cli
    from vlmimic_pipeline.defs import runner

    monkeypatch_module.setattr(runner, "artifact_folder",
                               lambda asset: store.bundle_folder(dg.AssetKey(asset), None))
    out = tmp_path_factory.mktemp("R")
    cli.main(["report", "--out", str(out)])
    return out


@pytest.fixture(scope="module")
def monkeypatch_module():
    with pytest.MonkeyPatch.context() as patch:
        yield patch


def _section(markdown: str, title: str) -> str:
    return markdown.split(f"## {title}")[1].split("\n## ")[0]


@pytest.mark.parametrize("title", ["Overall success: seen vs unseen, long-horizon",       # seen vs unseen, long
                                   "Success rate — seen environments", "Success rate — unseen environments",
                                   "Ablation — baseline", "Ablation — comparison",            # ablations
                                   "Grounding accuracy against the videos' ground truth", "Seconds per stage"])
def test_vlmimic_report_writes_every_table_family(copied, title):
    assert f"<h2>{html.escape(title)}</h2>" in (copied / "index.html").read_text()


def test_per_task_success_is_against_the_baseline(copied):
    seen = _section((copied / "report.md").read_text(), "Success rate — seen environments")
    assert "| task | default | code_as_policies | comparison_visual |" in seen
    assert "| put_block_on_plate |" in seen


def test_every_image_of_the_page_is_a_real_png_beside_it(copied):
    html = (copied / "index.html").read_text()
    images = re.findall(r'<img src="([^"]+)"', html)
    assert {"success_rate.png", "planning_time.png", "grounding_errors.png", "stage_timings.png"} <= set(images)
    for name in images:
        data = (copied / name).read_bytes()
        assert data[:8] == PNG and len(data) > 5_000


def test_grounding_errors_come_from_both_ingested_videos(copied):
    section = _section((copied / "report.md").read_text(), "Grounding accuracy against the videos' ground truth")
    rows = {line.split("|")[1].strip(): line.split("|")[3].strip() for line in section.splitlines()
            if line.startswith("| ") and "---" not in line}
    # measure -> videos: both tiny demos carry ground truth
    assert rows["segment boundary"] == rows["object translation"] == rows["gripper translation"] == "2"


def test_seconds_per_stage_cover_every_stage_of_the_method(copied):
    section = _section((copied / "report.md").read_text(), "Seconds per stage")
    stages = [line.split("|")[1].strip() for line in section.splitlines() if line.startswith("| ")][2:-1]
    assert stages == list(STAGES)


def test_the_stored_report_holds_its_entry_page_and_the_grounding_plot(store):
    report = load_bundle(store.bundle_folder(dg.AssetKey("evaluation_report"), None))
    assert report.doc["entry_file"] == "index.html" and "grounding_errors.png" in report.files
