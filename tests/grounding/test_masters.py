"""The master of a manipulation: what the slave was left on or in, else what it ended nearest."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from vlmimic_pipeline.grounding.observation import VideoObservation
from vlmimic_pipeline.grounding.subtasks import holding, recognize_subtasks
from vlmimic_pipeline.perception.segmentation import FrameObservation
from vlmimic_pipeline.reasoning.protocol import make_reasoner

FRAMES = 10
GRID_M = 0.002      # finer than the "same place" voxel, so a surface shifted within its own plane stays put


def grid(low, high) -> np.ndarray:
    """Points on an axis-aligned box face or solid, GRID_M apart (a flat axis has low == high)."""
    axes = [np.arange(lo, hi + GRID_M / 2, GRID_M) if hi > lo else np.array([lo]) for lo, hi in zip(low, high)]
    return np.stack(np.meshgrid(*axes), axis=-1).reshape(-1, 3)


def cube_top(centre, size: float = 0.05) -> np.ndarray:
    """The top face of a cube: all the camera sees of a block inside a drawer, below its walls."""
    x, y, z = centre
    return grid([x - size / 2, y - size / 2, z + size / 2], [x + size / 2, y + size / 2, z + size / 2])


def drawer(x_shift: float, hole_at) -> np.ndarray:
    """An open drawer 20 x 20 cm, floor at z 0.15, walls 10 cm high; the floor around ``hole_at`` is
    hidden behind the block standing there."""
    floor = grid([0.4, -0.1, 0.15], [0.6, 0.1, 0.15])
    floor = floor[np.max(np.abs(floor[:, :2] - hole_at[:2]), axis=1) > 0.04]
    walls = [grid([x, -0.1, 0.15], [x, 0.1, 0.25]) for x in (0.4, 0.6)]
    walls += [grid([0.4, y, 0.15], [0.6, y, 0.25]) for y in (-0.1, 0.1)]
    return np.vstack([floor, *walls]) + [x_shift, 0.0, 0.0]


@pytest.mark.parametrize("bump_m", [0.0, 0.007])
def test_a_block_set_in_a_drawer_beside_another_block_is_put_in_the_drawer(bump_m):
    # the block is carried from the table into the drawer and left 1 cm beside a block already there,
    # the nearest thing it ends by. Setting it down may knock the drawer 7 mm: its front and back walls
    # move, two thirds of it stays where it was, so it did not come along with the block
    start, end = np.array([0.3, -0.3, 0.025]), np.array([0.47, 0.0, 0.175])
    other = cube_top([0.53, 0.0, 0.175])
    frames, poses = [], []
    for i in range(FRAMES):
        t = np.clip((i - 2) / 5, 0.0, 1.0)
        at = start * (1 - t) + end * t + [0.0, 0.0, 0.12 * np.sin(np.pi * t)]
        objects = {"block": cube_top(at), "other_block": other,
                   "drawer": drawer(bump_m if i >= 7 else 0.0, end if i >= 7 else np.full(3, 9.0))}
        frames.append(FrameObservation(i, objects, {k: len(v) for k, v in objects.items()}))
        poses.append(np.array([*(at + [0.0, 0.0, 0.03]), 0, 0, 0, 1.0]))
    observation = VideoObservation(frames=frames, hand_poses=poses, apertures=[0.05] * FRAMES,
                                   stamps_ns=np.arange(FRAMES, dtype=np.int64),
                                   labels={1: "block", 2: "other_block", 3: "drawer"}, privileged=True)
    segments = pd.DataFrame([{"segment": 0, "object": "block", "start_frame": 2, "end_frame": FRAMES - 1,
                              "grasp_frame": 2, "release_frame": FRAMES - 1}])
    subtasks = recognize_subtasks(observation, segments, make_reasoner("geometric"))
    manipulation = subtasks[subtasks["phase"] == "manipulation"].iloc[0]
    assert (manipulation.master, manipulation.description) == ("drawer", "put the block on the drawer")


def solid(low, high) -> np.ndarray:
    return grid(low, high)[::7]


@pytest.mark.parametrize("slave, others, expected", [
    # a cube on a two-block tower on a plate: over all three, on the top one only
    (solid([0.48, -0.02, 0.09], [0.52, 0.02, 0.13]),
     {"plate": solid([0.4, -0.1, 0.0], [0.6, 0.1, 0.01]), "lower": solid([0.48, -0.02, 0.01], [0.52, 0.02, 0.05]),
      "upper": solid([0.48, -0.02, 0.05], [0.52, 0.02, 0.09])}, ["upper"]),
    # a lid set on the table 4 cm beside its pan is over nothing
    (solid([0.5, 0.16, 0.0], [0.6, 0.26, 0.02]), {"saucepan": solid([0.45, -0.1, 0.0], [0.65, 0.12, 0.08])}, []),
    # a cup held 10 cm over a plate is not on it
    (solid([0.48, -0.03, 0.11], [0.54, 0.03, 0.19]), {"plate": solid([0.4, -0.1, 0.0], [0.6, 0.1, 0.01])}, []),
    # a block beside another block in a drawer: in the drawer, not on the block
    (cube_top([0.47, 0.0, 0.175]), {"other_block": cube_top([0.53, 0.0, 0.175]),
                                    "drawer": drawer(0.0, np.array([0.47, 0.0, 0.175]))}, ["drawer"]),
])
def test_holding_names_what_the_slave_is_on_or_in(slave, others, expected):
    assert holding(slave, others) == expected
