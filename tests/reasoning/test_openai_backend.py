"""The `openai` backend against a real local HTTP server scripted to misbehave (no real VLM here)."""

from __future__ import annotations

import base64
import json
import threading
import time
from email.utils import formatdate
from typing import ClassVar

import pytest
from pydantic import BaseModel

from tests.reasoning.fake_openai_server import (
    FakeOpenAIServer, content, extra_fields, json_answer, prompt_text, reset, stall, status, truncated)
from vlmimic_pipeline.reasoning import queries as q
from vlmimic_pipeline.reasoning.errors import InvalidAnswer, ReasonerError, ReasonerTimeout
from vlmimic_pipeline.reasoning.openai_backend import (
    OpenAIReasoner, extract_json_text, image_mime, parse_retry_after)
from vlmimic_pipeline.reasoning.protocol import Reasoner, make_reasoner

PNG = b"\x89PNG\r\n\x1a\n" + b"\x00" * 16
JPEG = b"\xff\xd8\xff\xe0" + b"\x00" * 16
NUMBERS = {"objects": [{"label": "block", "moved_m": 0.2}, {"label": "plate", "moved_m": 0.0}]}
ANSWER = {"instruction": "put the block on the plate",
          "objects": [{"name": "block", "relations": []}, {"name": "plate", "relations": []}]}
FAST = {"request_timeout_s": 0.5, "deadline_s": 3.0, "backoff_s": 0.01, "max_backoff_s": 0.05}


def task_query(images=(PNG,)) -> q.TaskRecognition:
    return q.TaskRecognition(numbers=NUMBERS, images=list(images))


def backend(server: FakeOpenAIServer, **config) -> OpenAIReasoner:
    return OpenAIReasoner(model="fake-vlm", base_url=server.base_url, api_key="sk-test", **{**FAST, **config})


class Pair(BaseModel):
    low: int
    high: int


class OrderedPair(q.Query):
    """A tiny query whose check rejects schema-valid nonsense (low above high)."""

    template: ClassVar[str] = "task_recognition.v1"
    Answer: ClassVar[type[BaseModel]] = Pair

    def check(self, answer: Pair) -> None:
        if answer.low > answer.high:
            raise ValueError(f"low {answer.low} above high {answer.high}")


# ---- the happy path and the request shape -------------------------------------------------------
def test_a_valid_answer_comes_back_as_the_validated_model():
    with FakeOpenAIServer(json_answer(ANSWER)) as server:
        reasoner = backend(server)
        answer = reasoner.answer(task_query())
    assert isinstance(answer, q.TaskRecognitionAnswer)
    assert answer.model_dump() == ANSWER
    assert reasoner.requests_made == 1
    assert json.loads(reasoner.last_raw) == ANSWER
    assert isinstance(reasoner, Reasoner) and reasoner.is_vlm is True and reasoner.name == "openai"


def test_the_request_carries_prompt_images_as_data_urls_schema_and_bearer_key():
    with FakeOpenAIServer(json_answer(ANSWER)) as server:
        backend(server, image_detail="low").answer(task_query(images=[PNG, JPEG]))
    request = server.requests[0]
    assert request.path == "/v1/chat/completions"
    assert request.headers["Authorization"] == "Bearer sk-test"
    body = request.body
    assert body["model"] == "fake-vlm" and body["temperature"] == 0.0
    system, user = body["messages"]
    assert system["role"] == "system" and "JSON" in system["content"]
    text, png, jpeg = user["content"]
    assert text == {"type": "text", "text": task_query().prompt()}
    assert png["image_url"]["url"] == "data:image/png;base64," + base64.b64encode(PNG).decode()
    assert jpeg["image_url"]["url"].startswith("data:image/jpeg;base64,")
    assert base64.b64decode(jpeg["image_url"]["url"].split(",", 1)[1]) == JPEG
    assert png["image_url"]["detail"] == "low"
    assert body["response_format"] == {"type": "json_schema", "json_schema": {
        "name": "TaskRecognition", "schema": q.TaskRecognitionAnswer.model_json_schema(), "strict": False}}


@pytest.mark.parametrize("dialect, expected", [
    ("vllm", "json_schema"), ("ollama", "json_schema"), ("llamacpp", "llamacpp"), ("json_object", "json_object")])
def test_each_dialect_asks_for_structured_output_its_way(dialect, expected):
    with FakeOpenAIServer(json_answer(ANSWER)) as server:
        backend(server, dialect=dialect).answer(task_query())
    body = server.requests[0].body
    schema = q.TaskRecognitionAnswer.model_json_schema()
    system = body["messages"][0]["content"]
    if expected == "json_schema":
        assert body["response_format"]["json_schema"]["schema"] == schema
    elif expected == "llamacpp":
        assert body["response_format"] == {"type": "json_object", "schema": schema}
    else:
        assert body["response_format"] == {"type": "json_object"}
        assert json.dumps(schema, sort_keys=True) in system        # the model reads the schema instead


def test_no_authorization_header_without_a_key():
    with FakeOpenAIServer(json_answer(ANSWER)) as server:
        OpenAIReasoner(model="m", base_url=server.base_url, api_key="", **FAST).answer(task_query())
    assert "Authorization" not in server.requests[0].headers


