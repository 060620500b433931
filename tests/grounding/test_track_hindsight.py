"""Pixel tracks revised once the whole video is seen: transient tracks dropped, swallowed surfaces given
back, pieces of one static or one carried object joined; and at one look, a piece joined to what it goes
on behind."""

from __future__ import annotations

import numpy as np

import pytest

from vlmimic_pipeline.grounding.observation import (
    _drop_labels, _transient_labels, hidden_below, join_pieces_behind, merge_moving_pieces, merge_static_pieces,
    return_absorbed, return_swallowed, static_labels)
from vlmimic_pipeline.perception.segmentation import FrameObservation

W, H, F = 80, 60, 100.0
K = np.array([[F, 0, W / 2], [0, F, H / 2], [0, 0, 1.0]])


def frame(index: int, patches: list[tuple[str, int, int, int, int, float]]) -> FrameObservation:
    """Camera-frame clouds of flat patches facing the camera: (label, u0, v0, u1, v1, depth_m)."""
    points, pixels = {}, {}
    instances = np.zeros((H, W), np.uint16)
    for label, u0, v0, u1, v1, z in patches:
        v, u = np.mgrid[v0:v1, u0:u1]
        cloud = np.stack([(u - W / 2) * z / F, (v - H / 2) * z / F, np.full(u.shape, z)], axis=-1).reshape(-1, 3)
        points[label] = np.vstack([points[label], cloud]) if label in points else cloud
        pixels.setdefault(label, 0)
    for k, (label, u0, v0, u1, v1, _) in enumerate(patches):
        instances[v0:v1, u0:u1] = 1 + list(points).index(label)
    pixels = {label: int(np.count_nonzero(instances == 1 + i)) for i, label in enumerate(points)}
    return FrameObservation(index, points, pixels, instances, K=K, T_world_camera=None)


def test_a_track_seen_in_a_few_frames_only_is_dropped_and_the_ids_follow():
    frames = [frame(i, [("cup", 10, 10, 20, 20, 0.9)] + ([("fringe", 30, 30, 32, 32, 0.9)] if i == 3 else [])
                    + [("plate", 40, 40, 60, 50, 0.95)]) for i in range(30)]
    assert _transient_labels(frames, 0.05) == {"fringe"}
    _drop_labels(frames[3], {"fringe"})
    assert list(frames[3].pixels) == ["cup", "plate"] and "fringe" not in frames[3].points
    assert set(np.unique(frames[3].instances)) == {0, 1, 2}
    assert frames[3].pixels["plate"] == int(np.count_nonzero(frames[3].instances == 2)) == 20 * 10


def test_the_surface_a_track_swallowed_is_given_back_once_the_two_are_seen_apart():
    # a lid (near) and the pan under it (farther) are one part, "lid", until the lid is lifted away;
    # the pan then shows where the lid's part had its pan-coloured wall all along
    merged = frame(0, [("lid", 10, 10, 30, 30, 0.90), ("lid", 10, 30, 30, 40, 0.95)])
    apart = frame(1, [("lid", 50, 10, 70, 30, 0.80), ("pan", 10, 30, 30, 40, 0.95)])
    return_swallowed([merged, apart])
    assert len(merged.points["lid"]) == 20 * 20 and len(merged.points["pan"]) == 20 * 10
    assert merged.pixels == {"lid": 20 * 20, "pan": 20 * 10}
    assert (merged.instances[30:40, 10:30] == 2).all() and (merged.instances[10:30, 10:30] == 1).all()


def test_a_surface_is_not_given_back_to_an_object_that_has_moved():
    # the "pan" shows its near end at frame 0 and has been moved by frame 1: what the lid's part held
    # where the pan is at frame 1 was not the pan's
    first = frame(0, [("lid", 10, 10, 30, 30, 0.90), ("lid", 10, 30, 30, 40, 0.95), ("pan", 60, 40, 70, 50, 0.95)])
    later = frame(1, [("lid", 50, 10, 70, 30, 0.80), ("pan", 10, 30, 30, 40, 0.95)])
    return_swallowed([first, later])
    assert len(first.points["lid"]) == 20 * 30


def test_what_a_track_shows_later_where_another_was_is_not_taken_from_it():
    # beads seen in a cup at first, poured out later: the cup's bottom then shows where they were,
    # which stays the cup's
    beads = frame(0, [("cup", 10, 10, 30, 30, 0.90), ("beads", 15, 15, 25, 25, 0.95)])
    emptied = frame(1, [("cup", 10, 10, 30, 30, 0.90), ("cup", 15, 15, 25, 25, 0.95)])
    return_swallowed([beads, emptied])
    assert len(emptied.points["cup"]) == 20 * 20 + 10 * 10 and "beads" not in emptied.points


