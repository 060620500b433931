"""The content-addressed response cache: hits skip the backend, failures store nothing, writes are atomic."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import ClassVar

import pytest

from tests.reasoning.fake_openai_server import FakeOpenAIServer, json_answer, status
from vlmimic_pipeline.reasoning import queries as q
from vlmimic_pipeline.reasoning.cache import CachingReasoner, ResponseCache, cache_key, make_cached
from vlmimic_pipeline.reasoning.errors import CacheMiss, InvalidAnswer, ReasonerError
from vlmimic_pipeline.reasoning.openai_backend import OpenAIReasoner

PROJECT_ROOT = Path(__file__).resolve().parents[2]
PNG = b"\x89PNG\r\n\x1a\n" + b"\x01" * 16
NUMBERS = {"objects": [{"label": "block", "moved_m": 0.2}, {"label": "plate", "moved_m": 0.0}]}
ANSWER = {"instruction": "put the block on the plate",
          "objects": [{"name": "block", "relations": []}, {"name": "plate", "relations": []}]}
FAST = {"request_timeout_s": 0.5, "deadline_s": 3.0, "backoff_s": 0.01, "max_backoff_s": 0.05, "max_retries": 1}


def task_query(images=(PNG,), numbers=NUMBERS) -> q.TaskRecognition:
    return q.TaskRecognition(numbers=numbers, images=list(images))


class TaskRecognitionV2(q.TaskRecognition):
    """Same prompt text, next template version: only the version differs."""

    template: ClassVar[str] = "task_recognition.v2"

    def prompt(self) -> str:
        return task_query(self.images, self.numbers).prompt()


def openai_backend(server: FakeOpenAIServer, model: str = "fake-vlm") -> OpenAIReasoner:
    return OpenAIReasoner(model=model, base_url=server.base_url, api_key="", **FAST)


def test_a_hit_answers_without_any_request_even_from_a_new_process_view(tmp_path):
    with FakeOpenAIServer(json_answer(ANSWER)) as server:
        inner = openai_backend(server)
        cached = CachingReasoner(inner, ResponseCache(tmp_path))
        first = cached.answer(task_query())
        second = cached.answer(task_query())
        # a fresh cache object on the same folder (as a rerun would build) hits too
        again = CachingReasoner(inner, ResponseCache(tmp_path)).answer(task_query())
    assert inner.requests_made == 1
    assert (cached.misses, cached.hits) == (1, 1)
    assert type(second) is q.TaskRecognitionAnswer and second == first == again
    assert (cached.name, cached.is_vlm, cached.model) == ("openai", True, "fake-vlm")


def test_an_entry_holds_the_answer_and_its_metadata(tmp_path):
    with FakeOpenAIServer(json_answer(ANSWER)) as server:
        cached = CachingReasoner(openai_backend(server), ResponseCache(tmp_path))
        cached.answer(task_query())
    key = cached.last_key
    path = tmp_path / key[:2] / f"{key}.json"
    entry = json.loads(path.read_text())
    assert entry["answer"] == ANSWER
    assert (entry["backend"], entry["model"], entry["query_type"]) == ("openai", "fake-vlm", "TaskRecognition")
    assert entry["created"] and entry["template"] == "task_recognition.v1"
    assert ResponseCache(tmp_path).keys() == [key]


@pytest.mark.parametrize("failure, error", [
    (status(401, {"error": {"message": "no"}}), ReasonerError),
    (json_answer({"instruction": "only half an answer"}), InvalidAnswer),
], ids=["http-error", "invalid-answer"])
def test_nothing_is_cached_after_a_failure(tmp_path, failure, error):
    with FakeOpenAIServer(default=failure) as server:
        cached = CachingReasoner(openai_backend(server), ResponseCache(tmp_path))
        with pytest.raises(error):
            cached.answer(task_query())
    assert len(ResponseCache(tmp_path)) == 0
    assert not list(tmp_path.rglob("*.tmp"))


def test_replay_mode_raises_cache_miss_without_asking(tmp_path):
    with FakeOpenAIServer(default=json_answer(ANSWER)) as server:
        inner = openai_backend(server)
        replay = CachingReasoner(inner, ResponseCache(tmp_path), mode="replay")
        with pytest.raises(CacheMiss, match=r"TaskRecognition via openai.*key [0-9a-f]{64}"):
            replay.answer(task_query())
        assert inner.requests_made == 0
        CachingReasoner(inner, ResponseCache(tmp_path)).answer(task_query())      # record once
        assert replay.answer(task_query()).model_dump() == ANSWER                 # then replay it
    assert inner.requests_made == 1 and server.requests.__len__() == 1


def test_off_mode_always_asks_and_stores_nothing(tmp_path):
    with FakeOpenAIServer(default=json_answer(ANSWER)) as server:
        inner = openai_backend(server)
        off = CachingReasoner(inner, ResponseCache(tmp_path), mode="off")
        off.answer(task_query())
        off.answer(task_query())
    assert inner.requests_made == 2 and len(ResponseCache(tmp_path)) == 0


def test_an_unknown_mode_is_refused(tmp_path):
    with pytest.raises(ValueError, match="replay"):
        CachingReasoner(OpenAIReasoner(model="m", environ={}), ResponseCache(tmp_path), mode="sometimes")


def test_make_cached_wraps_a_registered_backend(tmp_path):
    cached = make_cached("geometric", tmp_path, mode="read_write")
    answer = cached.answer(task_query(numbers={"objects": [
        {"label": "block", "moved_m": 0.0, "first_min": [0, 0, 0], "first_max": [0.1, 0.1, 0.1],
         "last_min": [0, 0, 0], "last_max": [0.1, 0.1, 0.1], "first_centre": [0.05] * 3,
         "last_centre": [0.05] * 3}]}))
    assert (cached.name, cached.is_vlm, cached.model) == ("geometric", False, None)
    assert isinstance(answer, q.TaskRecognitionAnswer) and len(ResponseCache(tmp_path)) == 1


# ---- the key --------------------------------------------------------------------------------------
BASE_KEY = ("openai", "fake-vlm", task_query())


@pytest.mark.parametrize("changed", [
    ("openai", "fake-vlm", TaskRecognitionV2(numbers=NUMBERS, images=[PNG])),          # template version
    ("openai", "fake-vlm", task_query(images=[PNG + b"\x00"])),                        # image bytes
    ("openai", "fake-vlm", task_query(images=[PNG, PNG])),                             # image count
    ("openai", "other-vlm", task_query()),                                             # model
    ("geometric", "fake-vlm", task_query()),                                           # backend
    ("openai", "fake-vlm", task_query(numbers={"objects": []})),                       # prompt text
    ("openai", "fake-vlm", q.SubtaskRecognition(numbers=NUMBERS, images=[PNG], start_frame=0, end_frame=1,
                                                slave="block")),                       # template + schema
], ids=["template-version", "image-bytes", "image-count", "model", "backend", "prompt", "query-type"])
def test_the_key_changes_with_every_input_that_can_change_the_answer(changed):
    assert TaskRecognitionV2(numbers=NUMBERS, images=[PNG]).prompt() == task_query().prompt()
    assert cache_key(*changed) != cache_key(*BASE_KEY)


def test_the_key_is_stable_for_equal_queries():
    reordered = {"objects": NUMBERS["objects"]}            # equal content, a different dict object
    assert cache_key("openai", "m", task_query()) == cache_key("openai", "m", task_query(numbers=reordered))
    assert len(cache_key("openai", "m", task_query())) == 64


# ---- concurrent writers ---------------------------------------------------------------------------
WRITER = """
import sys
from pathlib import Path
from vlmimic_pipeline.reasoning import queries as q
from vlmimic_pipeline.reasoning.cache import ResponseCache, cache_key

