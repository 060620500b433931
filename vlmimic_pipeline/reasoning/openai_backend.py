"""The `openai` reasoner: any OpenAI-compatible chat-completions endpoint with images and JSON output.

Works with OpenAI, vLLM, Ollama, llama.cpp server and SGLang (docs/reasoners.md says which `dialect`
to pick). Standard library only: one HTTP connection per attempt, bounded retries with capped
exponential backoff and full jitter that honour Retry-After, a total per-query deadline that also
bounds every socket wait, and every answer validated against the query's pydantic model (plus the
query's optional ``check`` hook) before it is returned.
"""

from __future__ import annotations

import base64
import email.utils
import http.client
import json
import os
import random
import re
import threading
import time
from collections.abc import Mapping
from urllib.parse import urlsplit

from pydantic import BaseModel, ValidationError

from vlmimic_pipeline.reasoning.errors import InvalidAnswer, ReasonerError, ReasonerTimeout
from vlmimic_pipeline.reasoning.protocol import register_reasoner
from vlmimic_pipeline.reasoning.queries import Query

DEFAULT_BASE_URL = "https://api.openai.com/v1"
DIALECTS = ("openai", "vllm", "ollama", "llamacpp", "json_object")
IMAGE_DETAILS = ("auto", "low", "high")
RETRIED_CLIENT_STATUSES = frozenset({408, 409, 429})    # and every 5xx
READ_CHUNK = 65536
SYSTEM_ROLE = ("You are the reasoning module of a robot that learns manipulation skills from demonstration "
               "videos. Answer only with one JSON object that matches the given JSON schema: no prose, no code "
               "fences.")


# ---- request parts --------------------------------------------------------------------------------
def image_mime(data: bytes) -> str:
    """The MIME type of an encoded image, from its magic bytes (PNG unless recognised otherwise)."""
    if data[:3] == b"\xff\xd8\xff":
        return "image/jpeg"
    if data[:4] == b"RIFF" and data[8:12] == b"WEBP":
        return "image/webp"
    if data[:6] in (b"GIF87a", b"GIF89a"):
        return "image/gif"
    return "image/png"


def image_data_url(data: bytes) -> str:
    return f"data:{image_mime(data)};base64,{base64.b64encode(data).decode('ascii')}"


def response_format(dialect: str, name: str, schema: dict) -> dict:
    """The structured-output request field each server family understands."""
    if dialect in ("openai", "vllm", "ollama"):
        return {"type": "json_schema", "json_schema": {"name": name, "schema": schema, "strict": False}}
    if dialect == "llamacpp":
        return {"type": "json_object", "schema": schema}
    if dialect == "json_object":
        return {"type": "json_object"}
    raise ValueError(f"unknown dialect {dialect!r}; known: {', '.join(DIALECTS)}")


def parse_retry_after(value: str | None, now: float | None = None) -> float | None:
    """Seconds to wait from a Retry-After header (delta seconds or an HTTP date); None if absent/unreadable."""
    if value is None or not value.strip():
        return None
    value = value.strip()
    try:
        return max(0.0, float(value))
    except ValueError:
        pass
    try:
        when = email.utils.parsedate_to_datetime(value)
    except (TypeError, ValueError, IndexError):
        return None
    return max(0.0, when.timestamp() - (time.time() if now is None else now))


_FENCE = re.compile(r"```[A-Za-z0-9_-]*[ \t]*\n?(.*?)```", re.DOTALL)
_THINK = re.compile(r"^\s*<think>.*?</think>", re.DOTALL)     # reasoning models may prefix their thoughts


def extract_json_text(content: str) -> str:
    """The JSON part of a model's reply: thoughts and ```json fences stripped, surrounding prose dropped."""
    text = _THINK.sub("", content).strip()
    fenced = _FENCE.search(text)
    if fenced:
        text = fenced.group(1).strip()
    elif text.startswith("```"):                  # an opened fence the reply never closed (truncated)
        text = text.split("\n", 1)[1] if "\n" in text else ""
    if text and text[0] not in "{[" and "{" in text:
        text = text[text.index("{"):text.rindex("}") + 1] if "}" in text else text[text.index("{"):]
    return text


def _message_text(message: dict) -> str | None:
    content = message.get("content")
    if isinstance(content, list):                 # some servers return content parts
        content = "".join(part.get("text", "") for part in content if isinstance(part, dict))
    return content if isinstance(content, str) else None


def _one_line(text: str, limit: int = 300) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[:limit] + "..."


def _server_message(body: str) -> str:
    try:
        data = json.loads(body)
    except ValueError:
        return _one_line(body) or "(empty body)"
    error = data.get("error", data) if isinstance(data, dict) else data
    if isinstance(error, dict):
        error = error.get("message") or error.get("detail") or error
    return _one_line(error if isinstance(error, str) else json.dumps(error))