def test_what_the_hand_hides_of_an_object_does_not_count_as_moved():
    # the pan's handle shows at frame 0 and is behind the gripper at frame 1, where the pan, apart from
    # the lid, shows its wall: the pan has not moved, so the wall the lid's part held is given back
    first = frame(0, [("lid", 10, 10, 30, 30, 0.90), ("lid", 10, 30, 30, 40, 0.95), ("pan", 30, 30, 40, 34, 0.95)])
    later = frame(1, [("lid", 50, 10, 70, 30, 0.80), ("pan", 10, 30, 30, 40, 0.95), ("gripper", 30, 28, 42, 36, 0.7)])
    return_swallowed([first, later])
    assert len(first.points["lid"]) == 20 * 20 and len(first.points["pan"]) == 20 * 10 + 10 * 4


def test_nothing_is_given_to_an_object_seen_best_while_carried():
    # a cup first stands apart (frame 0), is out of view (frame 1), then is held over the target,
    # hiding part of it (frame 2, the cup's best view): the target's surface it comes near at frame 2
    # was never the cup's
    first = frame(0, [("target", 10, 10, 30, 30, 0.90), ("cup", 60, 40, 65, 45, 0.95)])
    hidden = frame(1, [("target", 10, 10, 30, 30, 0.90)])
    held = frame(2, [("target", 10, 10, 25, 30, 0.90), ("cup", 25, 10, 35, 20, 0.90)])
    return_swallowed([first, hidden, held])
    assert len(hidden.points["target"]) == 20 * 20 and "cup" not in hidden.points


def pan_video(wall: tuple, inside: tuple, lid_moves: bool = True) -> list[FrameObservation]:
    """A saucepan cut into two tracks (its wall and, beyond the rim, its inside) and a lid lifted off
    it: the lid covers the pan's top at frame 0 and lies beside it from frame 1 on (or stays put)."""
    lid_at = [(20, 5, 40, 15, 0.85)] + [(55, 40, 75, 55, 0.9) if lid_moves else (20, 5, 40, 15, 0.85)] * 2
    return [frame(i, [("gray_cylinder", *lid_at[i]), wall] + ([inside] if i else [])) for i in range(3)]


WALL = ("black_panel", 20, 20, 40, 30, 0.90)
INSIDE_BEYOND_THE_RIM = ("gray_disc", 20, 10, 40, 20, 0.95)      # 5 cm farther, sharing the rim's border


def test_pieces_of_one_object_that_never_moved_are_joined_under_the_first_label():
    frames = pan_video(WALL, INSIDE_BEYOND_THE_RIM)
    assert static_labels(frames) == {"black_panel", "gray_disc"}
    assert merge_static_pieces(frames) == {"gray_disc": "black_panel"}
    later = frames[2]
    assert list(later.pixels) == ["gray_cylinder", "black_panel"] and "gray_disc" not in later.points
    assert len(later.points["black_panel"]) == later.pixels["black_panel"] == 20 * 10 + 20 * 10
    assert (later.instances[10:30, 20:40] == 2).all() and set(np.unique(later.instances)) == {0, 1, 2}


@pytest.mark.parametrize("inside, lid_moves", [
    # a red piece is not a grey object's
    (("red_box", 20, 10, 40, 20, 0.95), True),
    # sharing a border in the image but farther behind it than either is long: another object
    (("gray_disc", 20, 10, 40, 20, 1.30), True),
    # apart in the image and in depth
    (("gray_disc", 60, 10, 70, 20, 0.90), True),
])
def test_static_tracks_that_are_not_pieces_of_one_object_stay_apart(inside, lid_moves):
    frames = pan_video(WALL, inside, lid_moves)
    assert merge_static_pieces(frames) == {}
    assert {"black_panel", inside[0]} <= set(frames[2].pixels)


def test_a_track_that_moves_is_never_joined_to_what_it_touches():
    # the lid lies on the wall in 3D at frame 0 (touching), then is lifted away
    frames = pan_video(WALL, INSIDE_BEYOND_THE_RIM)
    frames[0] = frame(0, [("gray_cylinder", 20, 10, 40, 20, 0.90), WALL])
    assert "gray_cylinder" not in static_labels(frames)
    assert "gray_cylinder" not in merge_static_pieces(frames)


