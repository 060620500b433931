"""The queries' check hooks reject schema-valid nonsense and accept the geometric backend's answers."""

from __future__ import annotations

import re

import numpy as np
import pytest

from vlmimic_pipeline.reasoning import queries as q
from vlmimic_pipeline.reasoning.protocol import make_reasoner
from vlmimic_pipeline.skills.families import (
    fit_family,
    motion_features,
    trajectory_code,
)

IDENTITY_Q = [0.0, 0.0, 0.0, 1.0]


@pytest.fixture(scope="module")
def reasoner():
    return make_reasoner("geometric")


def box_object(label: str, low, high, moved_to=None) -> dict:
    """One object of TaskRecognition numbers (as grounding/task.py builds it); ``moved_to`` shifts its last box."""
    shift = np.zeros(3) if moved_to is None else np.asarray(moved_to, float)
    low, high = np.asarray(low, float), np.asarray(high, float)
    return {"label": label, "first_min": low.tolist(), "first_max": high.tolist(),
            "first_centre": ((low + high) / 2).tolist(), "last_min": (low + shift).tolist(),
            "last_max": (high + shift).tolist(), "last_centre": ((low + high) / 2 + shift).tolist(),
            "moved_m": float(np.linalg.norm(shift))}


def carry_keypoints(start, goal, carry_z) -> list[list[float]]:
    points = [start, [start[0], start[1], carry_z], [goal[0], goal[1], carry_z], goal]
    return [list(map(float, p)) + IDENTITY_Q for p in points]


TASK = q.TaskRecognition(numbers={"objects": [
    box_object("block", [0.375, 0.075, 0.0], [0.425, 0.125, 0.05], moved_to=[0.2, -0.1, 0.02]),
    box_object("plate", [0.50, -0.10, 0.0], [0.70, 0.10, 0.02])]})
KEYPOINTS = carry_keypoints([0.15, 0.1, 0.015], [0.0, 0.0, 0.035], 0.135)
SUBTASK = q.SubtaskRecognition(numbers={"hand": "gripper", "motion": motion_features(KEYPOINTS).as_dict(),
                                        "end_distances": {"plate": 0.001, "cabinet": 0.3},
                                        "moved_away_from_master": True},
                               start_frame=3, end_frame=30, slave="block")
GROUPING = q.GraspGrouping(numbers={"features": [[0.0] * 12, [0.01] * 12, [1.0] * 12]}, object="block")
DEMO = {"keypoints": KEYPOINTS, "slave_extents": [0.05] * 3, "master_extents": [0.3, 0.2, 0.02]}
MANIPULATION = q.ManipulationConstraint(numbers={"demos": [DEMO]}, description="put the block on the plate",
                                        master="plate", slave="block")
GRASP_STEP = {"description": "grasp the block", "phase": "grasp", "master": "block", "slave": "gripper",
              "knowledge_key": "grasp the block"}
PUT_STEP = {"description": "put the block on the plate", "phase": "manipulation", "master": "plate",
            "slave": "block", "knowledge_key": "put the block on the plate"}
PLAN = q.HighLevelPlan(numbers={"candidates": [{"task": "put the block on the plate", "similarity": 0.9,
                                                "objects": ["block", "plate"], "steps": [GRASP_STEP, PUT_STEP]}]},
                       instruction="put the block on the plate", scene_objects=["block", "plate"])
REGION = {"position_low": [-0.1, -0.1, 0.5], "position_high": [0.1, 0.1, 0.7], "approach": [0.0, 0.0, -1.0],
          "cone_deg": 5.0, "closing_axis": [0.0, 1.0, 0.0], "width_low": 0.048, "width_high": 0.05, "support": 3}
GRASP_ADAPTATION = q.GraspAdaptation(numbers={"region": REGION, "region_extents": [0.05] * 3,
                                              "new_extents": [0.08] * 3, "grid": [3, 3],
                                              "cell_hits": {"top": {"B2": 3}, "side": {"A2": 3}}}, object="block")
