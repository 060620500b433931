"""Hierarchical constraints from synthetic demonstrations, answered by the geometric reasoner."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vlmimic_pipeline.geometry import make_matrix
from vlmimic_pipeline.reasoning.protocol import make_reasoner
from vlmimic_pipeline.skills import families
from vlmimic_pipeline.skills.constraints import (
    GraspConstraint, GraspDemo, ManipulationConstraintRecord, ManipulationDemo, learn_grasp_constraint,
    learn_grasp_constraints, learn_manipulation_constraint, learn_manipulation_constraints, reproduction_errors)

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
IDENTITY_Q = [0.0, 0.0, 0.0, 1.0]


@pytest.fixture(scope="module")
def reasoner():
    return make_reasoner("geometric")


def along_polyline(corners, count: int) -> list[list[float]]:
    """``count`` keypoints evenly spaced along a polyline, identity orientation (as a demo records)."""
    corners = np.asarray(corners, float)
    at = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(corners, axis=0), axis=1))])
    targets = np.linspace(0.0, at[-1], count)
    points = np.stack([np.interp(targets, at, corners[:, i]) for i in range(3)], axis=1)
    return [p.tolist() + IDENTITY_Q for p in points]


def carry_demo(master, slave, start_xy, goal_normalised=(0.2, -0.1), lift=0.10, source="v") -> ManipulationDemo:
    """The slave carried from the table onto the master's top, in the master frame."""
    start = [*start_xy, -master[2] / 2 + slave[2] / 2]
    goal = [goal_normalised[0] * master[0] / 2, goal_normalised[1] * master[1] / 2, master[2] / 2 + slave[2] / 2]
    carry_z = goal[2] + lift
    corners = [start, [start[0], start[1], carry_z], [goal[0], goal[1], carry_z], goal]
    return ManipulationDemo(along_polyline(corners, 10), list(slave), list(master), source)


CARRY_DEMOS = [carry_demo([0.20, 0.20, 0.02], [0.05, 0.05, 0.05], (0.15, 0.10), source="video_a"),
               carry_demo([0.30, 0.30, 0.04], [0.06, 0.06, 0.06], (0.20, -0.15), source="video_b")]


def test_learn_manipulation_constraint_from_two_carry_demos(reasoner):
    record, picture = learn_manipulation_constraint("block", "plate", "put the block on the plate",
                                                    CARRY_DEMOS, reasoner)
    assert record.family == "lift_carry_place"
    assert record.parameters["goal_xy_normalised"] == pytest.approx([0.2, -0.1], abs=1e-4)
    assert record.parameters["place_clearance_m"] == pytest.approx(0.0, abs=1e-4)
    assert record.parameters["lift_m"] == pytest.approx(0.10, abs=1e-4)
    # the same path, sampled at 24 poses instead of the demo's 10: gaps under half a sample spacing
    assert record.reproduction_error_m < 1e-6 and record.path_deviation_m < 0.006
    assert (record.slave, record.master, record.description) == ("block", "plate", "put the block on the plate")
    assert record.semantic.startswith("lift the block about 10 cm clear")
    assert "def generate_trajectory" in record.code
    assert record.demos == CARRY_DEMOS
    assert picture.startswith(PNG_MAGIC)


def test_learn_manipulation_constraint_of_a_pull(reasoner):
    demos = [ManipulationDemo(along_polyline([[0.0, 0.0, 0.05], [-depth / 2, 0.0, 0.05]], families.TRAJECTORY_POSES),
                              [0.26, 0.3, 0.1], [depth, 0.4, 0.2], f"pull_{depth}") for depth in (0.3, 0.4)]
    record, _ = learn_manipulation_constraint("drawer", "cabinet", "open the drawer", demos, reasoner)
    assert record.family == "prismatic"
    assert record.parameters["direction"] == pytest.approx([-1.0, 0.0, 0.0])
    assert record.parameters["distance_ratio"] == pytest.approx(0.5)
    # sampled at the code's own pose count, a straight pull is reproduced exactly
    assert record.reproduction_error_m < 1e-6 and record.path_deviation_m < 1e-6


def test_reproduction_error_grows_when_the_code_does_not_fit(reasoner):
    pull_code = families.trajectory_code("prismatic", {"direction": [1.0, 0.0, 0.0], "distance_ratio": 0.5})
    end_error, deviation = reproduction_errors(pull_code, CARRY_DEMOS)
    assert end_error > 0.05 and deviation > 0.02


def test_manipulation_record_round_trips_through_a_dict(reasoner):
    record, _ = learn_manipulation_constraint("block", "plate", "put the block on the plate", CARRY_DEMOS[:1],
                                              reasoner)
    doc = record.as_dict()
    assert isinstance(doc["demos"][0], dict)
    assert ManipulationConstraintRecord.from_dict(doc) == record


# ---- grasps ------------------------------------------------------------------------------------
FROM_ABOVE = Rotation.from_euler("x", 180, degrees=True)
FROM_FRONT = Rotation.from_euler("y", -90, degrees=True)


def grasp(rotation: Rotation, position, extents, width: float, source: str) -> GraspDemo:
    return GraspDemo(make_matrix(rotation.as_matrix(), position).tolist(), list(extents), width, source)