@pytest.mark.parametrize("hand_over_it, static", [(True, {"black_panel"}), (False, set())])
def test_a_track_hidden_behind_the_hand_in_its_best_view_still_counts_as_static(hand_over_it, static):
    # the wall shows its left end best at frame 1, where the gripper hides its right end: still
    # there; without the gripper, the right end is gone, so the wall moved
    hand = [("gripper", 30, 15, 45, 35, 0.6)] if hand_over_it else []
    frames = [frame(0, [WALL]), frame(1, [("black_panel", 5, 20, 30, 30, 0.90)] + hand)]
    assert static_labels(frames) == static


def test_an_object_absorbed_by_one_of_its_colour_is_given_back():
    # a blue block carried in front of the blue plate (two tracks), then lowered onto a tower before
    # it: the plate's part takes it over and the block's track ends; the plate did not grow
    carried = [frame(i, [("blue_disc", 10, 30, 60, 50, 0.95), ("blue_box", 60, 10 + i, 70, 20 + i, 0.80)])
               for i in range(3)]
    absorbed = [frame(3 + i, [("blue_disc", 10, 30, 60, 50, 0.95), ("blue_disc", 30, 20, 40, 30, 0.85)])
                for i in range(2)]
    return_absorbed(carried + absorbed)
    for later in absorbed:
        assert len(later.points["blue_box"]) == 10 * 10 and len(later.points["blue_disc"]) == 50 * 20
        assert (later.instances[20:30, 30:40] == 2).all()


@pytest.mark.parametrize("other, why", [
    ("blue_box", "the plate uncovered behind where the block stood, once it is out of view, is the plate's"),
    ("red_box", "the plate does not give what it shows to a vanished object of another colour class"),
])
def test_what_a_track_shows_behind_a_vanished_object_or_of_another_colour_is_kept(other, why):
    # the plate around a block standing on it; then the block is gone and the plate shows under it (or,
    # for the red block, a patch of its own colour the plate's part took up elsewhere)
    around = [("blue_disc", 10, 30, 60, 35), ("blue_disc", 10, 45, 60, 50), ("blue_disc", 10, 35, 30, 45),
              ("blue_disc", 40, 35, 60, 45)]
    standing = [frame(i, [(*patch, 0.95) for patch in around] + [(other, 30, 35, 40, 45, 0.90)]) for i in range(3)]
    shown = (30, 20, 40, 30, 0.85) if other == "red_box" else (30, 35, 40, 45, 0.95)
    later = frame(3, [(*patch, 0.95) for patch in around] + [("blue_disc", *shown)])
    before = len(later.points["blue_disc"])
    return_absorbed(standing + [later])
    assert len(later.points["blue_disc"]) == before and other not in later.points, why


PAN_AND_LID = ("gray_cylinder", 10, 10, 30, 30, 0.90)
# a camera looking along the world's +x, level: image right is world -y, image down is world -z
LEVEL_CAMERA = np.array([[0.0, 0.0, 1.0, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 0.2], [0.0, 0.0, 0.0, 1.0]])


def world_look(patches) -> FrameObservation:
    look = frame(0, patches)
    look.points = {label: points @ LEVEL_CAMERA[:3, :3].T + LEVEL_CAMERA[:3, 3] for label, points in look.points.items()}
    look.T_world_camera = LEVEL_CAMERA
    return look


@pytest.mark.parametrize("piece, joined", [
    # a handle reaching back from behind the pan's rim: a 1 px gap in the image, 3 cm farther
    (("black_panel", 31, 15, 37, 19, 0.93), {"black_panel": "gray_cylinder"}),
    # the same piece in front of the pan: something standing before it, not a part going on behind it
    (("black_panel", 31, 15, 37, 19, 0.87), {}),
    # another colour class
    (("red_bar", 31, 15, 37, 19, 0.93), {}),
    # 5 px off the pan's outline: nothing joins them
    (("black_panel", 35, 15, 41, 19, 0.93), {}),
    # as big as a part never is (over PART_RATIO of the pan's pixels)
    (("black_panel", 31, 10, 40, 30, 0.93), {}),
    # a recording's instance names: never joined
    (("handle", 31, 15, 37, 19, 0.93), {}),
    # standing where the pan stands (its bottom as low): a block behind the pan, not a part of it
    (("black_panel", 31, 24, 37, 30, 0.93), {}),
])
def test_a_small_piece_going_on_behind_an_object_of_its_colour_is_joined_to_it_at_one_look(piece, joined):
    whole = ("pan", *PAN_AND_LID[1:]) if piece[0] == "handle" else PAN_AND_LID
    look = world_look([whole, piece])
    assert join_pieces_behind(look) == joined
    if joined:
        assert list(look.pixels) == ["gray_cylinder"] and look.pixels["gray_cylinder"] == 20 * 20 + 6 * 4
        assert len(look.points["gray_cylinder"]) == 20 * 20 + 6 * 4 and set(np.unique(look.instances)) == {0, 1}
    else:
        assert set(look.pixels) == {whole[0], piece[0]}