CARRY_PARAMETERS = fit_family("lift_carry_place", [DEMO])
MANIPULATION_ADAPTATION = q.ManipulationAdaptation(numbers={
    "family": "lift_carry_place", "parameters": CARRY_PARAMETERS, "demonstrated": KEYPOINTS, "adapted": KEYPOINTS,
    "master_extents": [0.3, 0.2, 0.02], "slave_extents": [0.05] * 3}, master="plate", slave="block")
FAILURE = q.FailureReasoning(numbers={"failure_reason": "grasp closed on nothing", "gripper_width_m": 0.0})

ALL_QUERIES = [TASK, SUBTASK, GROUPING, MANIPULATION, PLAN, GRASP_ADAPTATION, MANIPULATION_ADAPTATION, FAILURE]


def subtask(description="grasp the block", phase="grasp", master="block", slave="gripper") -> dict:
    return {"description": description, "phase": phase, "master": master, "slave": slave}


def plan_step(**changes) -> dict:
    return {**PUT_STEP, **changes}


def adapted_region(**changes) -> dict:
    return {**REGION, **changes}


GOOD_CODE = trajectory_code("lift_carry_place", CARRY_PARAMETERS)

NONSENSE = [
    (TASK, {"instruction": "put the mug on the plate", "objects": [{"name": "mug"}, {"name": "plate"}]},
     r"\['mug'\] that were not detected"),
    (SUBTASK, {"subtasks": [subtask(phase="manipulation", master="plate", slave="block"), subtask()]},
     "exactly one grasp then one manipulation"),
    (SUBTASK, {"subtasks": [subtask(), subtask()]}, "exactly one grasp then one manipulation"),
    (SUBTASK, {"subtasks": [subtask()]}, "exactly one grasp then one manipulation"),
    (SUBTASK, {"subtasks": [subtask(), subtask("put it on the table", "manipulation", "table", "block")]},
     r"\['table'\] not in this segment"),
    (GROUPING, {"groups": [[0, 3]], "semantic": "s"}, r"indices \[3\] outside the 3 grasps"),
    (GROUPING, {"groups": [[0, -1]], "semantic": "s"}, r"indices \[-1\] outside"),
    (GROUPING, {"groups": [[0, 1], [1, 2]], "semantic": "s"}, r"grasps \[1\] in two groups"),
    (GROUPING, {"groups": [], "semantic": "s"}, "at least one group"),
    (GROUPING, {"groups": [[0], []], "semantic": "s"}, "no empty group"),
    (MANIPULATION, {"semantic": "s", "family": "spiral", "parameters": {}, "code": GOOD_CODE},
     "unknown trajectory family 'spiral'"),
    (MANIPULATION, {"semantic": "s", "family": "lift_carry_place", "parameters": {},
                    "code": "import os\n" + GOOD_CODE}, "would be refused by the sandbox"),
    (MANIPULATION, {"semantic": "s", "family": "lift_carry_place", "parameters": {},
                    "code": "def estimate_parameters(props):\n    return {}\n"}, "generate_trajectory"),
    (PLAN, {"steps": [plan_step(knowledge_key="stack the cups")], "object_mapping": {}},
     "uses knowledge 'stack the cups'"),
    (PLAN, {"steps": [plan_step(master="table")], "object_mapping": {}}, r"names \['table'\]"),
    (PLAN, {"steps": [plan_step(slave="gripper")], "object_mapping": {}}, r"names \['gripper'\]"),
    (GRASP_ADAPTATION, {"selected_cells": {"top": ["Z9"]}, "region": REGION, "semantic": "s", "converged": True},
     "'Z9' is off the 3 x 3 grid"),
    (GRASP_ADAPTATION, {"selected_cells": {"front": ["A1"]}, "region": REGION, "semantic": "s", "converged": True},
     "unknown view 'front'"),
    (GRASP_ADAPTATION, {"selected_cells": {"top": []}, "region": REGION, "semantic": "s", "converged": True},
     "selects no grid cell"),
    (GRASP_ADAPTATION, {"selected_cells": {"top": ["B2"]}, "region": adapted_region(position_low=[0.2, -0.1, 0.5]),
                        "semantic": "s", "converged": True}, "position box is inverted"),
    (GRASP_ADAPTATION, {"selected_cells": {"top": ["B2"]}, "region": adapted_region(width_low=0.09),
                        "semantic": "s", "converged": True}, "width range is inverted"),
    (MANIPULATION_ADAPTATION, {"parameters": {"goal": [0, 0]}, "semantic": "s", "discrepancy_m": 0.0,
                               "converged": True}, "differ from the family's"),
    (MANIPULATION_ADAPTATION, {"parameters": CARRY_PARAMETERS, "semantic": "s", "discrepancy_m": float("inf"),
                               "converged": False}, "finite"),
    (FAILURE, {"diagnosis": "d", "change": "shrink_grasp_region", "parameters": {"scale": -0.5}},
     "scale must be positive"),
    (FAILURE, {"diagnosis": "d", "change": "raise_lift", "parameters": {"delta_m": "a bit"}},
     "'delta_m' must be a finite number"),
]


