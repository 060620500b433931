"""Grounding-accuracy measures on hand-made inputs, and one tiny recorded demo end to end."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation

from vlmimic_pipeline.evaluation.grounding_accuracy import (
    grounding_accuracy, instruction_matches, pose_errors, segment_scores, summary)
from vlmimic_pipeline.grounding.observation import PerceptionConfig

MAPPING = {"red_box": "block", "blue_disc": "plate", "tan_panel": "drawer", "gripper": "gripper"}


@pytest.mark.parametrize("instruction, expected, ok", [
    ("put the red_box on the blue_disc", "put the red block on the plate", True),
    ("put the block on the plate", "put the red block on the plate", False),     # names not in the mapping
    ("open the tan_panel", "open the drawer", True),
    ("close the tan_panel", "open the drawer", False),                           # wrong verb
    ("put the blue_disc on the red_box", "put the red block on the plate", True),  # order is not checked
    ("move the gripper", "put the red block on the plate", False),
    ("", "open the drawer", False),
])
def test_instruction_matches(instruction, expected, ok):
    assert instruction_matches(instruction, expected, MAPPING) is ok


def _track_rows(poses, label="red_box"):
    return [{"subtask": 1, "object": label, "frame": i, "xyz": list(p[:3]), "quat_xyzw": list(p[3:])}
            for i, p in enumerate(poses)]


def test_pose_errors_ignore_a_fixed_frame_offset_and_measure_drift():
    truth = [[0.5 + 0.01 * i, 0.0, 0.02, 0, 0, 0, 1] for i in range(5)]
    offset = np.array([0.01, -0.02, 0.0])                       # another origin convention
    drift = [0, 0, 0, 0.003, 0.006]
    estimated = [[t[0] + offset[0] + d, t[1] + offset[1], t[2], 0, 0, 0, 1] for t, d in zip(truth, drift)]
    table = pd.DataFrame(_track_rows(estimated))
    translation, rotation = pose_errors(table, {"objects": [{"name": "block", "poses": truth}]}, MAPPING)
    assert translation == pytest.approx(drift[1:], abs=1e-9)
    assert rotation == pytest.approx([0, 0, 0, 0], abs=1e-6)


def test_pose_errors_measure_rotation():
    q = Rotation.from_euler("z", 10, degrees=True).as_quat()
    truth = [[0.5, 0, 0.02, 0, 0, 0, 1]] * 2
    estimated = [[0.5, 0, 0.02, 0, 0, 0, 1], [0.5, 0, 0.02, *q]]
    table = pd.DataFrame(_track_rows(estimated))
    _, rotation = pose_errors(table, {"objects": [{"name": "block", "poses": truth}]}, MAPPING)
    assert rotation == pytest.approx([10.0], abs=1e-6)


def test_summary_weights_by_segments():
    table = pd.DataFrame([
        {"segments": 2, "boundary_within_2": 1.0, "phase_accuracy": 1.0, "master_slave_accuracy": 0.5,
         "instruction_ok": True, "object_translation_m": 0.004, "object_rotation_deg": 1.0,
         "gripper_translation_m": 0.0, "gripper_rotation_deg": 0.0, "error": ""},
        {"segments": 4, "boundary_within_2": 0.25, "phase_accuracy": 1.0, "master_slave_accuracy": 1.0,
         "instruction_ok": False, "object_translation_m": np.nan, "object_rotation_deg": np.nan,
         "gripper_translation_m": 0.0, "gripper_rotation_deg": 0.0, "error": "ValueError: x"}])
    figures = summary(table)
    assert figures["boundary_within_2"] == pytest.approx(0.5)
    assert figures["master_slave_accuracy"] == pytest.approx(5 / 6)
    assert figures["instruction_accuracy"] == 0.5
    assert figures["object_translation_m"] == pytest.approx(0.004)
    assert figures["failures"] == 1


def test_pixel_segmenter_on_a_tiny_demo_names_objects_by_pixels(tiny_demos):
    result = grounding_accuracy(tiny_demos["put_block_on_plate"], PerceptionConfig(segmenter="pixels"))
    assert result.error == ""
    assert result.perception == "privileged"            # the hand pose is still the recorded channel
    assert result.label_map.get("red_box") == "block"
    assert result.label_map.get("blue_disc") == "plate"
    assert result.instruction == "put the red_box on the blue_disc" and result.instruction_ok
    assert result.master_slave_accuracy == 1.0


@pytest.mark.parametrize("instruction, involved, ok", [
    ("open the tan_panel of the brown_box", {"drawer", "cabinet"}, True),     # the truth's segments name the cabinet
    ("open the tan_panel of the brown_box", {"drawer"}, False),
    ("open the tan_panel of the brown_box", set(), False),
])
def test_instruction_may_name_objects_the_truths_segments_involve(instruction, involved, ok):
    mapping = {"tan_panel": "drawer", "brown_box": "cabinet"}
    assert instruction_matches(instruction, "open the drawer", mapping, involved) is ok


def _subtasks(rows) -> pd.DataFrame:
    return pd.DataFrame([{"subtask": i, "start_frame": a, "end_frame": b, "phase": phase, "master": master,
                          "slave": slave} for i, (a, b, phase, master, slave) in enumerate(rows)],
                        columns=["subtask", "start_frame", "end_frame", "phase", "master", "slave"])


LIFT = [{"start_frame": 0, "end_frame": 27, "phase": "grasp", "master": "cup", "slave": "gripper"},
        {"start_frame": 27, "end_frame": 54, "phase": "manipulation", "master": None, "slave": "cup"}]


@pytest.mark.parametrize("rows, expected, scores", [
    # a cup lifted off the support: the truth names no master there
    ([(0, 26, "grasp", "cup", "gripper"), (26, 54, "manipulation", "table", "cup")], LIFT, (1.0, 1.0, 1.0)),
    ([(0, 26, "grasp", "cup", "gripper"), (26, 60, "manipulation", "plate", "cup")], LIFT, (0.5, 1.0, 0.5)),
    ([(0, 26, "grasp", "cup", "gripper")], LIFT, (0.5, 0.5, 0.5)),                 # a segment missed
    ([], [], (1.0, 1.0, 1.0)),                          # a reach: no segment in the truth, none found
    ([(3, 9, "grasp", "cup", "gripper")], [], (0.0, 0.0, 0.0)),     # ... one found where there is none
])
def test_segment_scores(rows, expected, scores):
    mapping = {"cup": "cup", "plate": "plate", "gripper": "gripper", "table": None}
    assert segment_scores(_subtasks(rows), expected, mapping) == pytest.approx(scores)
