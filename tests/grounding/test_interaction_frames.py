"""The frames a slave-in-master trajectory is measured in: the held slave with the hand, the master as
it stood, and the neighbour a slave hidden after its release was left with."""

from __future__ import annotations

import numpy as np
import pandas as pd

from vlmimic_pipeline.geometry import make_matrix, matrix_to_pose
from vlmimic_pipeline.grounding.interactions import InteractionConfig, extract_interactions
from vlmimic_pipeline.grounding.observation import VideoObservation
from vlmimic_pipeline.grounding.subtasks import SUBTASK_COLUMNS, segment_numbers
from vlmimic_pipeline.perception.segmentation import FrameObservation

EDGE = 0.045
FRAMES, GRASP, RELEASE = 10, 2, 8


def _cube(centre) -> np.ndarray:
    """Points on the five faces of an upright 4.5 cm cube a camera above would see."""
    ticks = np.linspace(-EDGE / 2, EDGE / 2, 7)
    a, b = (g.ravel() for g in np.meshgrid(ticks, ticks))
    side = np.full_like(a, EDGE / 2)
    faces = [np.c_[a, b, side], np.c_[side, a, b], np.c_[-side, a, b], np.c_[a, side, b], np.c_[a, -side, b]]
    return np.unique(np.vstack(faces).round(5), axis=0) + np.asarray(centre, float)


def _stacking(master_cut_late: bool, slave_drift_m: float, slave_hidden_after_release: bool = False):
    """A block carried from the table onto a resting base: the hand lifts it and sets it on top."""
    base = np.array([0.5, 0.0, EDGE / 2])
    start, goal = np.array([0.3, 0.2, EDGE / 2]), base + [0.0, 0.0, EDGE]
    path = [start] * (GRASP + 1) + [start + (goal - start) * k / (RELEASE - GRASP)
                                     for k in range(1, RELEASE - GRASP + 1)] + [goal] * (FRAMES - RELEASE - 1)
    frames, hands = [], []
    for i, centre in enumerate(path):
        top_points = _cube(centre + ([slave_drift_m * (i - GRASP) / (RELEASE - GRASP), 0, 0] if i > GRASP else 0))
        base_points = _cube(base)
        if master_cut_late and i >= RELEASE - 2:      # covered by the hand and the block set on it
            base_points = base_points[base_points[:, 0] > base[0] + 0.01]
        points = {"base": base_points, "top": top_points}
        if slave_hidden_after_release and i > RELEASE:
            del points["top"]
        frames.append(FrameObservation(i, points, {k: len(v) for k, v in points.items()}))
        hands.append(matrix_to_pose(make_matrix(np.diag([1.0, -1.0, -1.0]), centre + [0, 0, 0.01])))
    observation = VideoObservation(frames, hands, [0.08] * GRASP + [EDGE] * (RELEASE - GRASP) + [0.08] * (FRAMES - RELEASE),
                                   np.arange(FRAMES, dtype=np.int64), {}, privileged=True)
    subtasks = pd.DataFrame([[0, 0, "grasp the top", "grasp", "top", "gripper", 0, GRASP, False],
                             [1, 0, "put the top on the base", "manipulation", "base", "top", GRASP, RELEASE, False]],
                            columns=SUBTASK_COLUMNS)
    return observation, subtasks


def test_the_master_keeps_the_frame_it_stood_in_when_later_covered():
    observation, subtasks = _stacking(master_cut_late=True, slave_drift_m=0.0)
    (interaction,) = extract_interactions(observation, subtasks, InteractionConfig()).interactions
    # set squarely on top: 4.5 cm above the base's centre, whatever the base's late views show
    np.testing.assert_allclose(interaction.keypoints[-1][:3], [0.0, 0.0, EDGE], atol=2e-3)


def test_the_held_slave_moves_with_the_hand_not_its_drifting_view():
    observation, subtasks = _stacking(master_cut_late=False, slave_drift_m=0.02)
    (interaction,) = extract_interactions(observation, subtasks, InteractionConfig()).interactions
    np.testing.assert_allclose(interaction.keypoints[-1][:3], [0.0, 0.0, EDGE], atol=2e-3)


def test_a_slave_hidden_after_its_release_has_the_neighbour_it_was_last_seen_with():
    observation, _ = _stacking(master_cut_late=False, slave_drift_m=0.0, slave_hidden_after_release=True)
    numbers = segment_numbers(observation, GRASP, RELEASE + 1, "top")
    assert set(numbers["end_distances"]) == {"base"}
