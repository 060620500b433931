"""A content-addressed, on-disk cache of validated reasoner answers (DESIGN §5).

Key: sha256 of a canonical JSON of (backend, model, template incl. version, prompt text, sha256 of
each image, the answer's JSON schema). Entries live at ``<root>/<key[:2]>/<key>.json`` and are
written atomically (temp file in the same folder, then ``os.replace``), so concurrent processes
never read a partial entry and two writers of one key simply leave one of two equal files.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import threading
from datetime import datetime, timezone
from pathlib import Path

from pydantic import BaseModel, ValidationError

from vlmimic_pipeline.reasoning.errors import CacheMiss
from vlmimic_pipeline.reasoning.queries import Query

MODES = ("read_write", "replay", "off")


def cache_key(backend: str, model: str | None, query: Query) -> str:
    """The content address of one query as asked of one backend/model."""
    identity = {
        "backend": backend,
        "model": model,
        "template": query.template,
        "prompt": query.prompt(),
        "images": [hashlib.sha256(image).hexdigest() for image in query.images],
        "schema": query.Answer.model_json_schema(),
    }
    canonical = json.dumps(identity, sort_keys=True, separators=(",", ":"), ensure_ascii=True, default=str)
    return hashlib.sha256(canonical.encode("utf-8")).hexdigest()


class ResponseCache:
    """Validated answers on disk, one JSON file per key."""

    def __init__(self, root: Path | str):
        self.root = Path(root)

    def path(self, key: str) -> Path:
        return self.root / key[:2] / f"{key}.json"

    def get(self, key: str) -> dict | None:
        """The stored entry (answer + metadata), or None if absent or unreadable."""
        try:
            entry = json.loads(self.path(key).read_text())
        except (FileNotFoundError, NotADirectoryError, ValueError):
            return None               # an unreadable file counts as a miss and is overwritten on the next put
        return entry if isinstance(entry, dict) and "answer" in entry else None

    def put(self, key: str, answer: BaseModel, *, backend: str, model: str | None, query: Query) -> Path:
        """Store a validated answer atomically; returns the entry's path."""
        entry = {"key": key, "answer": answer.model_dump(mode="json"), "backend": backend, "model": model,
                 "query_type": type(query).__name__, "template": query.template,
                 "created": datetime.now(timezone.utc).isoformat(timespec="seconds")}
        target = self.path(key)
        target.parent.mkdir(parents=True, exist_ok=True)
        handle, temp = tempfile.mkstemp(dir=target.parent, prefix=f".{key[:8]}-", suffix=".tmp")
        try:
            with os.fdopen(handle, "w") as file:
                json.dump(entry, file, indent=1, sort_keys=True)
                file.flush()
                os.fsync(file.fileno())
            os.replace(temp, target)
        except BaseException:
            Path(temp).unlink(missing_ok=True)
            raise
        return target

    def keys(self) -> list[str]:
        return sorted(path.stem for path in self.root.glob("??/*.json"))

    def __len__(self) -> int:
        return len(self.keys())


class CachingReasoner:
    """Wraps any backend: answers from the cache when it can, stores only answers that validated.

    Modes: ``read_write`` (hit -> cached answer, miss -> ask and store), ``replay`` (miss -> CacheMiss,
    the inner backend is never called: reproducible, offline reruns), ``off`` (always ask, store nothing).
    """

    def __init__(self, inner, cache: ResponseCache, mode: str = "read_write"):
        if mode not in MODES:
            raise ValueError(f"unknown cache mode {mode!r}; known: {', '.join(MODES)}")
        self.inner = inner
        self.cache = cache
        self.mode = mode
        self.name = inner.name
        self.is_vlm = inner.is_vlm
        self.model = getattr(inner, "model", None)
        self.hits = 0
        self.misses = 0
        self.last_key: str | None = None
        self._lock = threading.Lock()

    def __repr__(self) -> str:
        return f"CachingReasoner({self.inner!r}, root={str(self.cache.root)!r}, mode={self.mode!r})"

    def key(self, query: Query) -> str:
        return cache_key(self.name, self.model, query)

    def answer(self, query: Query) -> BaseModel:
        if self.mode == "off":
            return self.inner.answer(query)
        key = self.last_key = self.key(query)
        entry = self.cache.get(key)
        if entry is not None:
            try:
                answer = query.Answer.model_validate(entry["answer"])
                query.check(answer)   # a cached answer is trusted no more than a fresh one
            except (ValidationError, ValueError):
                answer = None         # a stale or contradicting entry is treated as a miss
            if answer is not None:
                with self._lock:
                    self.hits += 1
                return answer
        with self._lock:
            self.misses += 1
        if self.mode == "replay":
            raise CacheMiss(f"{type(query).__name__} via {self.name} ({self.model}): no cached answer for key "
                            f"{key} under {self.cache.root} (replay mode never asks the backend)")
        answer = self.inner.answer(query)          # an exception propagates and stores nothing
        answer = query.Answer.model_validate(answer.model_dump())   # store only what validates as this query's answer
        self.cache.put(key, answer, backend=self.name, model=self.model, query=query)
        return answer


def make_cached(name: str, cache_dir: Path | str, mode: str = "read_write", **config) -> CachingReasoner:
    """A registered backend built with ``config``, behind a response cache in ``cache_dir``."""
    from vlmimic_pipeline.reasoning.protocol import make_reasoner

    return CachingReasoner(make_reasoner(name, **config), ResponseCache(cache_dir), mode=mode)