def test_configuration_comes_from_the_environment_when_built_not_when_imported(monkeypatch):
    monkeypatch.delenv("VLMIMIC_VLM_MODEL", raising=False)
    with pytest.raises(ValueError, match="VLMIMIC_VLM_MODEL"):
        OpenAIReasoner()
    # set only after the module was imported: construction must still see it
    monkeypatch.setenv("VLMIMIC_VLM_MODEL", "env-model")
    monkeypatch.setenv("OPENAI_BASE_URL", "http://127.0.0.1:9/v1/")
    monkeypatch.setenv("OPENAI_API_KEY", "sk-env")
    built = make_reasoner("openai")
    assert (built.model, built.base_url) == ("env-model", "http://127.0.0.1:9/v1")
    assert built._headers()["Authorization"] == "Bearer sk-env"
    assert "sk-env" not in repr(built)
    explicit = OpenAIReasoner(model="arg-model", environ={"OPENAI_BASE_URL": "http://h:1/x"})
    assert (explicit.model, explicit.base_url) == ("arg-model", "http://h:1/x")


class DeferredSecret(str):
    """Like an environment-variable handle that refuses str() until resolved."""

    def __str__(self):
        raise RuntimeError("resolve me with get_value()")

    def get_value(self):
        return "sk-resolved"


def test_a_deferred_secret_is_resolved_when_built():
    built = OpenAIReasoner(model="m", api_key=DeferredSecret("OPENAI_API_KEY"), environ={})
    assert built._headers()["Authorization"] == "Bearer sk-resolved"


def test_bad_configuration_is_refused_at_construction():
    with pytest.raises(ValueError, match="unknown dialect"):
        OpenAIReasoner(model="m", dialect="nope", environ={})
    with pytest.raises(ValueError, match="http"):
        OpenAIReasoner(model="m", base_url="ftp://x", environ={})


# ---- retries ----------------------------------------------------------------------------------
def test_429_with_retry_after_is_waited_for_then_succeeds():
    with FakeOpenAIServer(status(429, retry_after="1"), json_answer(ANSWER)) as server:
        reasoner = backend(server)
        start = time.monotonic()
        answer = reasoner.answer(task_query())
        waited = time.monotonic() - start
    assert answer.instruction == ANSWER["instruction"]
    assert reasoner.requests_made == 2
    assert 1.0 <= waited < 5.0                  # honoured, not replaced by the ~0.01 s backoff


def test_retry_after_beyond_the_deadline_gives_up_at_once():
    with FakeOpenAIServer(status(429, retry_after="60"), default=json_answer(ANSWER)) as server:
        reasoner = backend(server)
        start = time.monotonic()
        with pytest.raises(ReasonerTimeout, match="retry after 60"):
            reasoner.answer(task_query())
    assert time.monotonic() - start < 1.0
    assert reasoner.requests_made == 1


def test_retry_after_reads_seconds_and_http_dates():
    now = 1_700_000_000.0
    assert parse_retry_after("2") == 2.0
    assert parse_retry_after(formatdate(now + 7, usegmt=True), now=now) == pytest.approx(7.0)
    assert parse_retry_after(formatdate(now - 7, usegmt=True), now=now) == 0.0
    assert parse_retry_after("soon") is None and parse_retry_after(None) is None


@pytest.mark.parametrize("failures", [
    [status(500), status(503)],
    [status(502), status(408), status(409)],
    [reset()],
    [reset(), status(500)],
], ids=["500-503", "502-408-409", "reset", "reset-500"])
def test_transient_failures_are_retried_until_an_answer(failures):
    with FakeOpenAIServer(*failures, json_answer(ANSWER)) as server:
        reasoner = backend(server)
        answer = reasoner.answer(task_query())
    assert answer.model_dump() == ANSWER
    assert reasoner.requests_made == len(failures) + 1


def test_a_stalled_response_times_out_and_is_retried():
    with FakeOpenAIServer(stall(5), json_answer(ANSWER)) as server:
        reasoner = backend(server)
        start = time.monotonic()
        answer = reasoner.answer(task_query())
        elapsed = time.monotonic() - start
    assert answer.model_dump() == ANSWER
    assert reasoner.requests_made == 2
    assert 0.5 <= elapsed < 4.5         # well short of the 5 s stall; slack for a loaded machine


@pytest.mark.parametrize("request_timeout_s, deadline_s", [(0.5, 2.0), (30.0, 1.0)],
                         ids=["many-short-attempts", "one-attempt-capped-by-deadline"])
def test_an_always_stalling_server_ends_in_a_timeout_at_the_deadline(request_timeout_s, deadline_s):
    with FakeOpenAIServer(default=stall(10)) as server:
        reasoner = backend(server, request_timeout_s=request_timeout_s, deadline_s=deadline_s, max_retries=50)
        start = time.monotonic()
        with pytest.raises(ReasonerTimeout, match="deadline"):
            reasoner.answer(task_query())
        elapsed = time.monotonic() - start
    assert deadline_s - 0.05 <= elapsed < deadline_s + 3.0    # the stall lasts 10 s