@pytest.mark.parametrize("query, answer, message", NONSENSE)
def test_check_rejects_schema_valid_nonsense(query, answer, message):
    parsed = query.Answer.model_validate(answer)          # schema-valid ...
    with pytest.raises(ValueError, match=message):        # ... but contradicting the query's numbers
        query.check(parsed)


@pytest.mark.parametrize("query", ALL_QUERIES, ids=lambda query: type(query).__name__)
def test_geometric_answers_pass_their_checks(reasoner, query):
    answer = reasoner.answer(query)                       # answer() checks too; check again explicitly
    assert isinstance(answer, query.Answer)
    query.check(answer)


def test_a_grasp_step_may_name_the_demonstrated_hand(reasoner):
    answer = q.HighLevelPlanAnswer.model_validate({"steps": [GRASP_STEP, PUT_STEP], "object_mapping": {}})
    PLAN.check(answer)
    with pytest.raises(ValueError, match=r"names \['gripper'\]"):     # but not the manipulation step
        PLAN.check(q.HighLevelPlanAnswer.model_validate({"steps": [plan_step(slave="gripper")],
                                                         "object_mapping": {}}))


def test_the_geometric_backend_raises_when_its_own_answer_fails_the_check(reasoner):
    # the plan query's candidates hold no steps of the scene's objects: the mapped step names a missing one
    query = q.HighLevelPlan(numbers=PLAN.numbers, instruction="put the block on the plate", scene_objects=[])
    with pytest.raises(ValueError, match="not among the scene objects"):
        reasoner.answer(query)


def test_failure_changes_form_a_closed_set():
    assert "give_up" in q.CHANGES and len(set(q.CHANGES)) == len(q.CHANGES)
    with pytest.raises(ValueError):
        q.FailureReasoningAnswer.model_validate({"diagnosis": "d", "change": "try harder"})


@pytest.mark.parametrize("query, expected", [
    (GRASP_ADAPTATION, ['"block"', "3 rows", "3 columns", '"cell_hits"']),
    (MANIPULATION_ADAPTATION, ['"block"', '"plate"', "lift_carry_place parameters", '"demonstrated"']),
    (FAILURE, ["grasp closed on nothing", "resample_grasp", "give_up"]),
])
def test_new_prompts_render_their_fields(query, expected):
    prompt = query.prompt()
    for text in expected:
        assert text in prompt
    assert not re.search(r"\{[a-z_]+\}", prompt)


def test_editing_a_prompt_template_changes_its_version(monkeypatch):
    before = q.TaskRecognition.template_version()
    assert before.startswith("task_recognition.v1-")
    monkeypatch.setattr(q, "template_text", lambda name: "an edited prompt {numbers}")
    assert q.TaskRecognition.template_version() != before


def test_prompt_numbers_are_rounded_so_float_noise_keeps_the_same_text():
    a = q.TaskRecognition(numbers={"objects": [{"label": "block", "moved_m": 0.1234567890123}]})
    b = q.TaskRecognition(numbers={"objects": [{"label": "block", "moved_m": 0.1234567890124}]})
    assert a.prompt() == b.prompt() and "0.123457" in a.prompt()
