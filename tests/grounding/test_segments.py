"""Interaction segments: contact markers on distance series and the γ filter on hand-made observations."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from vlmimic_pipeline.grounding.observation import VideoObservation
from vlmimic_pipeline.grounding.segments import (
    HiddenContact, SegmentConfig, cloud_distance, find_markers, hand_positions, parse_segments, path_length)
from vlmimic_pipeline.perception.segmentation import FrameObservation

EPS = 0.012
FAR, NEAR = 0.05, 0.005


# ---- find_markers ------------------------------------------------------------------------------
@pytest.mark.parametrize("distances, min_frames, max_gap, expected", [
    ([FAR, FAR, NEAR, NEAR, NEAR, FAR, FAR], 1, 0, [(2, 4)]),                    # opens, then closes
    ([NEAR, NEAR, FAR], 1, 0, [(0, 1)]),                                         # contact from frame 0
    ([FAR, NEAR, NEAR], 1, 0, [(1, 2)]),                                         # still open at the end
    ([FAR, FAR, FAR], 1, 0, []),                                                 # never touches
    ([FAR, EPS, FAR], 1, 0, []),                                                 # ε itself is not contact
    ([FAR, NEAR, NEAR, FAR, NEAR, NEAR, FAR], 1, 0, [(1, 2), (4, 5)]),           # no bridging
    ([FAR, NEAR, NEAR, FAR, NEAR, NEAR, FAR], 1, 1, [(1, 5)]),                   # one-frame gap bridged
    ([FAR, NEAR, FAR, FAR, FAR, NEAR, FAR], 1, 2, [(1, 1), (5, 5)]),             # gap of 3 > max_gap
    ([NEAR, FAR, FAR, NEAR, NEAR, NEAR], 2, 0, [(3, 5)]),                        # a 1-frame dip is dropped
    ([FAR, NEAR, FAR, NEAR, FAR], 2, 1, [(1, 3)]),                               # bridged run is long enough
    ([FAR, np.nan, NEAR, np.nan, FAR], 1, 0, [(2, 3)]),                          # unseen frames keep the last value
    ([np.nan, NEAR, NEAR, FAR], 1, 0, [(0, 2)]),                                 # leading gaps take the first
])
def test_find_markers(distances, min_frames, max_gap, expected):
    assert find_markers(np.array(distances), EPS, min_frames, max_gap) == expected


# ---- helpers -----------------------------------------------------------------------------------
def test_cloud_distance_is_the_closest_pair():
    a = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    b = np.array([[0.0, 0.3, 0.0], [1.0, 0.1, 0.0], [5.0, 5.0, 5.0]])
    assert cloud_distance(a, b) == pytest.approx(0.1)
    assert cloud_distance(b, a) == pytest.approx(0.1)


@pytest.mark.parametrize("empty_first", [True, False])
def test_cloud_distance_of_an_empty_cloud_is_nan(empty_first):
    clouds = (np.zeros((0, 3)), np.ones((4, 3)))
    assert np.isnan(cloud_distance(*(clouds if empty_first else clouds[::-1])))


@pytest.mark.parametrize("positions, expected", [
    ([[0, 0, 0], [0.03, 0, 0], [0.03, 0.04, 0]], 0.07),
    ([[0, 0, 0], None, [0.1, 0, 0]], 0.1),                     # unseen positions are skipped
    ([[0, 0, 0], [np.nan, 0, 0], [0, 0, 0.2]], 0.2),           # and so are non-finite ones
    ([[0.3, 0.2, 0.1]], 0.0),
    ([], 0.0),
])
def test_path_length(positions, expected):
    positions = [None if p is None else np.array(p, float) for p in positions]
    assert path_length(positions) == pytest.approx(expected)


# ---- parse_segments ----------------------------------------------------------------------------
CONTACT_TCP_Z = 0.011          # the closed finger pads (aperture 0.01) then reach down to z = 0
FREE_TCP_Z = 0.06
APERTURE_M = 0.01
FRAMES = 12


def hand_x_and_contact(i: int) -> tuple[float, bool]:
    """The scripted hand: approaches the block, carries it 10 cm (frames 2-6), travels, then rests on
    the plate without moving (frames 9-10)."""
    if i < 2:
        return 0.1 - 0.04 * i, False
    if i <= 6:
        return 0.025 * (i - 2), True
    if i < 9:
        return 0.2 + 0.1 * (i - 7), False
    if i <= 10:
        return 0.5, True
    return 0.4, False


def hand_made_observation(use_recorded_poses: bool = True) -> VideoObservation:
    """Block and plate are single points on the table; the hand is either a recorded TCP pose (the
    gripper model's finger pads then give the distance) or one pixel point 5 mm from the object."""
    frames, hand_poses = [], []
    for i in range(FRAMES):
        hand_x, contact = hand_x_and_contact(i)
        block_x = hand_x if 2 <= i <= 6 else (0.0 if i < 2 else 0.1)
        hand_pixels = np.array([[hand_x, 0.005, 0.0 if contact else 0.05]])
        points = {"hand": hand_pixels, "block": np.array([[block_x, 0.0, 0.0]]), "plate": np.array([[0.5, 0.0, 0.0]])}
        frames.append(FrameObservation(i, points, {"hand": 40, "block": 100, "plate": 100}))
        tcp_z = CONTACT_TCP_Z if contact else FREE_TCP_Z
        hand_poses.append(np.array([hand_x, 0.0, tcp_z, 0, 0, 0, 1.0]) if use_recorded_poses else None)
    return VideoObservation(frames=frames, hand_poses=hand_poses, apertures=[APERTURE_M] * FRAMES,
                            stamps_ns=np.arange(FRAMES, dtype=np.int64) * 100_000_000,
                            labels={1: "hand", 2: "block", 3: "plate"}, privileged=True)


@pytest.mark.parametrize("use_recorded_poses", [True, False])
def test_parse_segments_keeps_the_carry_and_drops_the_touch(use_recorded_poses):
    result = parse_segments(hand_made_observation(use_recorded_poses), SegmentConfig())
    table = result.segments
    assert table["object"].tolist() == ["block", "plate"]
    assert table["segment"].tolist() == [0, 1]
    assert table[["start_frame", "end_frame"]].values.tolist() == [[2, 6], [9, 10]]
    assert table["hand_path_m"].tolist() == pytest.approx([0.10, 0.0], abs=1e-9)
    assert table["kept"].tolist() == [True, False]
    assert table["reason"][0] == ""
    assert "< γ" in table["reason"][1]
    assert result.kept["object"].tolist() == ["block"]
    assert result.frames == FRAMES
    assert result.perception == "privileged"


@pytest.mark.parametrize("use_recorded_poses, contact_distance", [(True, 0.005), (False, 0.005)])
def test_parse_segments_distance_table_has_a_row_per_frame_and_object(use_recorded_poses, contact_distance):
    distances = parse_segments(hand_made_observation(use_recorded_poses), SegmentConfig()).distances
    assert len(distances) == FRAMES * 2
    assert set(distances["object"]) == {"block", "plate"}
    block = distances[distances["object"] == "block"].set_index("frame")["distance_m"]
    assert block[3] == pytest.approx(contact_distance, abs=1e-9)
    assert block[0] > 0.02
    assert distances["stamp_ns"].iloc[-1] == (FRAMES - 1) * 100_000_000


@pytest.mark.parametrize("gamma, kept", [(0.05, [True, False]), (0.2, [False, False]), (0.0, [True, True])])
def test_gamma_decides_which_segments_are_kept(gamma, kept):
    observation = hand_made_observation()
    # the fingers close on the block (a grasp, which γ judges); a touch that moved it would be kept anyway
    observation.apertures = [APERTURE_M] * 3 + [0.003] * 4 + [APERTURE_M] * (FRAMES - 7)   # closing by 7 mm
    result = parse_segments(observation, SegmentConfig(min_hand_path_m=gamma))
    assert result.segments["kept"].tolist() == kept


def test_a_larger_eps_turns_the_approach_into_contact():
    # the pixel hand is 0.078 m from the block on frame 1 and 0.112 m on frame 0
    result = parse_segments(hand_made_observation(use_recorded_poses=False), SegmentConfig(contact_threshold_m=0.1))
    block = result.segments[result.segments["object"] == "block"]
    assert block["start_frame"].tolist() == [1]


def test_an_object_hidden_during_contact_stays_in_contact():
    observation = hand_made_observation()
    for i in (4, 5):      # the hand hides most of the block; its few visible points are misplaced
        observation.frames[i].pixels["block"] = 10
        observation.frames[i].points["block"] = np.array([[3.0, 3.0, 3.0]])
    result = parse_segments(observation, SegmentConfig())
    block = result.distances[result.distances["object"] == "block"].set_index("frame")["distance_m"]
    assert np.isnan(block[4]) and np.isnan(block[5])
    assert result.kept[["object", "start_frame", "end_frame"]].values.tolist() == [["block", 2, 6]]


@pytest.mark.parametrize("openings, hand_xs, expected", [
    ([0.01, 0.003, 0.003], [0.0, 0.1, 0.2], [np.nan, np.nan, np.nan]),         # closing and holding on
    ([0.003, 0.003, 0.01, 0.01], [0.0, 0.1, 0.1, 0.3], [np.nan, np.nan, 0.0, 0.2]),   # let go at 0.1, then left
    ([0.003, 0.006, 0.006], [0.0, 0.1, 0.2], [np.nan, np.nan, np.nan]),        # 3 mm of noise is no letting go
    ([0.003, None, 0.01, 0.01], [0.0, 0.1, 0.1, 0.15], [np.nan, np.nan, 0.0, 0.05]),  # an unknown opening waits
    ([0.003, 0.01, 0.01], [0.0, 0.0, None], [np.nan, 0.0, np.nan]),            # so does an unknown hand
])
def test_a_hidden_contact_ends_where_the_fingers_let_go(openings, hand_xs, expected):
    contact = HiddenContact()
    distances = [contact.distance(opening, None if x is None else np.array([x, 0.0, 0.0]))
                 for opening, x in zip(openings, hand_xs)]
    np.testing.assert_allclose(distances, expected, atol=1e-9)


@pytest.mark.parametrize("let_go, block_end", [(True, 6), (False, FRAMES - 1)])
def test_an_object_let_go_out_of_view_is_no_longer_in_contact_once_the_hand_leaves(let_go, block_end):
    # the block goes out of view while carried (down in a drawer) and is never seen well again; once the
    # fingers open and the hand leaves, the contact ends instead of running to the end of the video
    observation = hand_made_observation()
    for i in range(5, FRAMES):
        observation.frames[i].pixels["block"] = 10
        observation.frames[i].points["block"] = np.array([[3.0, 3.0, 3.0]])
    observation.apertures = [APERTURE_M] * 2 + [0.003] * 4 + [APERTURE_M if let_go else 0.003] * (FRAMES - 6)
    result = parse_segments(observation, SegmentConfig())
    block = result.segments[result.segments["object"] == "block"]
    assert block[["start_frame", "end_frame"]].values.tolist() == [[2, block_end]]


def test_an_object_hidden_before_contact_is_measured_where_it_was_last_seen():
    observation = hand_made_observation()
    for i in (8, 9):
        observation.frames[i].pixels["plate"] = 5
        observation.frames[i].points["plate"] = np.array([[3.0, 3.0, 3.0]])
    result = parse_segments(observation, SegmentConfig())
    plate = result.distances[result.distances["object"] == "plate"].set_index("frame")["distance_m"]
    assert plate[9] == pytest.approx(0.005, abs=1e-9)
    plate_segments = result.segments[result.segments["object"] == "plate"]
    assert plate_segments[["start_frame", "end_frame"]].values.tolist() == [[9, 10]]


def test_kept_of_a_video_without_contact_keeps_the_columns():
    observation = hand_made_observation()
    for frame in observation.frames:
        frame.points["hand"] = frame.points["hand"] + [0.0, 1.0, 0.0]     # the hand stays 1 m away
    observation.hand_poses = [None] * FRAMES
    result = parse_segments(observation, SegmentConfig())
    assert len(result.segments) == 0
    assert list(result.kept.columns) == list(result.segments.columns)


def test_hand_positions_prefer_the_recorded_pose_then_the_cloud_centroid():
    observation = hand_made_observation(use_recorded_poses=False)
    observation.hand_poses[3] = np.array([9.0, 9.0, 9.0, 0, 0, 0, 1])
    observation.frames[5].points["hand"] = np.zeros((0, 3))
    positions = hand_positions(observation)
    np.testing.assert_allclose(positions[3], [9.0, 9.0, 9.0])
    assert positions[5] is None
    np.testing.assert_allclose(positions[0], [0.1, 0.005, 0.05])


def test_interactions_of_a_video_without_manipulation_are_well_formed_tables():
    import pandas as pd

    from vlmimic_pipeline.grounding.interactions import InteractionConfig, extract_interactions
    from vlmimic_pipeline.grounding.observation import VideoObservation
    from vlmimic_pipeline.io.schemas import SCHEMAS

    observation = VideoObservation(frames=[], hand_poses=[], apertures=[], stamps_ns=np.zeros(0, np.int64),
                                   labels={}, privileged=True)
    subtasks = pd.DataFrame(columns=["segment", "subtask", "phase", "start_frame", "end_frame", "master", "slave"])
    result = extract_interactions(observation, subtasks, InteractionConfig())
    assert list(result.pose_tracks.columns) == SCHEMAS["interactions"]["pose_tracks"].names
    assert list(result.hand_track.columns) == SCHEMAS["interactions"]["hand_track"].names


@pytest.mark.parametrize("inner_span, kept", [
    ((14, 18), False),      # the fingers closed and opened within the drawer's contact: not a grasp of its own
    ((14, 30), True),       # released after the drawer contact ended: a grasp of its own
])
def test_a_contact_inside_another_objects_contact_is_not_kept(inner_span, kept):
    from vlmimic_pipeline.grounding.segments import drop_nested_contacts

    table = pd.DataFrame([
        {"object": "drawer", "start_frame": 10, "end_frame": 20, "grasp_frame": 11, "release_frame": 19, "kept": True,
         "reason": ""},
        {"object": "block", "start_frame": 13, "end_frame": 40, "grasp_frame": inner_span[0],
         "release_frame": inner_span[1], "kept": True, "reason": ""}])
    drop_nested_contacts(table)
    assert table["kept"].tolist() == [True, kept]
    assert table.loc[1, "reason"] == ("" if kept else "within the contact with drawer")


# ---- the gripper's opening: where a manipulation starts and ends ---------------------------------
OPEN, CLOSED = 0.075, 0.045
# approach open (0-2), close (3-5), hold (6-17), open again (18-20), away open (21-26)
EXACT = [OPEN] * 3 + [0.07, 0.06, 0.05] + [CLOSED] * 12 + [0.05, 0.06, 0.07] + [OPEN] * 6
# the same as gripper_icp estimates it: 2 mm steps, noise of that size, one low outlier in the hold
NOISY = ([0.074, 0.076, 0.074, 0.07, 0.06, 0.05]
         + [0.046, 0.044, 0.040, 0.046, 0.044, 0.046, 0.044, 0.046, 0.044, 0.044, 0.046, 0.044]
         + [0.05, 0.06, 0.07] + [0.076, 0.074, 0.076, 0.074, 0.076, 0.074])
STAMPS = np.arange(len(EXACT), dtype=np.int64) * 66_666_667         # 15 fps


@pytest.mark.parametrize("apertures", [EXACT, NOISY], ids=["recorded", "estimated"])
def test_a_manipulation_runs_from_the_closed_fingers_to_the_opened_ones(apertures):
    from vlmimic_pipeline.grounding.segments import grasp_frame, release_frame

    assert grasp_frame(apertures, 2, 22) == 6
    # the ground truth keeps the object attached until the fingers have opened (frame 21), not 17
    assert release_frame(apertures, STAMPS, 2, 22) == 21
    # the open value comes from the contact's approach, so a contact ending inside the hold has it too
    assert release_frame(apertures, STAMPS, 2, 17) == 21


def test_fingers_that_never_open_again_release_at_the_last_closed_frame():
    from vlmimic_pipeline.grounding.segments import release_frame

    holding = EXACT[:18]
    assert release_frame(holding, STAMPS[:18], 2, 17) == 17


@pytest.mark.parametrize("markers, apertures, nearest, expected", [
    # the fingers closed in the first contact and held through the dip out of ε: one interaction
    ([(2, 8), (11, 20)], EXACT, True, [(2, 20)]),
    # closed in the contact, which ends while they still hold: it lasts until they open
    ([(2, 12)], EXACT, True, [(2, 17)]),
    # ... unless another object was nearer the hand when they closed (beads beside the held cup)
    ([(2, 12)], EXACT, False, [(2, 12)]),
    # already closed when the contact began (a press with closed fingers): nothing to extend
    ([(7, 9)], EXACT, True, [(7, 9)]),
    # no opening channel: the markers as they are
    ([(2, 8), (11, 20)], [None] * len(EXACT), True, [(2, 8), (11, 20)]),
])
def test_a_grasped_object_stays_in_contact_while_the_fingers_hold(markers, apertures, nearest, expected):
    from vlmimic_pipeline.grounding.segments import held_contacts

    assert held_contacts(markers, apertures, lambda frame: nearest) == expected


def test_a_video_without_objects_has_no_segments():
    observation = hand_made_observation()
    for frame in observation.frames:
        frame.points = {"hand": frame.points["hand"]}
        frame.pixels = {"hand": 40}
    result = parse_segments(observation, SegmentConfig())
    assert result.segments.empty and result.distances.empty


# ---- parts of an object hidden behind the hand ----------------------------------------------------
# a camera at the world origin looking along +z; 1 px = 1 cm at 1 m
CAMERA_K = np.array([[100.0, 0.0, 10.0], [0.0, 100.0, 10.0], [0.0, 0.0, 1.0]])
KNOB = np.array([[0.0, 0.0, 1.0]])                     # projects to pixel (10, 10)
LID = np.array([[0.05, 0.0, 1.03], [0.06, 0.0, 1.03]])  # 3 cm behind the knob and to the side


def occluded_lid_frame(index: int, knob_covered_by: int | None, hand_z: float) -> FrameObservation:
    """The lid (id 2) with its knob in view, or with pixel (10, 10) showing ``knob_covered_by``
    (1: the hand, 0: the background) instead."""
    instances = np.zeros((20, 20), np.uint16)
    points = {"hand": np.array([[0.0, 0.0, hand_z]]), "lid": LID if knob_covered_by is not None
              else np.vstack([KNOB, LID])}
    instances[10, 10] = 2 if knob_covered_by is None else knob_covered_by
    return FrameObservation(index, points, {"hand": 10, "lid": 100}, instances, K=CAMERA_K,
                            T_world_camera=np.eye(4))


CLOSING = [OPEN] * 3 + [CLOSED] * 2 + [OPEN] * 2           # the fingers close on frames 3-4


@pytest.mark.parametrize("covered_by, apertures, in_contact", [
    (1, CLOSING, True),
    (0, CLOSING, False),             # seen through: the knob is not there any more
    (1, [OPEN] * 7, False),          # the hand passes in front of it without closing: no grasp of a hidden part
], ids=["grasped behind the hand", "seen through", "passing in front"])
def test_a_part_seen_before_and_grasped_behind_the_hand_still_counts(covered_by, apertures, in_contact):
    # frames 0-1 the knob is in view, the hand 30 cm away; frames 2-4 the hand is 5 mm from the knob,
    # which is out of view: covered by the hand, or gone (the background shows where it was)
    frames = [occluded_lid_frame(i, None, 0.7) for i in range(2)]
    frames += [occluded_lid_frame(i, covered_by, 0.995) for i in range(2, 5)]
    frames += [occluded_lid_frame(i, None, 0.7) for i in range(5, 7)]
    observation = VideoObservation(frames=frames, hand_poses=[None] * 7, apertures=apertures,
                                   stamps_ns=np.arange(7, dtype=np.int64), labels={1: "hand", 2: "lid"},
                                   privileged=True)
    result = parse_segments(observation, SegmentConfig(min_hand_path_m=0.0))
    assert result.segments[["start_frame", "end_frame"]].values.tolist() == ([[2, 4]] if in_contact else [])
    lid = result.distances[result.distances["object"] == "lid"].set_index("frame")["distance_m"]
    assert (lid[3] < 0.012) == in_contact        # the distance table shows the distance the contact came from


def test_hidden_points_need_a_camera():
    from vlmimic_pipeline.grounding.segments import hidden_points

    frame = occluded_lid_frame(0, 1, 0.995)
    assert len(hidden_points(KNOB, frame)) == 1
    frame.K = None
    assert len(hidden_points(KNOB, frame)) == 0


# ---- the object's motion: a grasp the openings do not show ---------------------------------------
def cube(centre, size: float = 0.04, n: int = 5) -> np.ndarray:
    axis = np.linspace(-size / 2, size / 2, n)
    return np.stack(np.meshgrid(axis, axis, axis), -1).reshape(-1, 3) + np.asarray(centre, float)


def carry_hand(i: int, sink: float = 0.0) -> np.ndarray:
    """The hand's TCP: approaches (0-4), stands still while the fingers close (5-9), lifts, moves and sets
    the block down (10-24), sinks on by ``sink`` (25) and stands still while they open (25-29), moves
    away up (30-35)."""
    if i <= 4:
        return np.array([0.2 - 0.04 * i, 0.0, 0.0])
    if i <= 9:
        return np.zeros(3)
    if i <= 14:
        return np.array([0.0, 0.0, 0.02 * (i - 9)])
    if i <= 19:
        return np.array([0.02 * (i - 14), 0.0, 0.1])
    if i <= 24:
        return np.array([0.1, 0.0, 0.1 - 0.02 * (i - 19)])
    if i <= 29:
        return np.array([0.1, 0.0, -sink])
    return np.array([0.1, 0.0, 0.02 * (i - 29) - sink])


def carry_observation(observed: bool, sink: float = 0.0) -> VideoObservation:
    """A 4 cm block carried by a hand whose opening stays at its open value: seen from behind, the
    fingers are hidden (``observed`` False) — the finger pads stay 17.5 mm from the block's sides."""
    frames, poses = [], []
    for i in range(36):
        hand = carry_hand(i, sink)
        block = hand if 10 <= i <= 24 else (np.zeros(3) if i < 10 else np.array([0.1, 0.0, 0.0]))
        frames.append(FrameObservation(i, {"hand": hand[None] + [0.0, 0.0, 0.1], "block": cube(block)},
                                       {"hand": 40, "block": 125}))
        poses.append(np.array([*hand, 0.0, 0.0, 0.0, 1.0]))
    return VideoObservation(frames=frames, hand_poses=poses, apertures=[OPEN] * 36,
                            stamps_ns=np.arange(36, dtype=np.int64) * 66_666_667, labels={1: "hand", 2: "block"},
                            privileged=False, aperture_observed=None if observed else [False] * 36)


@pytest.mark.parametrize("sink", [0.0, 0.012])
def test_a_carry_is_found_from_the_objects_motion(sink):
    from vlmimic_pipeline.grounding.segments import carried_spans

    # grasped when the hand last stood still before lifting it, held until the set-down ended,
    # released when the hand last stood still before moving away; the hand sinking on 12 mm as the
    # block lands, the fingers still closed, is no release
    assert carried_spans(carry_observation(False, sink), "block", np.ones(36, bool)) == [(9, 24, 29)]


def test_a_grasp_behind_the_palm_is_a_segment_from_the_objects_motion():
    kept = parse_segments(carry_observation(False), SegmentConfig()).kept
    assert kept[["object", "grasp_frame", "release_frame"]].values.tolist() == [["block", 9, 29]]


def hidden_carry_observation(last_hidden: int, put_down_at=(0.1, 0.0, 0.0)) -> VideoObservation:
    """`carry_observation` with the block out of view from the grasp (frame 10) to ``last_hidden`` (the
    fingers around it, seen from above), and seen again at ``put_down_at`` from then on."""
    observation = carry_observation(False)
    for i, frame in enumerate(observation.frames):
        if 10 <= i <= last_hidden:
            frame.points["block"], frame.pixels["block"] = np.zeros((0, 3)), 0
        elif i > last_hidden:
            frame.points["block"] = cube(put_down_at)
    return observation


@pytest.mark.parametrize("last_hidden", [29, 33])
def test_a_block_hidden_in_the_hand_from_grasp_to_release_is_carried(last_hidden):
    from vlmimic_pipeline.grounding.segments import hidden_carries

    observation = hidden_carry_observation(last_hidden)
    assert hidden_carries(observation, "block", 30) == [(9, 29, 29)]
    kept = parse_segments(observation, SegmentConfig()).kept
    assert kept[["object", "grasp_frame", "release_frame"]].values.tolist() == [["block", 9, 29]]


@pytest.mark.parametrize("put_down_at", [(0.0, 0.0, 0.0), (0.1, 0.12, 0.0)],
                         ids=["seen again where it was", "not where the hand took it"])
def test_an_object_hidden_beside_the_hand_is_not_carried_unless_it_moved_with_it(put_down_at):
    from vlmimic_pipeline.grounding.segments import hidden_carries

    assert hidden_carries(hidden_carry_observation(31, put_down_at), "block", 30) == []


@pytest.mark.parametrize("grasp, release, observed, closed, expected", [
    (6, 21, None, True, (6, 21)),                 # measured openings closed before the lift: they stand
    (6, 21, [False] * 30, True, (9, 22)),         # the last value seen, not a measurement: the motion decides
    (12, 25, None, True, (9, 22)),                # "closed" after the object had moved with the hand: late
    (6, 12, None, True, (6, 22)),                 # "open" while the object still moved with the hand: early
    (6, 21, None, False, (9, 21)),                # no closing seen at all
])
def test_the_openings_are_checked_against_the_carry(grasp, release, observed, closed, expected):
    from vlmimic_pipeline.grounding.segments import with_carry

    assert with_carry(grasp, release, (9, 15, 22), observed, closed) == expected
    assert with_carry(grasp, release, None, observed, closed) == (grasp, release)


def test_a_closing_within_the_estimates_noise_is_no_grasp():
    from vlmimic_pipeline.grounding.segments import closing_in

    assert closing_in([0.078, 0.078, 0.076, 0.074, 0.074, 0.076], 0, 5) is None       # 4 mm: gripper_icp's noise
    assert closing_in(EXACT, 0, 25) is not None


@pytest.mark.parametrize("contacts, grasps, expected", [
    ([(16, 19), (23, 66)], {(23, 66)}, [(16, 66)]),               # the open fingers grazed it first
    ([(2, 5), (23, 66)], {(23, 66)}, [(2, 5), (23, 66)]),         # too long before
    ([(16, 19), (23, 66)], {(16, 19), (23, 66)}, [(16, 19), (23, 66)]),   # two grasps
    ([(16, 19), (23, 30)], set(), [(16, 19), (23, 30)]),           # two touches
])
def test_a_touch_just_before_a_grasp_is_its_approach(contacts, grasps, expected):
    from vlmimic_pipeline.grounding.segments import absorb_touches

    assert absorb_touches(contacts, lambda start, end: (start, end) in grasps, 15) == expected


def test_a_track_seen_in_one_frame_is_no_object():
    observation = hand_made_observation()
    # a flicker of the segmentation 5 mm from the hand in frame 4 alone
    observation.frames[4].points["flicker"] = observation.frames[4].points["hand"].copy()
    observation.frames[4].pixels["flicker"] = 30
    result = parse_segments(observation, SegmentConfig())
    assert "flicker" not in set(result.segments["object"]) | set(result.distances["object"])
    assert result.kept["object"].tolist() == ["block"]


# ---- touches: the fingers never close on the object --------------------------------------------
def touch_observation(button_drop_m: float, frames: int = 8, contact=(2, 4)) -> VideoObservation:
    """Closed fingers (aperture 0) come down onto a button point in ``contact`` frames without moving
    sideways (hand path 0, under γ); the button sinks ``button_drop_m`` from the contact's second frame
    and stays there. A base point stands 30 cm away."""
    observation_frames, hand_poses = [], []
    for i in range(frames):
        touching = contact[0] <= i <= contact[1]
        button_z = -button_drop_m if i > contact[0] else 0.0
        hand = np.array([[0.0, 0.005, 0.0 if touching else 0.05]])
        points = {"hand": hand, "button": np.array([[0.0, 0.0, button_z]]), "base": np.array([[0.3, 0.0, 0.0]])}
        observation_frames.append(FrameObservation(i, points, {"hand": 40, "button": 100, "base": 100}))
        hand_poses.append(np.array([0.0, 0.0, CONTACT_TCP_Z if touching else FREE_TCP_Z, 0, 0, 0, 1.0]))
    return VideoObservation(frames=observation_frames, hand_poses=hand_poses, apertures=[0.0] * frames,
                            stamps_ns=np.arange(frames, dtype=np.int64) * 100_000_000,
                            labels={1: "hand", 2: "button", 3: "base"}, privileged=True)


@pytest.mark.parametrize("drop_m, contact, kept", [
    (0.008, (2, 5), True),       # the touch pushed the button down: a press, kept though shorter than γ
    (0.0, (2, 5), False),        # it moved nothing and the hand went on: incidental, dropped by γ
    (0.0, (2, 7), True),         # the video ends in it: where the hand went (a reach), kept
    (0.008, (2, 3), False),      # a brush of 0.1 s is incidental even if the object moved
])
def test_a_touch_is_kept_when_it_moved_the_object_or_the_video_ends_in_it(drop_m, contact, kept):
    result = parse_segments(touch_observation(drop_m, contact=contact), SegmentConfig())
    button = result.segments[result.segments["object"] == "button"].iloc[0]
    assert bool(button["touch"]) is True
    assert bool(button["kept"]) is kept
    assert button["hand_path_m"] < SegmentConfig().min_hand_path_m
    # the touch arrives where the hand is closest, not where it first came within ε
    assert button["grasp_frame"] == contact[0]


def test_a_carry_in_which_the_fingers_close_is_no_touch():
    observation = hand_made_observation()
    observation.apertures = [APERTURE_M] * 3 + [0.003] * (FRAMES - 3)     # closing on the block at frame 3 (by 7 mm)
    table = parse_segments(observation, SegmentConfig()).segments
    assert table.set_index("object")["touch"].to_dict() == {"block": False, "plate": True}


def test_touch_frame_is_the_first_within_the_settling_margin_of_the_closest():
    from vlmimic_pipeline.grounding.segments import touch_frame

    distances = np.array([0.05, 0.011, 0.006, 0.0025, 0.0012, 0.0015, 0.004, 0.011])
    assert touch_frame(distances, 1, 7) == 3


@pytest.mark.parametrize("touch_span, kept", [((69, 71), False), ((90, 110), True)])
def test_a_touch_just_after_a_grasp_of_the_object_is_its_release(touch_span, kept):
    from vlmimic_pipeline.grounding.segments import drop_touches_beside_grasps

    table = pd.DataFrame([
        {"object": "lid", "start_frame": 30, "end_frame": 65, "grasp_frame": 33, "release_frame": 66, "kept": True,
         "touch": False, "reason": ""},
        {"object": "lid", "start_frame": touch_span[0], "end_frame": touch_span[1], "grasp_frame": touch_span[0],
         "release_frame": touch_span[1], "kept": True, "touch": True, "reason": ""}])
    drop_touches_beside_grasps(table, np.arange(120, dtype=np.int64) * 66_666_667)      # 15 fps
    assert table["kept"].tolist() == [True, kept]
