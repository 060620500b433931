"""Typed queries of the reasoning seam (DESIGN §5) and their pydantic answers.

A query carries the structured numbers a stage measured, a prompt rendered from a versioned
template under ``assets/prompts/``, and optional images; its ``Answer`` model validates what any
backend returns.
"""

from __future__ import annotations

import hashlib
import json
import math
from functools import cache
from pathlib import Path
from typing import ClassVar, Literal, get_args

from pydantic import BaseModel, Field

PROMPTS_DIR = Path(__file__).resolve().parents[2] / "assets" / "prompts"


@cache
def template_text(name: str) -> str:
    return (PROMPTS_DIR / f"{name}.txt").read_text()


def known_families() -> tuple[str, ...]:
    from vlmimic_pipeline.skills import families

    return families.FAMILIES


PROMPT_DECIMALS = 6     # micrometres: finer digits only carry the float noise of parallel reductions


def rounded(value):
    """Numbers as a prompt shows them; the same measurement always gives the same text (and cache key)."""
    if isinstance(value, float):
        return round(value, PROMPT_DECIMALS) + 0.0      # + 0.0 folds -0.0 into 0.0
    if isinstance(value, dict):
        return {k: rounded(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [rounded(v) for v in value]
    return value


class Query(BaseModel):
    """Base: subclasses set ``template`` (file stem incl. version) and ``Answer``."""

    template: ClassVar[str]
    Answer: ClassVar[type[BaseModel]]
    numbers: dict = Field(default_factory=dict)
    images: list[bytes] = Field(default_factory=list, repr=False)

    def prompt_fields(self) -> dict:
        return {}

    @classmethod
    def template_version(cls) -> str:
        """Template name and a digest of its text: part of the asking assets' code versions, so editing
        a prompt recomputes what depended on its answers."""
        return f"{cls.template}-{hashlib.sha256(template_text(cls.template).encode()).hexdigest()[:8]}"

    def check(self, answer: BaseModel) -> None:
        """Raise ValueError when a schema-valid ``answer`` contradicts this query's own numbers."""

    def prompt(self) -> str:
        return template_text(self.template).format(
            numbers=json.dumps(rounded(self.numbers), indent=1, sort_keys=True, default=float),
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

    def check(self, answer: TaskRecognitionAnswer) -> None:
        labels = {o["label"] for o in self.numbers.get("objects", [])}
        unknown = sorted({o.name for o in answer.objects} - labels)
        if unknown:
            raise ValueError(f"answer names objects {unknown} that were not detected (detected: {sorted(labels)})")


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

    def check(self, answer: SubtaskRecognitionAnswer) -> None:
        phases = [s.phase for s in answer.subtasks]
        if phases != ["grasp", "manipulation"]:
            raise ValueError(f"a segment has exactly one grasp then one manipulation phase, not {phases}")
        known = {self.slave, self.numbers.get("hand", "hand"), *self.numbers.get("end_distances", {})}
        unknown = sorted({name for s in answer.subtasks for name in (s.master, s.slave)} - known)
        if unknown:
            raise ValueError(f"answer names objects {unknown} not in this segment (known: {sorted(known)})")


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

    def check(self, answer: GraspGroupingAnswer) -> None:
        count = len(self.numbers.get("features", []))
        indices = [i for group in answer.groups for i in group]
        if not answer.groups or any(not group for group in answer.groups):
            raise ValueError("answer must hold at least one group and no empty group")
        outside = sorted({i for i in indices if not 0 <= i < count})
        if outside:
            raise ValueError(f"answer groups indices {outside} outside the {count} grasps given")
        if len(set(indices)) != len(indices):
            raise ValueError(f"answer puts grasps {sorted({i for i in indices if indices.count(i) > 1})} in two groups")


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

    def check(self, answer: ManipulationConstraintAnswer) -> None:
        from vlmimic_pipeline.skills.sandbox import SandboxError, check_source

        if answer.family not in known_families():
            raise ValueError(f"unknown trajectory family {answer.family!r}; known: {', '.join(known_families())}")
        try:
            check_source(answer.code)
        except SandboxError as error:
            raise ValueError(f"the trajectory code would be refused by the sandbox ({error})") from None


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

    def check(self, answer: HighLevelPlanAnswer) -> None:
        candidate_steps = [step for c in self.numbers.get("candidates", []) for step in c.get("steps", [])]
        keys = {step["knowledge_key"] for step in candidate_steps}
        # a grasp step's slave is the hand, named as in the demonstrations, not a scene object
        hands = {step["slave"] for step in candidate_steps if step.get("phase") == "grasp"}
        for step in answer.steps:
            if step.knowledge_key not in keys:
                raise ValueError(f"plan step {step.description!r} uses knowledge {step.knowledge_key!r}, "
                                 f"which no retrieved candidate holds")
            allowed = set(self.scene_objects) | (hands if step.phase == "grasp" else set())
            missing = [name for name in (step.master, step.slave) if name not in allowed]
            if missing:
                raise ValueError(f"plan step {step.description!r} names {missing}, not among the scene objects "
                                 f"{list(self.scene_objects)}")


# ---- grasp adaptation (iterative comparison over the m x n grid) -------------------------------
class AdaptedGraspRegion(BaseModel):
    """The fields of ``skills.grasp.GraspRegion``: a position box (normalised), cone, closing axis, widths."""

    position_low: list[float] = Field(min_length=3, max_length=3)
    position_high: list[float] = Field(min_length=3, max_length=3)
    approach: list[float] = Field(min_length=3, max_length=3)
    cone_deg: float = Field(ge=0.0, le=180.0)
    closing_axis: list[float] = Field(min_length=3, max_length=3)
    width_low: float = Field(ge=0.0)
    width_high: float = Field(ge=0.0)
    support: int = Field(ge=0)


class GraspAdaptationAnswer(BaseModel):
    selected_cells: dict[str, list[str]]      # view ("top", "side") -> cell names such as "B2"
    region: AdaptedGraspRegion
    semantic: str
    converged: bool


class GraspAdaptation(Query):
    """Adapt a demonstrated grasp region to a new object by comparing grid cells in two views.

    numbers: ``region`` (the current GraspRegion dict, normalised), ``region_extents`` (the extents
    the region's depths and widths were measured on: the demonstration's in the first round),
    ``new_extents``, ``grid`` ([m rows, n columns]) and ``cell_hits`` ({view: {cell: count}}, where
    the demonstrated contacts fall; see ``render.grid_cell_hits``).
    """

    template: ClassVar[str] = "grasp_adaptation.v1"
    Answer: ClassVar[type[BaseModel]] = GraspAdaptationAnswer
    object: str

    def prompt_fields(self) -> dict:
        rows, columns = self.numbers.get("grid", ("?", "?"))
        return {"object": self.object, "rows": rows, "columns": columns}

    def check(self, answer: GraspAdaptationAnswer) -> None:
        from vlmimic_pipeline.reasoning.render import GRID_VIEWS, parse_cell

        rows, columns = self.numbers["grid"]
        for view, cells in answer.selected_cells.items():
            if view not in GRID_VIEWS:
                raise ValueError(f"unknown view {view!r}; the views are {', '.join(GRID_VIEWS)}")
            for cell in cells:
                parse_cell(cell, (rows, columns))        # raises ValueError for a cell off the grid
        if not any(answer.selected_cells.values()):
            raise ValueError("answer selects no grid cell")
        low, high = answer.region.position_low, answer.region.position_high
        if any(a > b for a, b in zip(low, high)):
            raise ValueError(f"adapted position box is inverted: low {low} above high {high}")
        if answer.region.width_low > answer.region.width_high:
            raise ValueError(f"adapted width range is inverted: {answer.region.width_low} > {answer.region.width_high}")

    @staticmethod
    def numbers_for(region: dict, region_extents, new_extents, T_object_tcps, tcp_extents,
                    grid: tuple[int, int] = (3, 3)) -> dict:
        """The query's numbers from a GraspRegion dict and the demonstrated grasps (4x4, each on its extents)."""
        from vlmimic_pipeline.reasoning.render import grid_cell_hits

        return {"region": dict(region), "region_extents": [float(x) for x in region_extents],
                "new_extents": [float(x) for x in new_extents], "grid": [int(grid[0]), int(grid[1])],
                "cell_hits": grid_cell_hits(T_object_tcps, tcp_extents, grid)}


# ---- manipulation adaptation ------------------------------------------------------------------
class ManipulationAdaptationAnswer(BaseModel):
    parameters: dict
    semantic: str
    discrepancy_m: float = Field(ge=0.0)
    converged: bool


class ManipulationAdaptation(Query):
    """Compare the adapted slave-in-master trajectory with the demonstrated one; update the parameters.

    numbers: ``family``, ``parameters`` (the family's current ones), ``demonstrated`` and ``adapted``
    (lists of 7-vector slave poses in the master frame), ``master_extents``/``slave_extents`` (new
    scene), ``demo_master_extents``/``demo_slave_extents`` (demonstration; default: the new ones),
    optional ``tolerance_m``.
    """

    template: ClassVar[str] = "manipulation_adaptation.v1"
    Answer: ClassVar[type[BaseModel]] = ManipulationAdaptationAnswer
    master: str
    slave: str

    def prompt_fields(self) -> dict:
        return {"master": self.master, "slave": self.slave, "family": self.numbers.get("family", "?")}

    def check(self, answer: ManipulationAdaptationAnswer) -> None:
        expected = set(self.numbers.get("parameters", {}))
        if set(answer.parameters) != expected:
            raise ValueError(f"updated parameters {sorted(answer.parameters)} differ from the family's "
                             f"{sorted(expected)}")
        if not math.isfinite(answer.discrepancy_m):
            raise ValueError("discrepancy_m must be a finite number of metres")


# ---- failure reasoning ------------------------------------------------------------------------
Change = Literal["resample_grasp", "widen_grasp_region", "shrink_grasp_region", "raise_lift", "lower_place_height",
                 "extend_motion", "regenerate_code", "replan", "give_up"]
CHANGES: tuple[str, ...] = get_args(Change)


class FailureReasoningAnswer(BaseModel):
    diagnosis: str
    change: Change
    parameters: dict = Field(default_factory=dict)


class FailureReasoning(Query):
    """Why did an attempt fail, and what one change should the next attempt make?

    numbers: ``failure_reason`` (the executor's string, perhaps prefixed by the step), ``failed_step``,
    ``gripper_width_m`` (final opening), ``object_properties`` (what was seen, e.g. extents),
    optional ``family`` of the failed step's manipulation and ``history`` (changes already tried).
    """

    template: ClassVar[str] = "failure_reasoning.v1"
    Answer: ClassVar[type[BaseModel]] = FailureReasoningAnswer

    def prompt_fields(self) -> dict:
        return {"changes": ", ".join(CHANGES)}

    def check(self, answer: FailureReasoningAnswer) -> None:
        for key, value in answer.parameters.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"change parameter {key!r} must be a finite number, not {value!r}")
        if answer.parameters.get("scale", 1.0) <= 0:
            raise ValueError(f"a region scale must be positive, not {answer.parameters['scale']}")
