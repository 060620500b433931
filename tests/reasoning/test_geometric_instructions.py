"""The geometric reasoner's task instruction (not a VLM): stacking, pouring and a lid opened or taken off,
told apart by the objects' boxes (grounding/task.py's numbers, written by hand here)."""

from __future__ import annotations

import numpy as np
import pytest

from vlmimic_pipeline.reasoning import queries as q
from vlmimic_pipeline.reasoning.protocol import make_reasoner


def boxed(label: str, first, last=None, peak=None) -> dict:
    """TaskRecognition numbers of one object from (min, max) boxes on the first, last and peak keyframe."""
    last = first if last is None else last
    peak = last if peak is None else peak
    centre = {name: ((np.asarray(box[0]) + np.asarray(box[1])) / 2).tolist()
              for name, box in (("first", first), ("last", last), ("peak", peak))}
    offset = np.subtract(centre["peak"], centre["first"])
    return {"label": label, "first_min": list(first[0]), "first_max": list(first[1]), "first_centre": centre["first"],
            "last_min": list(last[0]), "last_max": list(last[1]), "last_centre": centre["last"],
            "moved_m": float(np.linalg.norm(np.subtract(centre["last"], centre["first"]))),
            "peak_moved_m": float(np.linalg.norm(offset)), "peak_dz_m": float(offset[2]),
            "peak_centre": centre["peak"], "peak_min": list(peak[0]), "peak_max": list(peak[1])}


def instruction(objects: list[dict]) -> str:
    return make_reasoner("geometric").answer(q.TaskRecognition(numbers={"objects": objects})).instruction


BLOCK_START = ([0.40, 0.10, 0.0], [0.45, 0.15, 0.05])
ON_TARGET_BLOCK = ([0.55, -0.02, 0.06], [0.60, 0.03, 0.11])       # on a 6 cm block at (0.575, 0.005)
ON_PLATE = ([0.55, -0.02, 0.012], [0.60, 0.03, 0.062])            # on a 1 cm thin plate there
TARGET_BLOCK = ([0.545, -0.025, 0.0], [0.605, 0.035, 0.06])
PLATE = ([0.50, -0.08, 0.0], [0.66, 0.08, 0.011])


@pytest.mark.parametrize("support, last, expected", [
    (("target_block", TARGET_BLOCK), ON_TARGET_BLOCK, "stack the block on the target_block"),
    (("plate", PLATE), ON_PLATE, "put the block on the plate"),          # a plate is no block: put, not stack
])
def test_putting_a_block_on_a_block_is_stacking(support, last, expected):
    assert instruction([boxed("block", BLOCK_START, last), boxed(support[0], support[1])]) == expected


CUP = ([0.40, -0.03, 0.0], [0.46, 0.03, 0.085])
TARGET_CUP = ([0.54, -0.04, 0.0], [0.62, 0.04, 0.115])


@pytest.mark.parametrize("peak, expected", [
    # held over the target cup's rim (tilted: a wider box), then put back where it stood
    (([0.50, -0.04, 0.13], [0.60, 0.04, 0.22]), "pour from the cup into the target_cup"),
    # taken beside the target cup, not over it, and back
    (([0.40, 0.12, 0.0], [0.46, 0.18, 0.085]), "bring the cup to the target_cup and back"),
])
def test_a_cup_held_over_another_and_put_back_is_a_pour(peak, expected):
    assert instruction([boxed("cup", CUP, CUP, peak), boxed("target_cup", TARGET_CUP)]) == expected


BOX = ([0.45, -0.10, 0.0], [0.65, 0.10, 0.09])
LID = ([0.45, -0.10, 0.10], [0.65, 0.10, 0.11])


@pytest.mark.parametrize("lid_last, expected", [
    # swung up about a hinge at the box's far edge: it still stands at the rim, a little apart in the box
    (([0.655, -0.10, 0.10], [0.67, 0.10, 0.30]), "open the lid of the box"),
    # lifted off and set down on the table, touching the box's side
    (([0.65, -0.10, 0.0], [0.85, 0.10, 0.01]), "take the lid off the box"),
])
def test_a_lid_that_stays_up_at_the_rim_was_opened_one_set_down_was_taken_off(lid_last, expected):
    assert instruction([boxed("lid", LID, lid_last), boxed("box", BOX)]) == expected


CAP = ([0.527, 0.155, 0.030], [0.589, 0.225, 0.045])     # a button's cap on its base
BASE = ([0.477, 0.103, 0.0], [0.614, 0.240, 0.033])


@pytest.mark.parametrize("peak, expected", [
    # pressed 15 mm: the box follows the cap down
    (([0.527, 0.155, 0.015], [0.589, 0.225, 0.030]), "press the cap"),
    # pressed under the fingers: only a corner stays in view, its top 10 mm lower; the box's centre
    # shifts 18 mm, mostly sideways, yet stays within the cap's first footprint (a pixel demo's numbers)
    (([0.527, 0.155, 0.033], [0.575, 0.193, 0.035]), "press the cap"),
    # pushed 2 cm sideways: it leaves its footprint
    (([0.547, 0.155, 0.030], [0.609, 0.225, 0.045]), "nudge the cap"),
])
def test_a_cap_whose_top_came_down_within_its_footprint_was_pressed(peak, expected):
    assert instruction([boxed("cap", CAP, CAP, peak), boxed("base", BASE)]) == expected


