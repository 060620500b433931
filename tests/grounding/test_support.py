"""The support under a lone object as its master: its frame, and subtask recognition that uses it."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from vlmimic_pipeline.geometry import yaw_matrix
from vlmimic_pipeline.grounding.observation import VideoObservation
from vlmimic_pipeline.grounding.subtasks import recognize_subtasks
from vlmimic_pipeline.grounding.support import SUPPORT_LABEL, support_properties, with_support
from vlmimic_pipeline.perception.objects import ObjectProperties
from vlmimic_pipeline.perception.segmentation import FrameObservation
from vlmimic_pipeline.reasoning.protocol import make_reasoner


def cup(x: float, y: float, bottom: float) -> ObjectProperties:
    return ObjectProperties("cup", yaw_matrix(0.4, [x, y, bottom + 0.04]), np.array([0.06, 0.06, 0.08]), 100)


@pytest.mark.parametrize("x, y, bottom", [(0.5, 0.1, 0.0), (0.35, -0.2, 0.12)])
def test_the_support_is_a_flat_patch_centred_under_the_slave(x, y, bottom):
    support = support_properties(cup(x, y, bottom))
    assert support.label == SUPPORT_LABEL
    np.testing.assert_allclose(support.T_world_object[:3, 3], [x, y, bottom], atol=1e-6)
    np.testing.assert_allclose(support.T_world_object[:3, 2], [0, 0, 1], atol=1e-9)    # gravity aligned
    assert support.extents[:2] == pytest.approx([0.3, 0.3], abs=1e-3)
    assert support.extents[2] < 0.005


@pytest.mark.parametrize("objects, slave, added", [
    ({"cup": cup(0.5, 0.0, 0.0)}, "cup", True),
    ({"block": cup(0.5, 0.0, 0.0)}, "cup", False),                              # the slave is not seen
    ({"cup": cup(0.5, 0.0, 0.0), SUPPORT_LABEL: cup(0.0, 0.0, 0.0)}, "cup", False),   # a real "table" wins
])
def test_with_support_adds_it_only_under_a_seen_slave(objects, slave, added):
    out = with_support(objects, slave)
    assert (out.get(SUPPORT_LABEL) is not objects.get(SUPPORT_LABEL)) == added
    assert set(out) == set(objects) | ({SUPPORT_LABEL} if added else set())


FRAMES = 10
CUBE = np.stack(np.meshgrid(*[np.linspace(-0.025, 0.025, 4)] * 3), axis=-1).reshape(-1, 3) + [0.5, 0.0, 0.025]


def lone_cube_lifted(visible: bool = True) -> tuple[VideoObservation, pd.DataFrame]:
    """A 5 cm cube, alone on the table, grasped at frame 2 and lifted 12 cm by frame 7 (still held)."""
    frames, poses = [], []
    for i in range(FRAMES):
        lift = 0.12 * np.clip((i - 2) / 5, 0.0, 1.0)
        points = CUBE + [0.0, 0.0, lift] if visible else np.zeros((0, 3))
        frames.append(FrameObservation(i, {"cube": points}, {"cube": len(points)}))
        poses.append(np.array([0.5, 0.0, 0.05 + lift, 0, 0, 0, 1.0]))
    observation = VideoObservation(frames=frames, hand_poses=poses, apertures=[0.05] * FRAMES,
                                   stamps_ns=np.arange(FRAMES, dtype=np.int64), labels={1: "cube"}, privileged=True)
    segments = pd.DataFrame([{"segment": 0, "object": "cube", "start_frame": 2, "end_frame": FRAMES - 1,
                              "grasp_frame": 2, "release_frame": FRAMES - 1}])
    return observation, segments


def test_a_lone_object_lifted_gets_the_support_under_it_as_master():
    observation, segments = lone_cube_lifted()
    subtasks = recognize_subtasks(observation, segments, make_reasoner("geometric"))
    manipulation = subtasks[subtasks["phase"] == "manipulation"].iloc[0]
    assert (manipulation.master, manipulation.slave) == (SUPPORT_LABEL, "cube")
    assert manipulation.description == "lift the cube off the table"
    # the support is in every frame, where the cube stood, so interaction extraction can track it
    assert all(SUPPORT_LABEL in frame.points for frame in observation.frames)
    assert observation.frames[-1].points[SUPPORT_LABEL][:, 2] == pytest.approx(CUBE[:, 2].min(), abs=2e-3)


def test_a_lone_object_never_seen_still_has_no_master():
    observation, segments = lone_cube_lifted(visible=False)
    with pytest.raises(ValueError, match="no other object visible"):
        recognize_subtasks(observation, segments, make_reasoner("geometric"))


def test_interactions_of_a_reobserved_video_place_the_support_as_recognition_did():
    """Each Dagster stage observes the video anew: extraction must put the support back itself."""
    from vlmimic_pipeline.grounding.interactions import InteractionConfig, extract_interactions

    same_pass, segments = lone_cube_lifted()
    subtasks = recognize_subtasks(same_pass, segments, make_reasoner("geometric"))
    reobserved, _ = lone_cube_lifted()
    assert SUPPORT_LABEL not in reobserved.frames[0].points
    expected = extract_interactions(same_pass, subtasks, InteractionConfig())
    got = extract_interactions(reobserved, subtasks, InteractionConfig())
    assert [i.master for i in got.interactions] == [SUPPORT_LABEL]
    pd.testing.assert_frame_equal(got.pose_tracks, expected.pose_tracks)
    np.testing.assert_allclose(got.interactions[0].keypoints, expected.interactions[0].keypoints)


def test_a_slave_out_of_view_after_its_release_is_measured_where_it_was_last_seen():
    # a handle pulled 10 cm from a cabinet beside it, then turned away from the camera (from frame 7 on,
    # before the release at frame 9): its master is the cabinet it was last seen next to, not the table
    frames, poses = [], []
    cabinet = CUBE * 4 + [-1.5, 0.0, 0.0]
    for i in range(FRAMES):
        pull = 0.10 * np.clip((i - 2) / 4, 0.0, 1.0)
        handle = CUBE * 0.4 + [0.5 - 0.4 * 0.5 + 0.01 - pull, 0.0, 0.05] if i < 7 else np.zeros((0, 3))
        frames.append(FrameObservation(i, {"handle": handle, "cabinet": cabinet},
                                       {"handle": len(handle), "cabinet": len(cabinet)}))
        poses.append(np.array([0.5 - pull, 0.0, 0.06, 0, 0, 0, 1.0]))
    observation = VideoObservation(frames=frames, hand_poses=poses, apertures=[0.05] * FRAMES,
                                   stamps_ns=np.arange(FRAMES, dtype=np.int64), labels={1: "handle", 2: "cabinet"},
                                   privileged=True)
    segments = pd.DataFrame([{"segment": 0, "object": "handle", "start_frame": 2, "end_frame": FRAMES - 1,
                              "grasp_frame": 2, "release_frame": FRAMES - 1}])
    subtasks = recognize_subtasks(observation, segments, make_reasoner("geometric"))
    assert subtasks[subtasks["phase"] == "manipulation"].iloc[0].master == "cabinet"


@pytest.mark.parametrize("blade_moves, master", [(True, "board"), (False, "blade")])
def test_what_moved_along_with_the_slave_is_not_its_master(blade_moves, master):
    # a knife's handle is carried 20 cm and its blade, first seen once lifted, 8 cm beside it (3 cm
    # gap), comes along; the board stands 10 cm from where the handle ends (5 cm gap). A blade that
    # stood there all along instead is the nearest thing at the release, so the master
    frames, poses = [], []
    end = np.array([0.5, 0.2, 0.05])
    for i in range(FRAMES):
        t = np.clip((i - 2) / 5, 0.0, 1.0)
        at = np.array([0.5, 0.0, 0.025]) * (1 - t) + end * t
        handle = CUBE - CUBE.mean(axis=0) + at
        objects = {"handle": handle, "board": CUBE - CUBE.mean(axis=0) + end + [0.0, 0.1, 0.0]}
        if not blade_moves:
            objects["blade"] = CUBE - CUBE.mean(axis=0) + end + [0.08, 0.0, 0.0]
        elif i >= 3:
            objects["blade"] = handle + [0.08, 0.0, 0.0]
        frames.append(FrameObservation(i, objects, {k: len(v) for k, v in objects.items()}))
        poses.append(np.array([*(at + [0.0, 0.0, 0.03]), 0, 0, 0, 1.0]))
    observation = VideoObservation(frames=frames, hand_poses=poses, apertures=[0.05] * FRAMES,
                                   stamps_ns=np.arange(FRAMES, dtype=np.int64),
                                   labels={1: "handle", 2: "board", 3: "blade"}, privileged=True)
    segments = pd.DataFrame([{"segment": 0, "object": "handle", "start_frame": 2, "end_frame": FRAMES - 1,
                              "grasp_frame": 2, "release_frame": FRAMES - 1}])
    subtasks = recognize_subtasks(observation, segments, make_reasoner("geometric"))
    assert subtasks[subtasks["phase"] == "manipulation"]["master"].tolist() == [master]
