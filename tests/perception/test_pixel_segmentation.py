"""The "pixels" segmenter on tiny synthetic RGB-D frames: plane removal, colour parts, names, tracks."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from vlmimic_pipeline.perception.pixel_segmentation import (
    COLOURS, colour_classes, fit_support_plane, resolve_name, shape_name)
from vlmimic_pipeline.perception.segmentation import SEGMENTERS, make_segmenter

W, H = 80, 60
F = 100.0
K = np.array([[F, 0, W / 2], [0, F, H / 2], [0, 0, 1.0]])
TABLE_Z = 1.0                 # the camera looks straight down at a table 1 m away
TABLE_RGB = (184, 148, 107)


def scene(objects, index: int = 0):
    """A frame of boxes standing on the table: objects = [(u0, v0, u1, v1, height_m, rgb)]."""
    depth = np.full((H, W), TABLE_Z, np.float32)
    color = np.zeros((H, W, 3), np.uint8)
    color[:] = TABLE_RGB
    for u0, v0, u1, v1, height, rgb in objects:
        depth[v0:v1, u0:u1] = TABLE_Z - height
        color[v0:v1, u0:u1] = rgb
    return SimpleNamespace(index=index, color=color, depth_m=depth, K=K, T_world_camera=None, instances=None)


RED, BLUE, WHITE = (217, 31, 26), (64, 115, 217), (242, 242, 242)


@pytest.mark.parametrize("rgb, name", [((217, 31, 26), "red"), ((64, 115, 217), "blue"), ((242, 242, 242), "white"),
                                       ((20, 20, 22), "black"), ((140, 97, 56), "brown"), ((204, 168, 115), "tan"),
                                       ((40, 200, 40), "green")])
def test_colour_classes(rgb, name):
    image = np.zeros((2, 2, 3), np.uint8)
    image[:] = rgb
    assert COLOURS[colour_classes(image)[0, 0]] == name


def test_support_plane_is_found_and_faces_the_camera():
    rng = np.random.default_rng(0)
    xy = rng.uniform(-0.3, 0.3, (3000, 2))
    table = np.column_stack([xy, np.full(len(xy), TABLE_Z)])
    clutter = rng.uniform([-0.1, -0.1, 0.8], [0.1, 0.1, 0.95], (600, 3))
    plane = fit_support_plane(np.concatenate([table, clutter]))
    assert plane.normal @ np.array([0, 0, -1.0]) == pytest.approx(1.0, abs=1e-3)
    assert plane.height(np.array([[0.0, 0.0, 0.9]]))[0] == pytest.approx(0.1, abs=1e-3)


def test_pixels_is_registered_and_not_privileged():
    assert "pixels" in SEGMENTERS
    assert make_segmenter("pixels").privileged is False


def test_objects_are_named_by_colour_and_shape_and_ignore_recorded_labels():
    frame = scene([(10, 10, 20, 20, 0.1, RED), (40, 30, 70, 55, 0.01, BLUE)])
    masks = make_segmenter("pixels").masks(frame, {1: "block", 2: "plate"})
    assert set(masks) == {"red_box", "blue_slab"}
    assert masks["red_box"].sum() == 100
    assert not (masks["red_box"] & masks["blue_slab"]).any()


def test_a_white_decal_joins_the_coloured_object_it_sits_on():
    frame = scene([(30, 20, 60, 50, 0.012, BLUE), (38, 28, 52, 42, 0.0121, WHITE)])
    masks = make_segmenter("pixels").masks(frame)
    assert list(masks) == ["blue_slab"]
    assert masks["blue_slab"].sum() == 30 * 30


def test_a_track_keeps_its_name_through_occlusion_and_motion():
    segmenter = make_segmenter("pixels")
    first = segmenter.masks(scene([(10, 10, 20, 20, 0.1, RED)], 0))
    hidden = segmenter.masks(scene([], 1))
    moved = segmenter.masks(scene([(22, 14, 32, 24, 0.1, RED)], 2))
    assert list(first) == ["red_box"] and hidden == {} and list(moved) == ["red_box"]


def test_same_looking_objects_get_distinct_names():
    masks = make_segmenter("pixels").masks(scene([(5, 5, 15, 15, 0.1, RED), (60, 40, 70, 50, 0.1, RED)]))
    assert sorted(masks) == ["red_box", "red_box_2"]


def test_excluded_pixels_are_left_out():
    frame = scene([(10, 10, 20, 20, 0.1, RED), (40, 30, 60, 50, 0.1, BLUE)])
    exclude = np.zeros((H, W), bool)
    exclude[30:50, 40:60] = True
    assert list(make_segmenter("pixels").masks(frame, exclude=exclude)) == ["red_box"]


@pytest.mark.parametrize("extents, round_, expected", [
    ((0.18, 0.18, 0.015), True, "disc"), ((0.2, 0.15, 0.01), False, "slab"), ((0.045, 0.045, 0.045), False, "box"),
    ((0.3, 0.02, 0.12), False, "panel"), ((0.12, 0.015, 0.015), False, "bar"), ((0.06, 0.06, 0.1), True, "cylinder")])
def test_shape_name(extents, round_, expected):
    rng = np.random.default_rng(1)
    p = rng.uniform(-0.5, 0.5, (4000, 3))
    if round_:
        p = p[np.hypot(p[:, 0], p[:, 1]) <= 0.5]
    points = p * np.asarray(extents)
    points[:, 2] = TABLE_Z - (points[:, 2] + extents[2] / 2)        # camera frame: up is -z
    plane = fit_support_plane(np.column_stack([rng.uniform(-1, 1, (500, 2)), np.full(500, TABLE_Z)]))
    assert shape_name(points, plane) == expected


@pytest.mark.parametrize("phrase, expected", [("the red block", "red_box"), ("plate", "blue_disc"),
                                              ("the blue plate", "blue_disc"), ("green thing", None)])
def test_resolve_name(phrase, expected):
    assert resolve_name(phrase, ["red_box", "blue_disc", "red_cylinder_2"]) == expected


GREEN, BLACK = (40, 200, 40), (20, 20, 22)


def test_a_small_part_first_seen_attached_to_an_object_is_part_of_it():
    # a red tab flush with the side of a green box (a toilet seat's tab): one object, first sight and after
    segmenter = make_segmenter("pixels")
    box, tab = (30, 20, 60, 50, 0.05, GREEN), (60, 30, 64, 40, 0.05, RED)
    first = segmenter.masks(scene([box, tab], 0))
    later = segmenter.masks(scene([box, tab], 1))
    assert list(first) == ["green_slab"] and list(later) == ["green_slab"]
    assert first["green_slab"].sum() == later["green_slab"].sum() == 30 * 30 + 4 * 10


def test_an_object_seen_apart_first_stays_apart_when_it_touches_another():
    segmenter = make_segmenter("pixels")
    segmenter.masks(scene([(30, 20, 60, 50, 0.05, GREEN), (62, 30, 66, 40, 0.05, RED)], 0))
    touching = segmenter.masks(scene([(30, 20, 60, 50, 0.05, GREEN), (60, 30, 64, 40, 0.05, RED)], 1))
    assert sorted(touching) == ["green_slab", "red_panel"]


def test_a_neutral_object_put_down_on_a_coloured_one_keeps_its_track():
    # a black bar (a knife) beside a blue board, then lying on it: not the board's decor
    segmenter = make_segmenter("pixels")
    board = (30, 20, 60, 50, 0.012, BLUE)
    beside = segmenter.masks(scene([board, (18, 25, 28, 28, 0.008, BLACK)], 0))
    on_it = segmenter.masks(scene([board, (31, 25, 41, 28, 0.0125, BLACK)], 1))
    assert sorted(beside) == sorted(on_it) == ["black_bar", "blue_slab"]
    assert on_it["black_bar"].sum() == 10 * 3


BROWN, PALE = (140, 97, 56), (226, 230, 222)


def test_a_broad_neutral_panel_in_a_coloured_frame_is_an_object_of_its_own():
    # a pale door (30 x 20 cm) flush in a brown frame: broader than decor, so not the frame's
    masks = make_segmenter("pixels").masks(scene([(20, 15, 60, 45, 0.05, BROWN), (25, 20, 55, 40, 0.05, PALE)]))
    assert len(masks) == 2
    assert sorted(int(m.sum()) for m in masks.values()) == [30 * 20, 40 * 30 - 30 * 20]



GRAY = (128, 128, 130)


def test_a_handle_at_a_wide_panels_far_edge_stays_with_it_as_the_panel_turns():
    # a white panel with a black handle standing 3 cm off its right end (a depth step: two parts); the
    # panel then shows more of itself to the left (a door turning), until its centroid is further from
    # the handle than the gate: the handle still touches where the panel's track was, so it stays
    segmenter = make_segmenter("pixels")
    handle = (48, 26, 54, 34, 0.08, BLACK)
    frames = [segmenter.masks(scene([(left, 24, 48, 36, 0.05, WHITE), handle], i))
              for i, left in enumerate((30, 20, 10))]
    assert all(list(masks) == list(frames[0]) for masks in frames) and len(frames[0]) == 1
    assert frames[-1][next(iter(frames[-1]))][27:33, 49:53].all()


def test_a_fragment_that_stays_put_is_matched_where_its_track_was_before_the_frame():
    # a gray bar beside a white box is a fragment of the box's track; the box then moves away, taking
    # the track's centroid beyond the gate from the bar, which is matched against where it was
    segmenter = make_segmenter("pixels")
    bar = (46, 20, 50, 30, 0.05, GRAY)
    segmenter.masks(scene([(30, 20, 40, 30, 0.05, WHITE), bar], 0))
    moved = segmenter.masks(scene([(20, 20, 30, 30, 0.05, WHITE), bar], 1))
    assert len(moved) == 1
    assert next(iter(moved.values()))[21:29, 47:49].all()


def test_what_a_moving_neutral_object_uncovers_is_not_taken_for_it():
    # a white box stands on its own beside a blue board; it moves a little and a black strip of its
    # size shows next to it on the board (the shaded inside a door uncovers in its frame): the strip
    # is the board's decor, the box keeps its track alone
    segmenter = make_segmenter("pixels")
    board = (20, 20, 60, 50, 0.012, BLUE)
    before = segmenter.masks(scene([board, (8, 30, 16, 38, 0.05, WHITE)], 0))
    after = segmenter.masks(scene([board, (6, 30, 14, 38, 0.05, WHITE), (21, 30, 29, 38, 0.0125, BLACK)], 1))
    assert sorted(before) == sorted(after) == ["blue_slab", "white_box"]
    assert after["white_box"].sum() == before["white_box"].sum()
    assert after["blue_slab"].sum() == 40 * 30


def test_a_standing_neutral_object_cut_in_two_keeps_both_pieces():
    # a white box stands alone; a blue bar flush with its top then lies across it (a cup tilted over
    # another): both white pieces are where the box was, so neither becomes the bar's decor
    segmenter = make_segmenter("pixels")
    segmenter.masks(scene([(30, 20, 46, 32, 0.05, WHITE)], 0))
    cut = segmenter.masks(scene([(30, 20, 46, 32, 0.05, WHITE), (36, 18, 40, 34, 0.05, BLUE)], 1))
    white = next(label for label in cut if label.startswith("white"))
    blue = next(label for label in cut if label.startswith("blue"))
    assert cut[white][21:31, 31:35].all() and cut[white][21:31, 41:45].all()
    assert not cut[blue][:, :36].any() and not cut[blue][:, 40:].any()


BLACK, STEEL = (20, 20, 22), (199, 204, 214)


def test_a_thin_blade_lying_on_the_table_is_part_of_the_handle_it_sticks_out_of():
    # a knife: a black handle 1.8 cm tall and a steel blade 3 mm thick, too low for the height test
    frame = scene([(10, 25, 30, 31, 0.018, BLACK), (30, 25, 60, 31, 0.003, STEEL)])
    masks = make_segmenter("pixels").masks(frame)
    assert len(masks) == 1
    (mask,) = masks.values()
    # the whole blade, and the handle but for its rim (a neutral part stops at its own depth steps)
    assert mask[25:31, 30:60].all() and mask[26:30, 11:29].all()


BOARD_FOOT = (10, 23, 30, 24, 0.0, STEEL)    # the board's lit lower edge, at the table's level, off its colour


@pytest.mark.parametrize("foot", [(), (BOARD_FOOT,)], ids=["blade", "blade and the board's foot"])
def test_a_blade_between_its_handle_and_a_board_joins_the_handle(foot):
    # the blade's tip lies against a white board's side, its other end in the handle: it shares a
    # longer border with the board (16 px to 12), but continues the handle's line and would stand out
    # of the board's side at a right angle
    board, blade = (10, 10, 60, 24, 0.015, WHITE), (30, 24, 34, 44, 0.003, STEEL)
    handle = (29, 44, 35, 56, 0.018, BLACK)
    masks = make_segmenter("pixels").masks(scene([board, blade, handle, *foot]))
    assert len(masks) == 2
    knife = next(mask for mask in masks.values() if mask[50, 32])
    board_mask = next(mask for mask in masks.values() if mask[15, 40])
    # nothing of the board's top; of its foot at most the pixels next to the blade (LINE_REACH_PX)
    assert knife[24:44, 30:34].all() and not knife[:23].any() and knife[23].sum() <= 4
    assert not board_mask[24:].any()


@pytest.mark.parametrize("strip, why", [
    ((50, 50, 70, 56, 0.003, STEEL), "a flat piece that touches nothing standing is no object (a stain)"),
    ((20, 20, 21, 40, 0.0, STEEL), "a fringe a pixel wide is an edge blended into the table"),
])
def test_flat_pieces_that_are_no_part_of_an_object_are_left_out(strip, why):
    masks = make_segmenter("pixels").masks(scene([(10, 20, 20, 40, 0.05, RED), strip]))
    assert len(masks) == 1, why
    assert next(iter(masks.values())).sum() == 10 * 20, why


TAN, BROWN = (204, 168, 115), (140, 97, 56)


@pytest.mark.parametrize("line, kept, why", [
    ((30, 30, 31, 58, 0.04, TAN), 4, "a line 1 px wide running 28 px off the front is an edge blended into the "
                                     "table (a cabinet's outline): only its first pixels stay the front's"),
    ((30, 30, 32, 58, 0.04, TAN), 8, "2 px wide: the same"),
    ((30, 30, 31, 33, 0.04, TAN), 3, "3 px long: a sliver of the front's own surface, kept whole"),
])
def test_a_long_coloured_line_off_a_part_is_not_that_part(line, kept, why):
    # a tan drawer front (30 x 10 px) in a brown cabinet, a tan line hanging from its lower edge
    frame = scene([(20, 10, 60, 58, 0.04, BROWN), (20, 20, 50, 30, 0.04, TAN), line])
    masks = make_segmenter("pixels").masks(frame)
    tan = next(mask for label, mask in masks.items() if label.startswith("tan"))
    assert tan.sum() == 30 * 10 + kept, why
    assert tan[30 + kept:, :].sum() == 0, why


def test_a_flat_piece_beside_the_hand_is_left_out():
    # the fingertips come down to the table beside the cup they grasp: what of them the hand's mask
    # misses lies at the table's level, off its colour, touching the cup
    frame = scene([(10, 20, 20, 40, 0.05, RED), (20, 26, 26, 34, 0.002, STEEL)])
    hand = np.zeros((H, W), bool)
    hand[24:36, 27:40] = True
    masks = make_segmenter("pixels").masks(frame, exclude=hand)
    assert len(masks) == 1 and next(iter(masks.values())).sum() == 10 * 20


CHARCOAL_LIT, CHARCOAL_SHADED, GREEN = (64, 71, 86), (37, 41, 49), (40, 160, 60)


def sloped_body_with_level_top(top_rgb):
    """A body whose level top (30 cm up) reads as another colour class than its sloped, shaded side."""
    frame = scene([(5, 10, 30, 50, 0.30, top_rgb), (30, 10, 60, 50, 0.30, CHARCOAL_SHADED)])
    frame.depth_m[10:50, 30:60] = TABLE_Z - np.linspace(0.30, 0.10, 30, dtype=np.float32)[None, :]
    return frame


@pytest.mark.parametrize("top_rgb, objects", [
    (CHARCOAL_LIT, 1),   # one charcoal cabinet: its lit top reads blue, its side black, one tint
    (GREEN, 2),          # a green lid of its own on the charcoal body
])
def test_a_raised_level_face_of_the_same_tint_joins_the_body_it_borders(top_rgb, objects):
    assert [COLOURS[i] for i in np.unique(colour_classes(np.array([[CHARCOAL_LIT, CHARCOAL_SHADED]], np.uint8)))] \
        == ["black", "blue"]
    masks = make_segmenter("pixels").masks(sloped_body_with_level_top(top_rgb))
    assert len(masks) == objects, list(masks)


def test_a_level_board_does_not_join_a_dark_piece_of_its_tint_held_above_it():
    # a green board 3 cm up, and beside it a dark green piece (it reads black) rising from its edge
    frame = scene([(5, 10, 40, 50, 0.03, (40, 120, 50)), (40, 20, 60, 40, 0.03, (15, 45, 19))])
    frame.depth_m[20:40, 40:60] = TABLE_Z - np.linspace(0.03, 0.08, 20, dtype=np.float32)[None, :]
    assert len(make_segmenter("pixels").masks(frame)) == 2


def block_in_front_of_plate(block_height: float = 0.045, bridge: bool = False, plate_from_row: int = 10):
    """A blue plate (1 cm thin) and, nearer the camera, a blue block that hides the table between them:
    in the image the two meet; in depth the block's top is 3.5 cm above the plate's. ``bridge``: a
    blue ramp joins them at one side, as a drawer's sides join its front to its inside.
    ``plate_from_row``: 20 brings the plate's centre within a track's gate of the block's."""
    frame = scene([(10, plate_from_row, 50, 30, 0.01, BLUE), (20, 30, 40, 45, block_height, BLUE)])
    # the block's near face, seen at a slant, reaches down to the table
    frame.depth_m[45:50, 20:40] = TABLE_Z - np.linspace(block_height, 0.002, 5, dtype=np.float32)[:, None]
    frame.color[45:50, 20:40] = BLUE
    if bridge:
        frame.depth_m[30:45, 40:44] = TABLE_Z - np.linspace(0.01, block_height, 15, dtype=np.float32)[:, None]
        frame.color[30:45, 40:44] = BLUE
    return frame


