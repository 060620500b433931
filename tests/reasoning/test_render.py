"""Grid notation and the comparison renderings of the adaptation queries."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vlmimic_pipeline.geometry import make_matrix
from vlmimic_pipeline.reasoning import render
from vlmimic_pipeline.reasoning.render import (
    GRID_PANEL,
    cell_bounds,
    cell_name,
    cell_of,
    grid_cell_hits,
    parse_cell,
    render_grasp_grid,
    render_trajectory_comparison,
)

FROM_ABOVE = Rotation.from_euler("x", 180, degrees=True).as_matrix()
FROM_FRONT = Rotation.from_euler("y", -90, degrees=True).as_matrix()
IDENTITY_Q = [0.0, 0.0, 0.0, 1.0]


def decode(png: bytes) -> np.ndarray:
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    image = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    assert image is not None
    return image


# ---- cell notation -----------------------------------------------------------------------------
@pytest.mark.parametrize("row, column, name", [(0, 0, "A1"), (1, 2, "B3"), (3, 9, "D10"), (25, 0, "Z1")])
def test_cell_names_are_row_letter_and_column_number(row, column, name):
    assert cell_name(row, column) == name
    assert parse_cell(name, (26, 10)) == (row, column)


@pytest.mark.parametrize("name, grid, message", [
    ("C1", (2, 3), "off the 2 x 3 grid"), ("A4", (2, 3), "off the 2 x 3 grid"), ("1A", (3, 3), "not a cell name"),
    ("A0", (3, 3), "not a cell name"), ("", (3, 3), "not a cell name")])
def test_bad_cell_names_are_refused(name, grid, message):
    with pytest.raises(ValueError, match=message):
        parse_cell(name, grid)


def test_cell_names_are_read_case_insensitively():
    assert parse_cell(" b2 ", (3, 3)) == (1, 1)


@pytest.mark.parametrize("point, view, grid, name", [
    ([0.0, 0.0, 0.8], "top", (3, 3), "B2"), ([0.0, 0.0, 0.8], "side", (3, 3), "A2"),
    ([-0.9, 0.9, -0.9], "top", (3, 3), "A1"), ([-0.9, 0.9, -0.9], "side", (3, 3), "C1"),
    ([1.3, -1.4, 0.0], "top", (3, 3), "C3"),                  # outside the box: clipped to the edge cell
    ([0.1, 0.6, 0.0], "top", (4, 2), "A2"), ([0.1, 0.4, 0.0], "top", (4, 2), "B2")])
def test_cell_of_a_normalised_point(point, view, grid, name):
    assert cell_of(point, view, grid) == name


def test_cell_bounds_tile_the_normalised_square():
    def flat(name, view, grid):
        return np.ravel(cell_bounds(name, view, grid))

    assert flat("A1", "top", (3, 3)) == pytest.approx([-1, -1 / 3, 1 / 3, 1])
    assert flat("B2", "side", (3, 3)) == pytest.approx([-1 / 3, 1 / 3, -1 / 3, 1 / 3])
    assert flat("D2", "top", (4, 2)) == pytest.approx([0, 1, -1, -0.5])


def test_grid_cell_hits_counts_contacts_per_view_each_on_its_own_object():
    grasps = [make_matrix(FROM_ABOVE, [0.0, 0.0, 0.02]), make_matrix(FROM_ABOVE, [0.0, 0.0, 0.04]),
              make_matrix(FROM_FRONT, [0.03, 0.0, 0.0])]
    extents = [[0.05] * 3, [0.1] * 3, [0.05] * 3]      # the second grasp is on a block twice the size
    assert grid_cell_hits(grasps, extents, (3, 3)) == {"top": {"B2": 2, "B3": 1}, "side": {"A2": 2, "B3": 1}}


# ---- renderings --------------------------------------------------------------------------------
HIGHLIGHT = (170, 225, 255)       # BGR fill of a selected cell


def grid_picture(selected=None, extents=(0.05, 0.05, 0.05)) -> np.ndarray:
    grasps = [make_matrix(FROM_FRONT, [0.03, 0.01, 0.0])]
    return decode(render_grasp_grid(list(extents), grasps, (3, 3), selected, "block"))


def test_grasp_grid_is_two_panels_of_the_expected_size():
    assert grid_picture().shape == (GRID_PANEL, 2 * GRID_PANEL, 3)


def test_selected_cells_are_shaded_only_in_their_view():
    # on a cube the middle cell's centre is the panel centre (shifted 8 px down below the title)
    top_centre, side_centre = (GRID_PANEL // 2 + 8, GRID_PANEL // 2), (GRID_PANEL // 2 + 8, 3 * GRID_PANEL // 2)
    plain = grid_picture()
    shaded = grid_picture({"top": ["B2"]})
    assert tuple(plain[top_centre]) == (255, 255, 255)
    assert tuple(shaded[top_centre]) == HIGHLIGHT
    assert tuple(shaded[side_centre]) == (255, 255, 255)
    assert tuple(grid_picture(["B2"])[side_centre]) == HIGHLIGHT          # one list applies to both views


def test_a_flat_object_still_gets_legible_cells():
    image = grid_picture({"side": ["B2"]}, extents=(0.3, 0.2, 0.02))
    side = image[:, GRID_PANEL:]
    rows = np.nonzero(np.all(side == HIGHLIGHT, axis=2).any(axis=1))[0]
    assert rows.max() - rows.min() > 15              # a true-to-scale 2 cm slab would give ~3 px


def test_trajectory_comparison_draws_both_trajectories():
    demonstrated = [[0.15, 0.1, 0.035, *IDENTITY_Q], [0.15, 0.1, 0.135, *IDENTITY_Q], [0.0, 0.0, 0.135, *IDENTITY_Q],
                    [0.0, 0.0, 0.035, *IDENTITY_Q]]
    adapted = [[p[0] - 0.03, p[1], p[2] - 0.01, *IDENTITY_Q] for p in demonstrated]
    image = decode(render_trajectory_comparison([0.3, 0.2, 0.02], demonstrated, adapted, "block in plate"))
    assert image.shape == (GRID_PANEL, 2 * GRID_PANEL, 3)
    for colour in (render.DEMONSTRATED_COLOUR, render.ADAPTED_COLOUR):
        for panel in (image[:, :GRID_PANEL], image[:, GRID_PANEL:]):
            assert np.all(panel == colour, axis=2).sum() > 100


@pytest.mark.parametrize("pixels, runs", [
    ([(0, 0), (1, 1), (50, 0), (50, 2), (80, 0)], [(0, 1), (2, 3), (4, 4)]),
    ([(0, 0)], [(0, 0)]),
    ([(0, 0), (10, 0), (0, 0)], [(0, 0), (1, 1), (2, 2)]),      # only consecutive keypoints merge
])
def test_coincident_keypoints_share_one_label(pixels, runs):
    assert render._coincident_runs(pixels) == runs