def _validation_summary(error: ValidationError) -> str:
    first = error.errors()[0]
    where = ".".join(str(part) for part in first["loc"]) or "(root)"
    more = f" (+{error.error_count() - 1} more)" if error.error_count() > 1 else ""
    return f"schema violation at {where}: {first['msg']}{more}"


class _Retryable(Exception):
    """One failed attempt worth another try."""

    def __init__(self, kind: str, message: str, *, retry_after: float | None = None,
                 raw_text: str | None = None, validation_error: Exception | None = None):
        super().__init__(message)
        self.kind = kind                       # "http" | "connection" | "timeout" | "invalid"
        self.message = message
        self.retry_after = retry_after
        self.raw_text = raw_text
        self.validation_error = validation_error


# ---- the backend ----------------------------------------------------------------------------------
@register_reasoner("openai")
class OpenAIReasoner:
    """A vision-language model behind an OpenAI-compatible `/chat/completions` endpoint."""

    is_vlm = True

    def __init__(self, *, model: str | None = None, base_url: str | None = None, api_key: str | None = None,
                 dialect: str = "openai", request_timeout_s: float = 60.0, deadline_s: float = 300.0,
                 max_retries: int = 4, backoff_s: float = 1.0, max_backoff_s: float = 30.0,
                 temperature: float = 0.0, image_detail: str = "auto", max_tokens: int | None = None,
                 environ: Mapping[str, str] | None = None):
        env = os.environ if environ is None else environ      # read now, never at import
        self.model = model or env.get("VLMIMIC_VLM_MODEL") or None
        if not self.model:
            raise ValueError("the openai reasoner needs a model: pass model=... or set VLMIMIC_VLM_MODEL")
        self.base_url = (base_url or env.get("OPENAI_BASE_URL") or DEFAULT_BASE_URL).rstrip("/")
        api_key = api_key if api_key is not None else env.get("OPENAI_API_KEY", "")
        if callable(getattr(api_key, "get_value", None)):     # a deferred secret (an EnvVar used outside a run)
            api_key = api_key.get_value()
        self._api_key = "" if api_key is None else str.__str__(api_key)
        if dialect not in DIALECTS:
            raise ValueError(f"unknown dialect {dialect!r}; known: {', '.join(DIALECTS)}")
        if image_detail not in IMAGE_DETAILS:
            raise ValueError(f"unknown image_detail {image_detail!r}; known: {', '.join(IMAGE_DETAILS)}")
        if max_retries < 0 or deadline_s <= 0 or request_timeout_s <= 0:
            raise ValueError("max_retries must be >= 0 and the timeouts positive")
        url = urlsplit(self.base_url)
        if url.scheme not in ("http", "https") or not url.hostname:
            raise ValueError(f"base_url must be an http(s) URL, got {self.base_url!r}")
        self._url = url
        self._path = url.path.rstrip("/") + "/chat/completions" + (f"?{url.query}" if url.query else "")
        self.dialect = dialect
        self.request_timeout_s = float(request_timeout_s)
        self.deadline_s = float(deadline_s)
        self.max_retries = int(max_retries)
        self.backoff_s = float(backoff_s)
        self.max_backoff_s = float(max_backoff_s)
        self.temperature = temperature
        self.image_detail = image_detail
        self.max_tokens = max_tokens
        self.last_raw: str | None = None        # the last response text received (model content, or error body)
        self.requests_made = 0                  # HTTP attempts over this object's life
        self._lock = threading.Lock()
        self._random = random.Random()

    def __repr__(self) -> str:                  # never shows the key
        return f"OpenAIReasoner(model={self.model!r}, base_url={self.base_url!r}, dialect={self.dialect!r})"

    # -- request ------------------------------------------------------------------------------------
    def request_body(self, query: Query) -> dict:
        """The chat-completions JSON body for one query."""
        schema = query.Answer.model_json_schema()
        system = SYSTEM_ROLE
        if self.dialect == "json_object":      # the server cannot take the schema, so the model reads it
            system += "\nThe JSON schema:\n" + json.dumps(schema, sort_keys=True)
        parts = [{"type": "text", "text": query.prompt()}]
        parts += [{"type": "image_url", "image_url": {"url": image_data_url(image), "detail": self.image_detail}}
                  for image in query.images]
        body = {"model": self.model,
                "messages": [{"role": "system", "content": system}, {"role": "user", "content": parts}],
                "temperature": self.temperature,
                "response_format": response_format(self.dialect, type(query).__name__, schema)}
        if self.max_tokens is not None:
            body["max_tokens"] = self.max_tokens
        return body

    def _headers(self) -> dict[str, str]:
        headers = {"Content-Type": "application/json", "Accept": "application/json",
                   "User-Agent": "vlmimic-pipeline"}
        if self._api_key:
            headers["Authorization"] = f"Bearer {self._api_key}"
        return headers

    def _post(self, payload: bytes, deadline: float) -> tuple[int, http.client.HTTPMessage, str]:
        """One HTTP attempt; every socket wait is bounded by min(request timeout, time left)."""
        def socket_timeout() -> float:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError("the deadline passed during the request")
            return min(self.request_timeout_s, remaining)

        kind = http.client.HTTPSConnection if self._url.scheme == "https" else http.client.HTTPConnection
        connection = kind(self._url.hostname, self._url.port, timeout=socket_timeout())
        with self._lock:
            self.requests_made += 1
        try:
            connection.request("POST", self._path, body=payload, headers=self._headers())
            sock = connection.sock
            response = connection.getresponse()
            chunks = []
            while True:                          # re-arm the timeout per read so a trickle cannot outlive the deadline
                if sock is not None:
                    sock.settimeout(socket_timeout())
                chunk = response.read1(READ_CHUNK)
                if not chunk:
                    break
                chunks.append(chunk)
            return response.status, response.headers, b"".join(chunks).decode("utf-8", errors="replace")
        finally:
            connection.close()

    # -- one attempt --------------------------------------------------------------------------------
    def _attempt(self, query: Query, payload: bytes, deadline: float) -> BaseModel:
        try:
            status, headers, body = self._post(payload, deadline)
        except TimeoutError as error:
            raise _Retryable("timeout", f"no response in time ({error or 'read timed out'})") from None
        except (OSError, http.client.HTTPException) as error:
            raise _Retryable("connection", f"connection failed: {type(error).__name__}: {_one_line(error)}") from None
        if status != 200:
            self.last_raw = body
            message = f"HTTP {status}: {_server_message(body)}"
            if status in RETRIED_CLIENT_STATUSES or status >= 500:
                raise _Retryable("http", message, retry_after=parse_retry_after(headers.get("Retry-After")))
            raise ReasonerError(self._describe(query, message))
        try:
            choice = json.loads(body)["choices"][0]
            content = _message_text(choice["message"])
        except (ValueError, KeyError, IndexError, TypeError) as error:
            self.last_raw = body
            raise _Retryable("invalid", f"not a chat completion ({type(error).__name__}): {_one_line(body, 120)}",
                             raw_text=body, validation_error=error) from None
        self.last_raw = content
        if content is None:
            raise _Retryable("invalid", "the completion has no text content", raw_text=body)
        truncated = " (finish_reason=length)" if choice.get("finish_reason") == "length" else ""
        return self._validated(query, content, truncated)

    def _validated(self, query: Query, content: str, note: str = "") -> BaseModel:
        try:
            data = json.loads(extract_json_text(content))
        except ValueError as error:
            raise _Retryable("invalid", f"unparseable JSON{note}: {error}", raw_text=content,
                             validation_error=error) from None
        try:
            answer = query.Answer.model_validate(data)      # extra fields are dropped by the model
        except ValidationError as error:
            raise _Retryable("invalid", _validation_summary(error) + note, raw_text=content,
                             validation_error=error) from None
        check = getattr(query, "check", None)
        if callable(check):
            try:
                check(answer)
            except (ValueError, TypeError, KeyError, IndexError, AssertionError) as error:
                raise _Retryable("invalid", f"failed the query's check: {_one_line(error)}", raw_text=content,
                                 validation_error=error) from None
        return answer

    # -- the retry loop -----------------------------------------------------------------------------
    def answer(self, query: Query) -> BaseModel:
        payload = json.dumps(self.request_body(query)).encode("utf-8")
        deadline = time.monotonic() + self.deadline_s
        self.last_raw = None
        attempts = 0
        while True:
            attempts += 1
            try:
                return self._attempt(query, payload, deadline)
            except _Retryable as failure:
                last = failure
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise ReasonerTimeout(self._describe(
                    query, f"no valid answer within the {self.deadline_s:g} s deadline "
                           f"({attempts} attempts; last: {last.message})"))
            if attempts > self.max_retries:
                raise self._exhausted(query, last, attempts)
            if last.retry_after is not None:
                if last.retry_after > remaining:         # waiting as asked would pass the deadline
                    raise ReasonerTimeout(self._describe(
                        query, f"the server asked to retry after {last.retry_after:.1f} s but only "
                               f"{remaining:.1f} s of the deadline remain (last: {last.message})"))
                delay = last.retry_after
            else:
                cap = min(self.max_backoff_s, self.backoff_s * 2 ** (attempts - 1))
                delay = self._random.uniform(0.0, cap)     # full jitter
            time.sleep(min(delay, remaining))

    def _exhausted(self, query: Query, last: _Retryable, attempts: int) -> ReasonerError:
        message = self._describe(query, f"gave up after {attempts} attempts; last: {last.message}")
        if last.kind == "invalid":
            return InvalidAnswer(message, raw_text=last.raw_text, validation_error=last.validation_error)
        if last.kind == "timeout":
            return ReasonerTimeout(message)
        return ReasonerError(message)

    def _describe(self, query: Query, what: str) -> str:
        if self._api_key:
            what = what.replace(self._api_key, "***")     # servers may echo the key in their errors
        return _one_line(f"{type(query).__name__} via openai ({self.model} at {self.base_url}): {what}", 600)