OPEN_DRAWER = ([0.40, -0.10, 0.16], [0.70, 0.10, 0.29])
CLOSED_DRAWER = ([0.53, -0.10, 0.16], [0.60, 0.10, 0.29])
BLOCK_IN_DRAWER = ([0.45, -0.02, 0.18], [0.49, 0.02, 0.22])


@pytest.mark.parametrize("seen_with, expected", [
    # last seen in the drawer while it was open: put in it, though the drawer was pushed shut after
    ({"drawer": {"min": OPEN_DRAWER[0], "max": OPEN_DRAWER[1]}}, "put the block in the drawer"),
    # without the drawer's box of that moment only the closed drawer is known: the block ended up high
    ({}, "pick up the block"),
])
def test_an_object_hidden_at_the_end_relates_to_the_others_as_they_were_when_last_seen(seen_with, expected):
    block = {**boxed("block", BLOCK_START, BLOCK_IN_DRAWER), "others_at_last": seen_with}
    drawer = boxed("drawer", CLOSED_DRAWER, CLOSED_DRAWER, OPEN_DRAWER)
    assert instruction([block, drawer]) == expected


TOWER_PLATE = ([0.42, -0.11, 0.0], [0.59, 0.05, 0.016])
STARTS = {"red_block": ([0.32, 0.19, 0.0], [0.37, 0.23, 0.045]),
          "green_block": ([0.41, -0.25, 0.0], [0.46, -0.20, 0.045]),
          "blue_block": ([0.51, 0.17, 0.0], [0.55, 0.22, 0.045])}
# the tower seen from the camera: each lower block shows a sliver beside the one on it (its centre off that one's)
TOWER = {"red_block": ([0.49, -0.057, 0.018], [0.53, -0.040, 0.062]),
         "green_block": ([0.485, -0.061, 0.063], [0.522, -0.037, 0.107]),
         "blue_block": ([0.489, -0.059, 0.109], [0.541, -0.006, 0.152])}


@pytest.mark.parametrize("moved", [["red_block", "green_block", "blue_block"], ["red_block", "green_block"]])
def test_moved_blocks_left_one_on_another_are_a_tower_stacked_on_what_the_bottom_one_stands_on(moved):
    blocks = [boxed(label, STARTS[label], TOWER[label] if label in moved else STARTS[label]) for label in STARTS]
    expected = {3: "stack the red_block, the green_block and the blue_block on the plate",
                2: "stack the red_block and the green_block on the plate"}[len(moved)]
    assert instruction([*blocks, boxed("plate", TOWER_PLATE)]) == expected


def test_a_block_on_a_sliver_of_another_whose_footprint_it_mostly_covers_is_on_it():
    """Stacking onto an unmoved block seen only in part (the one put on it hides the rest)."""
    target = ([0.485, -0.061, 0.0], [0.522, -0.037, 0.06])
    block = boxed("block", BLOCK_START, ([0.489, -0.059, 0.061], [0.541, -0.006, 0.105]))
    assert instruction([block, boxed("target_block", target)]) == "stack the block on the target_block"


@pytest.mark.parametrize("cap_last, expected", [
    # its top 10 mm down at the end, within its footprint: pressed, though the base's box shifted further
    (([0.528, 0.156, 0.030], [0.590, 0.226, 0.035]), "press the cap"),
    # back up at the end: the base's shift is all there is to tell
    (CAP, "nudge the base"),
])
def test_a_pressed_cap_is_what_was_done_when_the_base_beside_it_shifts_further_under_the_hand(cap_last, expected):
    # at the cap's peak keyframe the fingers hide a side of it: its box leaves its footprint sideways
    cap = boxed("cap", CAP, cap_last, ([0.537, 0.160, 0.030], [0.599, 0.226, 0.036]))
    # the hand hides the base's near half: its box's centre shifts 17 mm, its first and last boxes alike
    base = boxed("base", BASE, BASE, ([0.477, 0.137, 0.0], [0.614, 0.240, 0.033]))
    assert instruction([cap, base]) == expected


TARGET = ([0.52, 0.17, 0.0], [0.57, 0.22, 0.15])


@pytest.mark.parametrize("hand_nearest_m, shifted, expected", [
    (0.0, False, "reach the target"),             # nothing moved; the hand ended at the target
    (0.026, True, "reach the target"),            # it shifted 5 mm under the hand, which came 26 mm near
    (0.10, False, "no object was moved"),         # the hand stayed 10 cm away
    (0.10, True, "nudge the target"),
    (None, True, "nudge the target"),             # no hand known
])
def test_the_hand_coming_to_an_object_that_barely_moves_reaches_it(hand_nearest_m, shifted, expected):
    peak = ([0.525, 0.17, 0.0], [0.575, 0.22, 0.15]) if shifted else TARGET
    target = boxed("target", TARGET, TARGET, peak)
    if hand_nearest_m is not None:
        target["hand_nearest_m"] = hand_nearest_m
    assert instruction([target]) == expected


