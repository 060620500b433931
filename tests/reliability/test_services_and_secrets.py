"""Services bind 127.0.0.1; an API key given through the reasoner resource never shows in logs or metadata."""

from __future__ import annotations

import logging
import subprocess

import dagster as dg
import pytest

from tests.reasoning.fake_openai_server import FakeOpenAIServer, json_answer, status
from tests.reliability.test_untrusted_model import answer, task
from vlmimic_pipeline import cli
from vlmimic_pipeline.defs.resources import ReasonerResource

SECRET = "sk-test-7f3a9c1e5b2d4680aa11bb22cc33dd44"


class FakePopen:
    launched: list[list[str]] = []

    def __init__(self, args, **kwargs):
        FakePopen.launched.append(list(args))
        self.pid = -1

    def poll(self):
        return 0

    def wait(self, timeout=None):
        return 0


def test_ui_binds_both_servers_to_localhost(monkeypatch, record_case):
    FakePopen.launched = []
    monkeypatch.setattr(subprocess, "Popen", FakePopen)
    cli.main(["ui"])
    mlflow, dagster = FakePopen.launched
    assert mlflow[mlflow.index("--host") + 1] == "127.0.0.1" and "0.0.0.0" not in mlflow
    assert dagster[dagster.index("-h") + 1] == "127.0.0.1" and "0.0.0.0" not in dagster
    record_case("services and secrets", "`vlmimic ui`: the command lines it launches",
                f"mlflow ui --host {mlflow[mlflow.index('--host') + 1]} --port {mlflow[mlflow.index('--port') + 1]}; "
                f"dagster dev -h {dagster[dagster.index('-h') + 1]} -p {dagster[dagster.index('-p') + 1]}")


def _reasoning_asset(name: str, query_index: int):
    @dg.asset(name=name)
    def ask(context, reasoner: ReasonerResource) -> dg.MaterializeResult:
        backend = reasoner.get()
        context.log.info(f"asking {backend!r}")
        result = backend.answer(task(query_index))
        return dg.MaterializeResult(metadata={"reasoner": repr(backend), "instruction": result.instruction})
    return ask


@pytest.mark.parametrize("how", ["EnvVar", "plain string"])
def test_an_api_key_never_appears_in_logs_events_or_errors(tmp_path, monkeypatch, caplog, how, record_case):
    monkeypatch.setenv("OPENAI_API_KEY", SECRET)
    key = dg.EnvVar("OPENAI_API_KEY") if how == "EnvVar" else SECRET
    rejected = status(401, {"error": {"message": "Incorrect API key provided: sk-tes***dd44"}})
    instance = dg.DagsterInstance.ephemeral()
    with FakeOpenAIServer(json_answer(answer(0)), rejected, default=rejected) as server:
        resource = ReasonerResource(backend="openai", model="fake-vlm", base_url=server.base_url, api_key=key,
                                    cache_dir=str(tmp_path / "cache"), cache_mode="read_write")
        with caplog.at_level(logging.DEBUG):
            good = dg.materialize([_reasoning_asset("ok", 0)], resources={"reasoner": resource}, instance=instance)
            bad = dg.materialize([_reasoning_asset("rejected", 1)], resources={"reasoner": resource},
                                 instance=instance, raise_on_error=False)
        sent = [r.headers.get("Authorization") for r in server.requests]
    assert good.success and not bad.success
    assert sent and all(header == f"Bearer {SECRET}" for header in sent)      # the key did reach the server
    events = [entry for run in (good.run_id, bad.run_id) for entry in instance.all_logs(run)]
    texts = {"event log": "\n".join(str(e) for e in events), "python logs": caplog.text,
             "cache files": "\n".join(p.read_text() for p in (tmp_path / "cache").rglob("*.json")),
             "run config": str(instance.get_run_by_id(bad.run_id).run_config)}
    leaked = [where for where, text in texts.items() if SECRET in text]
    assert leaked == []
    failure = next(e for e in events if e.dagster_event and e.dagster_event.is_step_failure)
    record_case("services and secrets", f"API key given to the reasoner resource as {how}; one answered and one "
                                        "rejected (HTTP 401) query in Dagster runs",
                f"key sent only in the Authorization header; absent from the event log ({len(events)} events), "
                f"Python logs, cache entries and run config; failure reads: "
                f"{failure.dagster_event.step_failure_data.error.message.strip()[:140]}")


def test_a_server_echoing_the_key_in_its_error_does_not_leak_it(record_case):
    from vlmimic_pipeline.reasoning.errors import ReasonerError
    from vlmimic_pipeline.reasoning.openai_backend import OpenAIReasoner

    echo = status(401, {"error": {"message": f"Incorrect API key provided: {SECRET}"}})
    with FakeOpenAIServer(default=echo) as server:
        backend = OpenAIReasoner(model="fake-vlm", base_url=server.base_url, api_key=SECRET, max_retries=0)
        with pytest.raises(ReasonerError) as caught:
            backend.answer(task(0))
    leaked = SECRET in str(caught.value)
    record_case("services and secrets", "KNOWN GAP: a server whose 401 body echoes the full key",
                "the key appears in the ReasonerError message (and so in the Dagster event log)" if leaked
                else "redacted")
    assert not leaked
