"""The Reasoner protocol and the registry of backends."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from pydantic import BaseModel

from vlmimic_pipeline.reasoning.queries import Query
from vlmimic_pipeline.registry import Registry


@runtime_checkable
class Reasoner(Protocol):
    name: str
    is_vlm: bool          # reports use this to say what answered; the geometric backend is not a VLM

    def answer(self, query: Query) -> BaseModel: ...


REASONERS = Registry("reasoner")
register_reasoner = REASONERS.register


def make_reasoner(name: str, **config) -> Reasoner:
    # importing the backends registers them; heavy optional ones import their clients lazily
    from vlmimic_pipeline.reasoning import geometric  # noqa: F401
    from vlmimic_pipeline.reasoning import openai_backend  # noqa: F401  (standard library only)

    return REASONERS.make(name, **config)


def describe_reasoner(reasoner: Reasoner) -> str:
    """How reports name what answered: the backend, and its model when it has one."""
    model = getattr(reasoner, "model", None)
    return f"{reasoner.name} ({model})" if model else reasoner.name