root, writer = Path(sys.argv[1]), sys.argv[2]
cache = ResponseCache(root)
answer = q.TaskRecognitionAnswer(instruction="shared", objects=[{"name": "block"}])
for round in range(150):
    for name in ("shared", writer + "-" + str(round % 5)):
        query = q.TaskRecognition(numbers={"objects": [{"label": name}]})
        cache.put(cache_key("openai", "m", query), answer, backend="openai", model="m", query=query)
"""


def test_concurrent_writers_leave_only_complete_entries(tmp_path):
    writers = [subprocess.Popen([sys.executable, "-c", WRITER, str(tmp_path), name], cwd=PROJECT_ROOT)
               for name in ("a", "b")]
    shared = ResponseCache(tmp_path).path(
        cache_key("openai", "m", q.TaskRecognition(numbers={"objects": [{"label": "shared"}]})))
    seen = 0
    try:
        while any(w.poll() is None for w in writers):    # read while they write: never a partial file
            if shared.exists():
                assert json.loads(shared.read_text())["answer"]["instruction"] == "shared"
                seen += 1
        assert [w.wait(timeout=60) for w in writers] == [0, 0]
    finally:
        for w in writers:
            if w.poll() is None:
                w.kill()
                w.wait()
    assert seen > 0
    cache = ResponseCache(tmp_path)
    assert len(cache) == 1 + 2 * 5
    for key in cache.keys():
        entry = cache.get(key)
        assert entry is not None and entry["key"] == key
        q.TaskRecognitionAnswer.model_validate(entry["answer"])
    assert not list(tmp_path.rglob("*.tmp"))
