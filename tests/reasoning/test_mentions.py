"""Reading the objects an instruction mentions, and matching them by order to a demonstration's roles."""

from __future__ import annotations

import pytest

from vlmimic_pipeline.reasoning.geometric import match_roles, match_roles_or_pairs, size_profile
from vlmimic_pipeline.reasoning.mentions import Mention, asked_roles, colour_likeness, mentions

BLOCK, BIG_CUBE, PLATE = [0.045, 0.045, 0.045], [0.056, 0.056, 0.056], [0.2, 0.2, 0.01]


@pytest.mark.parametrize("text, expected", [
    ("put the purple block on the plate", [("purple", "box"), (None, "disc")]),
    ("put the red_box on the blue_disc", [("red", "box"), ("blue", "disc")]),
    ("stack the yellow block on the pink block", [("yellow", "box"), ("pink", "box")]),
    ("put the tomato soup can on the plate", [(None, "cylinder"), (None, "disc")]),
    # "the beads" and "the toilet seat" say neither colour nor shape: left out
    ("pour the beads from the green cup into the black cup", [("green", "cylinder"), ("black", "cylinder")]),
    ("lift the toilet seat", []),
    ("put the first block in the drawer, close it, and the second block on the plate",
     [(None, "box"), (None, "panel"), (None, "box"), (None, "disc")]),
    ("reach the grey target", [("gray", None)]),
    ("put the white_bar_2 on the green_slab", [("white", "bar"), ("green", "slab")]),
])
def test_mentions_read_colour_and_shape_in_order(text, expected):
    assert [(m.colour, m.shape) for m in mentions(text)] == expected


def test_roles_are_matched_to_mentions_by_order():
    assert asked_roles("stack the yellow block on the pink block",
                       ["stack the red_box on the green_cylinder"]) == {"red_box": 0, "green_cylinder": 1}


def test_a_demonstration_mentioning_another_number_of_objects_tells_nothing():
    assert asked_roles("put the purple block on the plate", ["pick up the red_box"]) == {}
    # ... but a later instruction of the same demonstrations may
    assert asked_roles("put the purple block on the plate",
                       ["pick up the red_box", "put the red_box on the blue_disc"]) == {"red_box": 0, "blue_disc": 1}


@pytest.mark.parametrize("asked, seen, expected", [
    ("red", "red", 1.0), ("red", "orange", 0.5), ("pink", "red", 0.5), ("red", "green", 0.0),
    ("black", "gray", 0.5), ("white", "red", 0.0), ("tan", "brown", 0.5), ("brown", "blue", 0.0),
])
def test_colour_likeness_allows_the_next_hue_band(asked, seen, expected):
    assert colour_likeness(asked, seen) == expected


def test_the_colour_asked_for_outweighs_a_closer_size():
    """An unseen block scaled down beside a distractor cube of the demonstrated size: the instruction's
    colour picks the block; without it the size picks the cube."""
    scene = {"black_box": size_profile([0.034, 0.034, 0.034]), "cyan_box": size_profile(BLOCK),
             "white_disc": size_profile(PLATE)}
    roles = {"red_box": size_profile(BLOCK), "blue_disc": size_profile(PLATE)}
    asked = {"red_box": Mention("black block", "black", "box"), "blue_disc": Mention("plate", None, "disc")}
    assert match_roles(list(roles), list(scene), roles, scene)["red_box"][0] == "cyan_box"
    assert match_roles(list(roles), list(scene), roles, scene, asked=asked)["red_box"][0] == "black_box"


def test_two_roles_the_instruction_mentions_apart_are_not_seen_as_one_object():
    """A pair seen as one object (a door in its frame) is no reading of "the soup can on the red block":
    the instruction names two objects, so the slave does not go to the master's object."""
    roles = {"red_box": size_profile(BLOCK), "green_box": size_profile(BIG_CUBE)}
    scene = {"red_box": size_profile(BIG_CUBE), "white_cylinder": size_profile([0.05, 0.05, 0.06])}
    pairs = [["red_box", "green_box", size_profile(BIG_CUBE)]]
    asked = {"red_box": Mention("tomato soup can", None, "cylinder"), "green_box": Mention("red block", "red", "box")}
    unasked = match_roles_or_pairs(list(roles), list(scene), roles, scene, pairs, across_scenes=True)
    assert unasked["red_box"][0] == unasked["green_box"][0] == "red_box"
    matched = match_roles_or_pairs(list(roles), list(scene), roles, scene, pairs, across_scenes=True, asked=asked)
    assert matched["green_box"][0] == "red_box"
    assert matched["red_box"][0] == "white_cylinder"


def test_reaching_asks_for_what_a_nudge_shows():
    from vlmimic_pipeline.reasoning.geometric import actions_of

    assert actions_of("reach the pink target") == actions_of("nudge the orange_cylinder") == {"touch"}