def test_nothing_is_joined_in_a_frame_without_a_camera_pose():
    look = frame(0, [PAN_AND_LID, ("black_panel", 31, 15, 37, 19, 0.93)])
    assert join_pieces_behind(look) == {} and set(look.pixels) == {"gray_cylinder", "black_panel"}


# with LEVEL_CAMERA, a patch's row v at depth d is at world height 0.2 - (v - 30) d / 100; the support is
# at -0.05: a drawer's front 0.9 m away reaches down to it
SUPPORT_Z = -0.05
DRAWER_FRONT = ("tan_box", 20, 30, 60, 58, 0.9)


@pytest.mark.parametrize("patches, hidden, why", [
    ([DRAWER_FRONT, ("yellow_cylinder", 35, 24, 40, 30, 1.0)], ["yellow_cylinder"],
     "a bottle's top over the drawer, 10 cm behind it: the rest of the bottle is behind the front"),
    ([DRAWER_FRONT, ("yellow_cylinder", 35, 24, 40, 30, 0.85)], [],
     "the same top in front of the drawer: what is under it would show (a carried cup)"),
    ([DRAWER_FRONT, ("red_cylinder", 30, 28, 45, 30, 1.0), ("gray_cylinder", 35, 24, 40, 28, 1.0)], [],
     "a lid behind a pan's front wall touches the pan's rim: it rests on it"),
    ([DRAWER_FRONT, ("yellow_cylinder", 65, 52, 70, 58, 1.0)], [],
     "an object standing on the support beside the drawer"),
    ([DRAWER_FRONT, ("tan_box", 20, 14, 60, 58, 1.1), ("red_box", 35, 24, 40, 30, 1.0)], [],
     "a block in an open drawer, between its front and its back: it stands in the drawer"),
])
def test_an_object_seen_from_some_height_up_with_the_rest_hidden_is_found(patches, hidden, why):
    assert hidden_below(world_look(patches), SUPPORT_Z) == hidden, why


def test_nothing_is_hidden_below_in_a_frame_without_a_camera_pose():
    assert hidden_below(frame(0, [DRAWER_FRONT, ("yellow_cylinder", 35, 24, 40, 30, 1.0)]), SUPPORT_Z) == []


DRAWER = ("tan_box", 40, 40, 75, 58, 1.0)


def carried_toy(frames: int = 4, head_drift_px: int = 0) -> list[FrameObservation]:
    """A toy of two colours (a yellow torso, a skin-coloured head on top of it) carried to the right,
    10 pixels (9 cm) a frame, past a drawer that stands still; the head drifts ``head_drift_px`` a frame
    farther right than the torso (two objects, not one)."""
    out = []
    for i in range(frames):
        u = 5 + 10 * i
        head = u + head_drift_px * i
        out.append(frame(i, [("yellow_box", u, 20, u + 10, 30, 0.9), ("brown_cube", head, 12, head + 10, 20, 0.9),
                             DRAWER]))
    return out


def test_pieces_of_one_carried_object_are_joined_under_the_first_label():
    frames = carried_toy()
    assert static_labels(frames) == {"tan_box"}
    assert merge_moving_pieces(frames) == {"brown_cube": "yellow_box"}
    last = frames[-1]
    assert list(last.pixels) == ["yellow_box", "tan_box"] and "brown_cube" not in last.points
    assert len(last.points["yellow_box"]) == last.pixels["yellow_box"] == 10 * 10 + 10 * 8
    assert set(np.unique(last.instances)) == {0, 1, 2}


@pytest.mark.parametrize("frames", [
    # touching at first, then coming apart 3 pixels (2.7 cm) a frame: two objects
    carried_toy(head_drift_px=3),
    # seen moving together in fewer frames than MOVING_TOGETHER_FRAMES
    carried_toy(frames=2),
], ids=["coming-apart", "too-few-frames"])
def test_moving_tracks_that_are_not_pieces_of_one_object_stay_apart(frames):
    assert merge_moving_pieces(frames) == {}
    assert {"yellow_box", "brown_cube"} <= set(frames[-1].pixels)


def test_a_carried_object_is_not_joined_to_the_still_object_it_touches():
    # the torso passes the drawer's top-left corner, touching it, at frame 3
    frames = carried_toy()
    frames[3] = frame(3, [("yellow_box", 30, 30, 40, 40, 1.0), ("brown_cube", 30, 22, 40, 30, 1.0), DRAWER])
    assert merge_moving_pieces(frames) == {"brown_cube": "yellow_box"}
    assert "tan_box" in frames[3].pixels