GRASP_DEMOS = [
    grasp(FROM_FRONT, [0.03, 0.0, 0.0], [0.06, 0.05, 0.05], 0.05, "a"),
    grasp(FROM_ABOVE, [0.0, 0.0, 0.02], [0.05, 0.05, 0.05], 0.045, "b"),
    grasp(Rotation.from_euler("x", 5, degrees=True) * FROM_ABOVE, [0.004, 0.0, 0.032], [0.06, 0.06, 0.08], 0.055, "c"),
    grasp(FROM_ABOVE, [-0.002, 0.002, 0.021], [0.05, 0.05, 0.05], 0.046, "d"),
]


def test_learn_grasp_constraint_fits_the_largest_group(reasoner):
    constraint, picture = learn_grasp_constraint("block", "grasp the block", GRASP_DEMOS, reasoner)
    assert constraint.groups == [[1, 2, 3], [0]]
    assert constraint.region.support == 3
    assert (constraint.region.width_low, constraint.region.width_high) == (0.045, 0.055)
    assert np.asarray(constraint.region.approach) @ [0, 0, -1] > 0.99
    assert constraint.semantic.startswith("grasp the block from above")
    # each grasp of the main group, on its own object size, lies inside the normalised region
    for index in constraint.groups[0]:
        demo = GRASP_DEMOS[index]
        assert constraint.region.contains(np.asarray(demo.T_object_tcp), demo.extents)
    assert not constraint.region.contains(np.asarray(GRASP_DEMOS[0].T_object_tcp), GRASP_DEMOS[0].extents)
    assert picture.startswith(PNG_MAGIC)


def test_grasp_constraint_round_trips_through_a_dict(reasoner):
    constraint, _ = learn_grasp_constraint("block", "grasp the block", GRASP_DEMOS, reasoner)
    assert GraspConstraint.from_dict(constraint.as_dict()) == constraint


# ---- batches over many videos ------------------------------------------------------------------
def test_learn_manipulation_constraints_groups_demos_by_subtask(reasoner):
    pull = ManipulationDemo(along_polyline([[0.0, 0.0, 0.05], [-0.15, 0.0, 0.05]], 8), [0.26, 0.3, 0.1],
                            [0.3, 0.4, 0.2], "video_c")
    items = [("drawer", "cabinet", "open the drawer", pull),
             ("block", "plate", "put the block on the plate", CARRY_DEMOS[0]),
             ("block", "plate", "put the block on the plate", CARRY_DEMOS[1])]
    records = [record for record, _ in learn_manipulation_constraints(items, reasoner)]
    assert [(r.slave, r.master, r.family, len(r.demos)) for r in records] == [
        ("block", "plate", "lift_carry_place", 2), ("drawer", "cabinet", "prismatic", 1)]


def test_learn_grasp_constraints_groups_demos_by_object_and_description(reasoner):
    items = [("block", "grasp the block", demo) for demo in GRASP_DEMOS] + \
        [("cube", "grasp the cube", GRASP_DEMOS[1])]
    constraints = [constraint for constraint, _ in learn_grasp_constraints(items, reasoner)]
    assert [(c.object, c.region.support, len(c.demos)) for c in constraints] == [("block", 3, 4), ("cube", 1, 1)]


@pytest.mark.parametrize("touches, expected", [([True, True, False], True), ([False, True, False], False)])
def test_a_grasp_constraint_is_a_touch_when_most_of_its_group_touched(reasoner, touches, expected):
    from dataclasses import replace

    demos = [replace(grasp(FROM_ABOVE, [0.0, 0.0, 0.03 + 0.001 * i], [0.05] * 3, 0.0, f"v{i}"), touch=t)
             for i, t in enumerate(touches)]
    constraint, _ = learn_grasp_constraint("button", "touch the button", demos, reasoner)
    assert constraint.touch is expected
    assert GraspConstraint.from_dict(constraint.as_dict()).touch is expected


def test_grasp_demos_carry_the_touch_column_and_default_to_a_grasp():
    import pandas as pd

    from vlmimic_pipeline.skills.constraints import grasp_demos

    row = {"subtask": 1, "grasp_subtask": 0, "slave": "button", "grasp_xyz": [0.0, 0.0, 0.03],
           "grasp_quat_xyzw": [1.0, 0.0, 0.0, 0.0], "grasp_width_m": 0.0, "slave_extents": [0.03, 0.03, 0.02]}
    subtasks = pd.DataFrame({"subtask": [0], "description": ["touch the button"]})
    touched = grasp_demos(pd.DataFrame([{**row, "touch": True}]), subtasks, "v")
    older = grasp_demos(pd.DataFrame([row]), subtasks, "v")        # tables written before the column
    assert touched[0][2].touch is True and older[0][2].touch is False


SLIVER = [0.013, 0.041, 0.015]     # a strip of the board the knife hid, grounded as the master


@pytest.mark.parametrize("outliers", [0, 1, 2])
def test_a_manipulation_is_learned_from_the_demos_that_moved_one_pair(reasoner, outliers):
    # plates of two sizes are one pair demonstrated twice; a master 20 times smaller is another object
    board = [carry_demo([0.32, 0.18, 0.014], [0.25, 0.035, 0.02], (0.0, 0.3), goal_normalised=(0.0, 0.0),
                        source=f"video_{i}") for i in range(3)]
    wrong = [carry_demo(SLIVER, [0.25, 0.035, 0.02], (0.0, 0.3), goal_normalised=(-26.0, 0.0), source=f"sliver_{i}")
             for i in range(outliers)]
    record, _ = learn_manipulation_constraint("knife", "board", "put the knife on the board", [*wrong, *board],
                                              reasoner)
    assert record.demos == board
    assert record.parameters["goal_xy_normalised"] == pytest.approx([0.0, 0.0], abs=1e-3)