@pytest.mark.parametrize("frame, objects, why", [
    (block_in_front_of_plate(), 2, "a block and a plate of one colour that meet only in the image"),
    (block_in_front_of_plate(plate_from_row=20), 2, "the same, their centres nearer than a track's gate"),
    (block_in_front_of_plate(bridge=True), 1, "one object whose faces continue into each other at a side"),
])
def test_one_colour_is_split_where_it_meets_only_across_a_depth_step(frame, objects, why):
    masks = make_segmenter("pixels").masks(frame)
    assert len(masks) == objects, (why, list(masks))


def test_a_raised_piece_across_a_depth_step_stays_with_what_it_is_seen_with():
    # a blue piece 20 cm up beside a blue box on the table, 5 cm above its top: a drawer's inside showing
    # over its front panel, not an object standing on the support
    frame = scene([(10, 10, 50, 30, 0.25, BLUE), (10, 30, 50, 50, 0.20, BLUE)])
    assert len(make_segmenter("pixels").masks(frame)) == 1


def _with_gap(frame, rows, cols, rgb, near_depth, step_m):
    """``frame`` with a window cut into an object at rows x cols: through it shows a surface of colour
    ``rgb`` that begins at ``near_depth`` at the window's right edge and goes ``step_m`` deeper each pixel
    leftwards (a cabinet's side seen past a drawer handle at a grazing angle: it meets the front in depth)."""
    width = cols.stop - cols.start
    frame.depth_m[rows, cols] = near_depth + step_m * np.arange(width)[::-1]
    frame.color[rows, cols] = rgb
    return frame


