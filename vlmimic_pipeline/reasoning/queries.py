"""Typed queries of the reasoning seam (DESIGN §5) and their pydantic answers.

A query carries the structured numbers a stage measured, a prompt rendered from a versioned
template under ``assets/prompts/``, and optional images; its ``Answer`` model validates what any
backend returns.
"""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path
from typing import ClassVar, Literal

from pydantic import BaseModel, Field

PROMPTS_DIR = Path(__file__).resolve().parents[2] / "assets" / "prompts"


@cache
def template_text(name: str) -> str:
    return (PROMPTS_DIR / f"{name}.txt").read_text()


class Query(BaseModel):
    """Base: subclasses set ``template`` (file stem incl. version) and ``Answer``."""

    template: ClassVar[str]
    Answer: ClassVar[type[BaseModel]]
    numbers: dict = Field(default_factory=dict)
    images: list[bytes] = Field(default_factory=list, repr=False)

    def prompt_fields(self) -> dict:
        return {}

    def prompt(self) -> str:
        return template_text(self.template).format(
            numbers=json.dumps(self.numbers, indent=1, sort_keys=True, default=float),
            **self.prompt_fields())


# ---- task recognition -------------------------------------------------------------------------
class TaskObject(BaseModel):
    name: str
    relations: list[str] = Field(default_factory=list)


class TaskRecognitionAnswer(BaseModel):
    instruction: str
    objects: list[TaskObject]


class TaskRecognition(Query):
    template: ClassVar[str] = "task_recognition.v1"
    Answer: ClassVar[type[BaseModel]] = TaskRecognitionAnswer


# ---- subtask recognition ----------------------------------------------------------------------
class Subtask(BaseModel):
    description: str
    phase: Literal["grasp", "manipulation"]
    master: str
    slave: str


class SubtaskRecognitionAnswer(BaseModel):
    subtasks: list[Subtask]


class SubtaskRecognition(Query):
    template: ClassVar[str] = "subtask_recognition.v1"
    Answer: ClassVar[type[BaseModel]] = SubtaskRecognitionAnswer
    start_frame: int
    end_frame: int
    slave: str

    def prompt_fields(self) -> dict:
        return {"start_frame": self.start_frame, "end_frame": self.end_frame, "slave": self.slave}


# ---- grasp grouping ---------------------------------------------------------------------------
class GraspGroupingAnswer(BaseModel):
    groups: list[list[int]]
    semantic: str


class GraspGrouping(Query):
    template: ClassVar[str] = "grasp_grouping.v1"
    Answer: ClassVar[type[BaseModel]] = GraspGroupingAnswer
    object: str

    def prompt_fields(self) -> dict:
        return {"object": self.object}


# ---- manipulation constraint ------------------------------------------------------------------
class ManipulationConstraintAnswer(BaseModel):
    semantic: str
    family: str
    parameters: dict
    code: str


class ManipulationConstraint(Query):
    template: ClassVar[str] = "manipulation_constraint.v1"
    Answer: ClassVar[type[BaseModel]] = ManipulationConstraintAnswer
    description: str
    master: str
    slave: str

    def prompt_fields(self) -> dict:
        return {"description": self.description, "master": self.master, "slave": self.slave}


# ---- high-level plan --------------------------------------------------------------------------
class PlanStep(BaseModel):
    description: str
    phase: Literal["grasp", "manipulation"]
    master: str
    slave: str
    knowledge_key: str            # the low-level bank entry the step uses


class HighLevelPlanAnswer(BaseModel):
    steps: list[PlanStep]
    object_mapping: dict[str, str]     # demonstration object -> scene object


class HighLevelPlan(Query):
    template: ClassVar[str] = "high_level_plan.v1"
    Answer: ClassVar[type[BaseModel]] = HighLevelPlanAnswer
    instruction: str
    scene_objects: list[str]

    def prompt_fields(self) -> dict:
        return {"instruction": self.instruction, "objects": ", ".join(self.scene_objects)}
