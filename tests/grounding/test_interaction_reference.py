"""Which frame an object's model is taken from, when pixel tracks leave it hidden."""

from __future__ import annotations

import numpy as np
import pytest

from vlmimic_pipeline.grounding.interactions import _reference_frame
from vlmimic_pipeline.grounding.observation import VideoObservation
from vlmimic_pipeline.perception.segmentation import FrameObservation


def _observation(pixel_counts: list[int]) -> VideoObservation:
    frames = [FrameObservation(i, {"lid": np.zeros((n, 3))} if n else {}, {"lid": n} if n else {})
              for i, n in enumerate(pixel_counts)]
    return VideoObservation(frames, [None] * len(frames), [None] * len(frames),
                            np.arange(len(frames), dtype=np.int64), {}, privileged=False)


@pytest.mark.parametrize("counts, start, end, expected", [
    ([50, 90, 70, 0, 0], 0, 2, 1),       # least occluded in the window
    ([50, 80, 0, 0, 0], 2, 4, 1),        # hidden in the window: the last earlier sighting
    ([50, 80, 6, 3, 0], 2, 4, 1),        # a few points peeking between the fingers are too few for a box
])
def test_reference_frame(counts, start, end, expected):
    assert _reference_frame(_observation(counts), "lid", start, end) == expected


@pytest.mark.parametrize("counts", [[0, 0, 0, 40], [0, 5, 0, 40]])
def test_an_object_never_seen_before_its_grasp_is_refused_with_its_name(counts):
    with pytest.raises(ValueError, match="'lid'"):
        _reference_frame(_observation(counts), "lid", 1, 2)


def test_a_slave_first_seen_in_the_hand_is_tracked_from_then_and_moved_back_with_the_hand():
    # a small toy hidden by the fingers until lifted: seen from frame 5, grasped at frame 2; before it is
    # seen it moved with the hand (a rigid grasp), so its pose at the grasp is the hand's motion undone
    import pandas as pd

    from vlmimic_pipeline.grounding.interactions import InteractionConfig, extract_interactions

    rng = np.random.default_rng(0)
    toy = rng.uniform(-0.02, 0.02, (200, 3))
    drawer = rng.uniform([-0.3, 0.2, 0.0], [0.0, 0.5, 0.2], (600, 3))
    frames, hands = [], []
    for i in range(10):
        lift = 0.02 * max(i - 2, 0)
        hand = np.array([0.4, 0.0, 0.1 + lift, 0, 0, 0, 1.0])
        points = {"drawer": drawer}
        if i >= 5:
            points["toy"] = toy + [0.4, 0.0, 0.05 + lift]
        frames.append(FrameObservation(i, points, {k: len(v) for k, v in points.items()}))
        hands.append(hand)
    observation = VideoObservation(frames, hands, [0.01] * 10, np.arange(10, dtype=np.int64), {}, privileged=False)
    subtasks = pd.DataFrame([
        {"subtask": 0, "segment": 0, "description": "grasp the toy", "phase": "grasp", "master": "toy",
         "slave": "gripper", "start_frame": 0, "end_frame": 2},
        {"subtask": 1, "segment": 0, "description": "put the toy in the drawer", "phase": "manipulation",
         "master": "drawer", "slave": "toy", "start_frame": 2, "end_frame": 9}])
    result = extract_interactions(observation, subtasks, InteractionConfig())
    interaction = result.interactions[0]
    np.testing.assert_allclose(interaction.slave_props.T_world_object[:3, 3], [0.4, 0.0, 0.05], atol=2e-3)
    np.testing.assert_allclose(interaction.T_slave_tcp[:3, 3], [0.0, 0.0, 0.05], atol=2e-3)
    toy_rows = result.pose_tracks[result.pose_tracks["object"] == "toy"]
    assert toy_rows["frame"].min() == 2


def _box_points(centre, half) -> np.ndarray:
    """Points on the faces of an axis-aligned box, 5 mm apart."""
    ticks = [np.arange(-h, h + 1e-9, 0.005) for h in half]
    out = []
    for axis in range(3):
        others = [a for a in range(3) if a != axis]
        grid = np.stack(np.meshgrid(ticks[others[0]], ticks[others[1]]), axis=-1).reshape(-1, 2)
        for sign in (-1, 1):
            face = np.zeros((len(grid), 3))
            face[:, others] = grid
            face[:, axis] = sign * half[axis]
            out.append(face)
    return np.vstack(out) + np.asarray(centre)