@pytest.mark.parametrize("step_m, expected, why", [
    (0.011, {"tan": 30 * 30 - 72}, "what shows through a gap, 7 cm behind the front on median, is neither "
                                    "the front's part nor an object to track"),
    (0.0, {"tan": 30 * 30}, "a brown bar level with the front it sits on is the front's part"),
])
def test_a_piece_seen_through_a_gap_is_no_part_of_the_object_around_it(step_m, expected, why):
    # steps under depth_edges' jump: the piece is a part of its own, not all edge pixels
    frame = scene([(30, 20, 60, 50, 0.2, TAN)])
    frame = _with_gap(frame, slice(30, 36), slice(40, 52), BROWN, TABLE_Z - 0.2 + 0.005, step_m)
    masks = make_segmenter("pixels").masks(frame)
    assert {label.split("_")[0]: int(mask.sum()) for label, mask in masks.items()} == expected, why



@pytest.mark.parametrize("lid_height, joined, why", [
    (0.07, True, "gray level with the green rim it borders is the pan's decor (a plate's white centre), "
                 "though it has more pixels than the green"),
    (0.08, False, "gray 1 cm over the rim is a lid resting on the pan: an object of its own"),
])
def test_a_bigger_neutral_part_joins_a_coloured_one_only_flush_with_it(lid_height, joined, why):
    # a green pan's wall (5 cm) and rim (7 cm), and beside the rim a gray lid of more pixels than the pan
    # shows, its edge meeting the rim in depth
    pan, rim = (30, 20, 35, 30, 0.05, GREEN), (34, 20, 35, 30, 0.07, GREEN)
    edge, lid = (35, 20, 36, 30, min(lid_height, 0.072), GRAY), (36, 20, 47, 30, lid_height, GRAY)
    masks = make_segmenter("pixels").masks(scene([pan, rim, edge, lid]))
    assert len(masks) == (1 if joined else 2), why