def test_persistent_server_errors_end_after_max_retries():
    with FakeOpenAIServer(default=status(503, {"error": {"message": "overloaded"}})) as server:
        reasoner = backend(server, max_retries=2)
        with pytest.raises(ReasonerError, match="gave up after 3 attempts.*HTTP 503: overloaded") as raised:
            reasoner.answer(task_query())
    assert type(raised.value) is ReasonerError
    assert reasoner.requests_made == 3


@pytest.mark.parametrize("code", [400, 401, 403, 404, 422])
def test_client_errors_are_not_retried_and_carry_the_server_message(code):
    with FakeOpenAIServer(status(code, {"error": {"message": "invalid api key"}}),
                          default=json_answer(ANSWER)) as server:
        reasoner = backend(server)
        with pytest.raises(ReasonerError, match=rf"TaskRecognition via openai \(fake-vlm.*HTTP {code}: invalid api key"):
            reasoner.answer(task_query())
    assert reasoner.requests_made == 1


# ---- validation -------------------------------------------------------------------------------
@pytest.mark.parametrize("bad", [
    truncated(ANSWER),
    content("I think the task is to put the block on the plate."),
    json_answer({"instruction": "put the block on the plate"}),             # schema violation: no objects
    json_answer({**ANSWER, "objects": [{"name": "ghost", "relations": []}]}),  # the query's check: undetected
], ids=["truncated", "prose", "schema-violation", "check-nonsense"])
def test_invalid_answers_are_retried_then_the_valid_one_returned(bad):
    with FakeOpenAIServer(bad, json_answer(ANSWER)) as server:
        reasoner = backend(server)
        answer = reasoner.answer(task_query())
    assert answer.model_dump() == ANSWER
    assert reasoner.requests_made == 2


def test_the_check_hook_of_a_query_rejects_schema_valid_nonsense():
    with FakeOpenAIServer(json_answer({"low": 5, "high": 1}), json_answer({"low": 1, "high": 5})) as server:
        reasoner = backend(server)
        answer = reasoner.answer(OrderedPair())
    assert answer == Pair(low=1, high=5)
    assert reasoner.requests_made == 2


def test_always_invalid_ends_in_invalid_answer_keeping_the_raw_text():
    nonsense = json.dumps({"low": 9, "high": 0})
    with FakeOpenAIServer(default=content(nonsense)) as server:
        reasoner = backend(server, max_retries=2)
        with pytest.raises(InvalidAnswer, match="OrderedPair.*low 9 above high 0") as raised:
            reasoner.answer(OrderedPair())
    assert raised.value.raw_text == nonsense
    assert isinstance(raised.value.validation_error, ValueError)
    assert reasoner.requests_made == 3 and reasoner.last_raw == nonsense


def test_extra_fields_are_ignored_and_fenced_json_accepted():
    with FakeOpenAIServer(extra_fields(ANSWER, confidence=0.9, reasoning="the block moved"),
                          content("```json\n" + json.dumps(ANSWER) + "\n```")) as server:
        reasoner = backend(server)
        first, second = reasoner.answer(task_query()), reasoner.answer(task_query())
    assert type(first) is q.TaskRecognitionAnswer and first.model_dump() == ANSWER
    assert not hasattr(first, "confidence")
    assert second.model_dump() == ANSWER
    assert reasoner.requests_made == 2


@pytest.mark.parametrize("reply, expected", [
    ('{"a": 1}', '{"a": 1}'),
    ('```json\n{"a": 1}\n```', '{"a": 1}'),
    ('Here it is:\n```\n{"a": 1}\n```\nDone.', '{"a": 1}'),
    ('<think>hmm {x}</think>\n{"a": 1}', '{"a": 1}'),
    ('Answer: {"a": 1} hope that helps', '{"a": 1}'),
])
def test_json_is_extracted_from_common_reply_shapes(reply, expected):
    assert extract_json_text(reply) == expected


@pytest.mark.parametrize("data, mime", [(PNG, "image/png"), (JPEG, "image/jpeg"),
                                        (b"RIFF\x00\x00\x00\x00WEBPVP8 ", "image/webp")])
def test_image_types_are_told_by_magic_bytes(data, mime):
    assert image_mime(data) == mime


def test_a_responder_serves_answers_keyed_by_prompt():
    recorded = {task_query().prompt(): json.dumps(ANSWER)}
    with FakeOpenAIServer(default=lambda body: recorded[prompt_text(body)]) as server:
        answer = backend(server).answer(task_query())
    assert answer.model_dump() == ANSWER


def test_the_fake_server_leaves_no_threads_behind():
    before = set(threading.enumerate())
    with FakeOpenAIServer(stall(30), reset(), default=json_answer(ANSWER)) as server:
        backend(server).answer(task_query())
    # a request thread finishes its last write just after the server stops: give it a moment, not forever
    deadline = time.monotonic() + 5.0
    while set(threading.enumerate()) != before and time.monotonic() < deadline:
        time.sleep(0.05)
    assert set(threading.enumerate()) == before
