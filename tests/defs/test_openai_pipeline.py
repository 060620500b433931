"""The whole graph with the `openai` backend against a local chat-completions server, then replayed.

The server answers each request with what the geometric reasoner says for the very query the
backend sent (recorded by this test, keyed by prompt text), so the graph's numbers and the answers
agree; the replay-only rerun must finish without a single HTTP request.
"""

from __future__ import annotations

import dagster as dg
import pytest

from tests.reasoning.fake_openai_server import FakeOpenAIServer, prompt_text
from vlmimic_pipeline.defs.io_managers import BundleIOManager
from vlmimic_pipeline.defs.resources import EvaluationSettings, MlflowTracker, ReasonerResource, VideoLibrary
from vlmimic_pipeline.defs.runner import GraphRunner
from vlmimic_pipeline.definitions import build_definitions
from vlmimic_pipeline.io.artifacts import load_bundle
from vlmimic_pipeline.io.ingest import video_partition_key
from vlmimic_pipeline.reasoning.geometric import GeometricReasoner
from vlmimic_pipeline.reasoning.openai_backend import OpenAIReasoner


@pytest.fixture(scope="module")
def runs(tiny_demos, tmp_path_factory):
    root = tmp_path_factory.mktemp("openai_pipeline")
    sent: dict[str, object] = {}
    original = OpenAIReasoner.request_body

    def recording_request_body(self, query):
        sent[prompt_text(original(self, query))] = query
        return original(self, query)

    def answer_like_the_geometric_reasoner(body: dict) -> str:
        return GeometricReasoner().answer(sent[prompt_text(body)]).model_dump_json()

    patch = pytest.MonkeyPatch()
    patch.setattr(OpenAIReasoner, "request_body", recording_request_body)
    keys = [video_partition_key(p) for p in tiny_demos.values()]
    results = {}
    try:
        with FakeOpenAIServer(default=answer_like_the_geometric_reasoner) as server:
            for name, mode in (("recorded", "read_write"), ("replayed", "replay")):
                reasoner = ReasonerResource(backend="openai", model="fake-vlm", base_url=server.base_url,
                                            api_key="test-key", cache_dir=str(root / "cache"), cache_mode=mode)
                store = BundleIOManager(root=str(root / name / "artifacts"))
                defs = build_definitions(
                    io_manager=store, reasoner=reasoner, evaluation=EvaluationSettings(trials=1),
                    library=VideoLibrary(roots=[str(p.parent) for p in tiny_demos.values()]),
                    tracker=MlflowTracker(tracking_uri=f"sqlite:///{root / 'mlflow.db'}",
                                          artifact_root=str(root / "mlflow"), experiment=name))
                before = len(server.requests)
                summary = GraphRunner(defs, dg.DagsterInstance.ephemeral(), print).run_all(
                    keys, scenario_keys=["open_drawer@seen", "put_block_on_plate@seen"])
                results[name] = {"summary": summary, "requests": len(server.requests) - before, "store": store}
    finally:
        patch.undo()
    return results


def test_the_graph_completes_with_the_openai_backend(runs):
    recorded = runs["recorded"]
    assert recorded["summary"].failed == []
    assert len(recorded["summary"].materialised) == 8 * 2 + 1 + 2 * 2 + 1
    assert recorded["requests"] > 0


def test_replay_only_rerun_makes_no_http_request(runs):
    replayed = runs["replayed"]
    assert replayed["summary"].failed == []
    assert len(replayed["summary"].materialised) == len(runs["recorded"]["summary"].materialised)
    assert replayed["requests"] == 0


def test_artifacts_name_the_backend_and_model(runs):
    store = runs["replayed"]["store"]
    folder = next(store.bundle_folder(dg.AssetKey("task_recognition"), None).parent.iterdir())
    task = load_bundle(folder).doc
    assert task["reasoner"] == "openai (fake-vlm)" and task["reasoner_is_vlm"] is True
    report = load_bundle(store.bundle_folder(dg.AssetKey("evaluation_report"), None)).read_file("report.md").decode()
    assert "openai (fake-vlm)" in report