@pytest.mark.parametrize("last, expected", [
    # box and lid of one colour are one object: its top rose 19 cm, its bottom stayed: the lid swung up
    (([0.369, -0.179, 0.010], [0.658, 0.098, 0.305]), "open the blue_box"),
    # all of it 19 cm up: picked up
    (([0.350, -0.183, 0.206], [0.579, 0.082, 0.302]), "pick up the blue_box"),
])
def test_an_object_that_rose_with_its_bottom_where_it_stood_was_opened_not_picked_up(last, expected):
    assert instruction([boxed("blue_box", ([0.350, -0.183, 0.016], [0.579, 0.082, 0.112]), last)]) == expected


MICROWAVE = ([0.561, -0.197, 0.029], [0.838, 0.140, 0.235])
DOOR = ([0.517, -0.096, 0.027], [0.560, 0.131, 0.230])          # 1 mm in front of the body: boxes of what was seen


def test_a_door_a_millimetre_off_the_body_it_closes_is_in_it_and_swung_away_opened():
    door = boxed("door", DOOR, ([0.341, -0.017, 0.026], [0.528, 0.128, 0.230]))
    assert instruction([boxed("microwave", MICROWAVE), door]) == "open the door"


def test_a_block_in_a_drawer_in_a_cabinet_is_put_in_the_drawer():
    cabinet = boxed("cabinet", ([0.58, -0.16, 0.01], [0.87, 0.20, 0.32]))
    drawer = boxed("drawer", OPEN_DRAWER)
    block = boxed("block", BLOCK_START, ([0.59, -0.02, 0.18], [0.63, 0.02, 0.22]))     # in both boxes
    assert instruction([cabinet, drawer, block]) == "put the block in the drawer"


def test_a_block_set_beside_another_in_a_drawer_is_in_the_drawer_not_in_the_other_block():
    drawer = boxed("drawer", OPEN_DRAWER)
    red = boxed("red_block", ([0.45, -0.06, 0.175], [0.49, -0.02, 0.22]))
    green = boxed("green_block", BLOCK_START, ([0.45, -0.018, 0.175], [0.488, 0.02, 0.215]))    # 2 mm beside it
    assert instruction([drawer, red, green]) == "put the green_block in the drawer"


def test_a_block_whose_last_view_is_a_sliver_beside_another_block_is_not_in_that_block():
    """The drawer's front hides all but a sliver of the green block set beside the red one (tidy seed 4)."""
    drawer = boxed("drawer", OPEN_DRAWER)
    red = boxed("red_block", ([0.32, 0.21, 0.0], [0.375, 0.263, 0.045]), ([0.528, 0.013, 0.176], [0.582, 0.063, 0.217]))
    green = boxed("green_block", ([0.288, -0.299, 0.0], [0.338, -0.251, 0.045]),
                  ([0.513, 0.002, 0.211], [0.525, 0.038, 0.217]), ([0.40, 0.0, 0.25], [0.45, 0.05, 0.30]))
    assert instruction([drawer, red, green]) == "put the green_block in the drawer"


def test_a_part_of_a_toy_carried_with_it_is_not_what_the_toy_was_put_in():
    """Pixels see a toy's coloured parts as objects; at the end the base part's box holds the top's, but it
    travelled as far, so the drawer that stayed where it was is the container (put_toy seed 2)."""
    drawer = boxed("drawer", OPEN_DRAWER)
    base = boxed("toy_base", ([0.30, -0.30, 0.0], [0.36, -0.24, 0.06]), ([0.57, -0.03, 0.17], [0.63, 0.03, 0.23]))
    top = boxed("toy_top", ([0.32, -0.28, 0.06], [0.34, -0.26, 0.08]), ([0.59, -0.01, 0.19], [0.61, 0.01, 0.21]),
                ([0.60, 0.00, 0.40], [0.62, 0.02, 0.42]))    # lifted high over the drawer
    assert instruction([drawer, base, top]) == "put the toy_top in the drawer"


def test_where_every_container_moved_along_the_largest_is_named():
    """A track that began on a toy part and ended on the drawer travelled as far as the toy (put_toy seed 2
    with pixels): still "in" it, after containers that stayed, and the largest carrier before a part."""
    part = boxed("toy_part", ([0.30, -0.30, 0.0], [0.36, -0.24, 0.06]), ([0.57, -0.03, 0.17], [0.63, 0.03, 0.23]))
    swapped = boxed("swapped_drawer", ([0.30, -0.24, 0.0], [0.33, -0.20, 0.03]), OPEN_DRAWER)
    top = boxed("toy_top", ([0.32, -0.28, 0.06], [0.34, -0.26, 0.08]), ([0.59, -0.01, 0.19], [0.61, 0.01, 0.21]),
                ([0.60, 0.00, 0.40], [0.62, 0.02, 0.42]))
    assert instruction([part, swapped, top]) == "put the toy_top in the swapped_drawer"