@pytest.mark.parametrize("touch", [False, True])
def test_a_held_object_whose_fit_slides_away_moves_with_the_hand(touch):
    """A cube is lifted 1 cm per frame from frame 2; in frames 5-6 its points show it 4 cm aside of the
    hand that holds it (as ICP of a tilted cup slides). Held, it is where the grasp holds it; touched,
    it is where it is seen."""
    import pandas as pd

    from vlmimic_pipeline.grounding.interactions import InteractionConfig, extract_interactions

    frames, hands = [], []
    plate = _box_points([0.7, 0.0, 0.005], [0.08, 0.08, 0.005])
    for i in range(10):
        centre = np.array([0.5, 0.0, 0.02 + 0.01 * max(0, i - 2)])
        seen = centre + ([0.04, 0.0, 0.0] if i in (5, 6) else 0.0)
        cube = _box_points(seen, [0.02, 0.02, 0.02])
        frames.append(FrameObservation(i, {"cube": cube, "plate": plate}, {"cube": len(cube), "plate": len(plate)}))
        hands.append(np.array([*centre, 1.0, 0.0, 0.0, 0.0]))
    observation = VideoObservation(frames, hands, [0.04] * 10, np.arange(10, dtype=np.int64) * 66_666_667,
                                   {1: "cube", 2: "plate"}, privileged=True)
    subtasks = pd.DataFrame([
        {"subtask": 0, "segment": 0, "description": "grasp the cube", "phase": "grasp", "master": "cube",
         "slave": "gripper", "start_frame": 0, "end_frame": 2, "touch": touch},
        {"subtask": 1, "segment": 0, "description": "put the cube on the plate", "phase": "manipulation",
         "master": "plate", "slave": "cube", "start_frame": 2, "end_frame": 9, "touch": touch}])
    interaction = extract_interactions(observation, subtasks, InteractionConfig()).interactions[0]
    assert interaction.touch is touch
    sideways = np.abs(np.asarray(interaction.keypoints)[:, :2] - np.asarray(interaction.keypoints)[0, :2]).max()
    if touch:
        assert sideways > 0.02          # a touched object is not carried by the hand: as seen
    else:
        assert sideways < 0.005


def _press_observation(hidden_from: int) -> tuple[VideoObservation, list[np.ndarray]]:
    """A button cap (2 cm, top at z 0.02) seen until ``hidden_from``, then behind the fingertips: the hand
    comes down from 6 cm above it to the cap's top (frame 4), presses it 1 cm (frames 5-6) and lifts off."""
    cap = np.random.default_rng(1).uniform([-0.01, -0.01, 0.0], [0.01, 0.01, 0.02], (100, 3))
    hand_z = [0.08, 0.06, 0.04, 0.025, 0.02, 0.015, 0.01, 0.01, 0.03, 0.06]
    frames, hands = [], []
    for i, z in enumerate(hand_z):
        # the fingertips' points (no gripper model): what touches the cap
        points = {"gripper": np.array([[0.0, 0.0, z]]), **({"cap": cap} if i < hidden_from else {})}
        frames.append(FrameObservation(i, points, {k: len(v) for k, v in points.items()}))
        hands.append(np.array([0.0, 0.0, z, 0, 0, 0, 1.0]))
    observation = VideoObservation(frames, hands, [0.01] * len(frames), np.arange(len(frames), dtype=np.int64), {},
                                   privileged=False, hand_model=False)
    return observation, [np.eye(4) for _ in frames]


@pytest.mark.parametrize("hidden_from", [2, 3])
def test_a_touched_object_hidden_behind_the_fingers_is_pushed_as_deep_as_the_hand_went(hidden_from):
    from vlmimic_pipeline.grounding.interactions import _pushed_while_hidden

    observation, track = _press_observation(hidden_from)
    pushed = _pushed_while_hidden(observation, "cap", 0, track, reference_pixels=100)
    depth = [-T[2, 3] for T in pushed]
    # unmoved until the fingers reach it (frame 4), then down with them; lifting off leaves it pressed
    np.testing.assert_allclose(depth, [0, 0, 0, 0, 0, 0.005, 0.01, 0.01, 0.01, 0.01], atol=1e-9)


def test_a_touched_object_in_view_keeps_its_own_track():
    from vlmimic_pipeline.grounding.interactions import _pushed_while_hidden

    observation, track = _press_observation(hidden_from=99)
    assert all(np.array_equal(a, b) for a, b in zip(_pushed_while_hidden(observation, "cap", 0, track, 100), track))
