"""High-level planning in a new scene: retrieve task knowledge, map object roles, attach constraints."""

from __future__ import annotations

from dataclasses import dataclass

from vlmimic_pipeline.grounding.support import SUPPORT_LABEL
from vlmimic_pipeline.reasoning.protocol import describe_reasoner
from vlmimic_pipeline.reasoning.queries import HighLevelPlan
from vlmimic_pipeline.skills.bank import KnowledgeBank
from vlmimic_pipeline.skills.constraints import GraspConstraint, ManipulationConstraintRecord


@dataclass
class SkillStep:
    """A grasp step followed by the manipulation it enables."""

    grasp_description: str
    description: str
    slave: str                    # scene object grasped and moved
    master: str                   # scene object it moves relative to
    grasp: GraspConstraint
    manipulation: ManipulationConstraintRecord

    def as_dict(self) -> dict:
        return {"grasp_description": self.grasp_description, "description": self.description,
                "slave": self.slave, "master": self.master, "grasp": self.grasp.as_dict(),
                "manipulation": self.manipulation.as_dict()}

    @classmethod
    def from_dict(cls, doc: dict) -> "SkillStep":
        return cls(doc["grasp_description"], doc["description"], doc["slave"], doc["master"],
                   GraspConstraint.from_dict(doc["grasp"]), ManipulationConstraintRecord.from_dict(doc["manipulation"]))


@dataclass
class AdaptedSkill:
    instruction: str
    retrieved_task: str
    similarity: float
    object_mapping: dict[str, str]
    steps: list[SkillStep]
    reasoner: str

    def as_dict(self) -> dict:
        return {"instruction": self.instruction, "retrieved_task": self.retrieved_task,
                "similarity": self.similarity, "object_mapping": self.object_mapping,
                "steps": [s.as_dict() for s in self.steps], "reasoner": self.reasoner}

    @classmethod
    def from_dict(cls, doc: dict) -> "AdaptedSkill":
        return cls(doc["instruction"], doc["retrieved_task"], doc["similarity"], doc["object_mapping"],
                   [SkillStep.from_dict(s) for s in doc["steps"]], doc["reasoner"])


def adapt_skill(bank: KnowledgeBank, instruction: str, scene_objects: list[str], reasoner) -> AdaptedSkill:
    """Plan with the most similar demonstrated task; pair each grasp with its manipulation."""
    candidates = bank.retrieve_tasks(instruction)
    if not candidates:
        raise ValueError("the knowledge bank is empty: ground some demonstrations first")
    numbers = {"candidates": [{k: c[k] for k in ("task", "steps", "objects", "similarity")} for c in candidates]}
    # the support under an object is in view wherever the object is (grounding/support.py)
    scene_objects = [*scene_objects, SUPPORT_LABEL] if SUPPORT_LABEL not in scene_objects else list(scene_objects)
    plan = reasoner.answer(HighLevelPlan(numbers=numbers, instruction=instruction, scene_objects=scene_objects))
    if not plan.steps:
        raise ValueError(f"the plan for {instruction!r} has no steps")
    # the candidate the plan came from: the one with the same steps (entries may share a first step)
    keys = [step.knowledge_key for step in plan.steps]
    best = next((c for c in candidates if [s["knowledge_key"] for s in c["steps"]] == keys),
                next(c for c in candidates if c["steps"] and c["steps"][0]["knowledge_key"] == keys[0]))
    steps, pending = [], None
    for step in plan.steps:
        if step.phase == "grasp":
            pending = step
            continue
        if pending is None or step.knowledge_key not in bank.manipulation:
            raise ValueError(f"plan step {step.description!r} has no grasp before it or no bank entry")
        missing = [name for name in (step.slave, step.master) if name not in scene_objects]
        if missing:
            raise ValueError(f"plan step {step.description!r} needs {missing}, not seen in the scene {scene_objects}")
        steps.append(SkillStep(pending.description, step.description, step.slave, step.master,
                               bank.grasp[pending.knowledge_key], bank.manipulation[step.knowledge_key]))
        pending = None
    return AdaptedSkill(instruction, best["task"], float(best["similarity"]), plan.object_mapping, steps,
                        describe_reasoner(reasoner))
