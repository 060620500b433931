"""A real local HTTP server speaking the chat-completions protocol, answering from a script.

    with FakeOpenAIServer(status(429, retry_after="1"), content('{"a": 1}')) as server:
        backend = OpenAIReasoner(model="fake", base_url=server.base_url, api_key="k")
        ...
        server.requests[0].body["messages"]

Each request consumes one scripted behaviour; when the script is empty the ``default`` answers
(a behaviour, or a ``responder(body) -> content`` callable), and without a default the server
replies 500 "script exhausted" — it never loops or blocks forever. Leaving the context stops the
server, wakes any stalled handler and joins every thread.
"""

from __future__ import annotations

import json
import socket
import struct
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

HANDLER_SOCKET_TIMEOUT_S = 5.0       # a client that never sends cannot pin a handler thread


@dataclass
class Behaviour:
    kind: str                                  # reply | status | reset | stall | respond
    content: str | None = None
    status: int = 200
    body: str | None = None
    retry_after: str | None = None
    finish_reason: str = "stop"
    seconds: float = 0.0
    responder: Callable[[dict], str] | None = None


@dataclass
class RecordedRequest:
    path: str
    headers: dict[str, str]
    body: dict | None


# ---- behaviours -----------------------------------------------------------------------------------
def content(text: str, finish_reason: str = "stop") -> Behaviour:
    """A completion whose message content is ``text``."""
    return Behaviour("reply", content=text, finish_reason=finish_reason)


def json_answer(obj) -> Behaviour:
    return content(json.dumps(obj))


def extra_fields(obj: dict, **extra) -> Behaviour:
    """A valid answer with fields the schema does not name."""
    return content(json.dumps({**obj, **extra}))


def truncated(obj, keep: float = 0.5) -> Behaviour:
    """The answer cut off mid-JSON, as when the server hits its token limit."""
    text = json.dumps(obj)
    return content(text[:max(1, int(len(text) * keep))], finish_reason="length")


def status(code: int, body: str | dict | None = None, retry_after: str | float | None = None) -> Behaviour:
    if isinstance(body, dict):
        body = json.dumps(body)
    return Behaviour("status", status=code, retry_after=None if retry_after is None else str(retry_after),
                     body=body if body is not None else json.dumps({"error": {"message": f"fake status {code}"}}))


def reset() -> Behaviour:
    """Close the connection with a TCP reset and no reply."""
    return Behaviour("reset")


def stall(seconds: float = 5.0) -> Behaviour:
    """Say nothing for ``seconds`` (longer than the client's timeout), then close."""
    return Behaviour("stall", seconds=seconds)


def responder(fn: Callable[[dict], str]) -> Behaviour:
    """Answer with ``fn(request_body)`` as the message content (e.g. recorded answers keyed by prompt)."""
    return Behaviour("respond", responder=fn)


def prompt_text(body: dict) -> str:
    """The text part of the user message of a request body (for responders)."""
    user = next(m for m in body["messages"] if m["role"] == "user")
    parts = user["content"]
    return parts if isinstance(parts, str) else "".join(p.get("text", "") for p in parts if p.get("type") == "text")


def completion(text: str, model: str = "fake", finish_reason: str = "stop") -> dict:
    return {"id": "chatcmpl-fake", "object": "chat.completion", "created": 0, "model": model,
            "choices": [{"index": 0, "message": {"role": "assistant", "content": text},
                         "finish_reason": finish_reason}],
            "usage": {"prompt_tokens": 0, "completion_tokens": 0, "total_tokens": 0}}


# ---- the server -----------------------------------------------------------------------------------
class _Handler(BaseHTTPRequestHandler):
    server: _Server
    timeout = HANDLER_SOCKET_TIMEOUT_S

    def log_message(self, format, *args):       # keep test output quiet
        pass

    def do_GET(self):
        self._send(404, json.dumps({"error": {"message": "only POST /chat/completions"}}))

    def do_POST(self):
        length = int(self.headers.get("Content-Length") or 0)
        raw = self.rfile.read(length) if length else b""
        try:
            body = json.loads(raw) if raw else None
        except ValueError:
            body = None
        fake = self.server.fake
        behaviour = fake._record_and_next(RecordedRequest(self.path, dict(self.headers.items()), body))
        if not self.path.endswith("/chat/completions"):
            self._send(404, json.dumps({"error": {"message": f"no route {self.path}"}}))
        elif behaviour.kind == "reply":
            self._send(200, json.dumps(completion(behaviour.content, finish_reason=behaviour.finish_reason)))
        elif behaviour.kind == "respond":
            try:
                text = behaviour.responder(body)
            except Exception as error:          # a broken responder is a server error, not a hang
                self._send(500, json.dumps({"error": {"message": f"responder failed: {error!r}"}}))
            else:
                self._send(200, json.dumps(completion(text)))
        elif behaviour.kind == "status":
            self._send(behaviour.status, behaviour.body or "", retry_after=behaviour.retry_after)
        elif behaviour.kind == "stall":
            fake._stop.wait(behaviour.seconds)
            self._abort()
        elif behaviour.kind == "reset":
            self._abort()
        else:
            self._send(500, json.dumps({"error": {"message": f"unknown behaviour {behaviour.kind}"}}))

    def _send(self, code: int, text: str, retry_after: str | None = None):
        data = text.encode()
        self.send_response(code)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(data)))
        if retry_after is not None:
            self.send_header("Retry-After", retry_after)
        self.end_headers()
        self.wfile.write(data)

    def _abort(self):
        # SO_LINGER 0 makes close() send RST: the client sees a reset, not a clean empty reply
        self.connection.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        self.close_connection = True
        self.connection.close()


class _Server(ThreadingHTTPServer):
    daemon_threads = True
    block_on_close = True
    fake: FakeOpenAIServer


class FakeOpenAIServer:
    """A scripted chat-completions server on 127.0.0.1 (random port); use as a context manager."""

    def __init__(self, *script: Behaviour, default: Behaviour | Callable[[dict], str] | None = None):
        self._script: deque[Behaviour] = deque(script)
        self.default = default
        self.requests: list[RecordedRequest] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._server: _Server | None = None
        self._thread: threading.Thread | None = None

    # -- script -------------------------------------------------------------------------------------
    def push(self, *behaviours: Behaviour) -> None:
        with self._lock:
            self._script.extend(behaviours)

    def _record_and_next(self, request: RecordedRequest) -> Behaviour:
        with self._lock:
            self.requests.append(request)
            if self._script:
                return self._script.popleft()
            default = self.default
        if default is None:
            return status(500, {"error": {"message": "fake server: script exhausted and no default"}})
        return default if isinstance(default, Behaviour) else responder(default)

    # -- lifecycle ----------------------------------------------------------------------------------
    @property
    def base_url(self) -> str:
        host, port = self._server.server_address[:2]
        return f"http://{host}:{port}/v1"

    def start(self) -> FakeOpenAIServer:
        self._server = _Server(("127.0.0.1", 0), _Handler)
        self._server.fake = self
        self._thread = threading.Thread(target=self._server.serve_forever, kwargs={"poll_interval": 0.05},
                                        name="fake-openai-server", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        if self._server is None:
            return
        self._stop.set()                   # wakes stalled handlers
        self._server.shutdown()
        self._server.server_close()        # joins the handler threads (block_on_close)
        self._thread.join(timeout=5)
        self._server = None

    def __enter__(self) -> FakeOpenAIServer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
