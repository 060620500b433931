"""Pictures of interactions as a reasoner (and a person) sees them: two orthographic views.

Grasp poses are drawn on the object's box with index labels; trajectories on the master's box with
keypoint labels. The PNGs are stored with the constraints they explain.
"""

from __future__ import annotations

import re

import cv2
import numpy as np

PANEL = 260
VIEWS = (("top (x right, y up)", 0, 1), ("side (x right, z up)", 0, 2))


def _panel(extents_list, points_list, title: str):
    span = max(0.05, float(np.max(np.abs(np.concatenate([
        np.concatenate([np.asarray(e) / 2 for e in extents_list]),
        np.concatenate([np.abs(np.asarray(p)).ravel() for p in points_list]) if points_list else np.zeros(1)])))))
    scale = (PANEL / 2 - 24) / span
    image = np.full((PANEL, PANEL, 3), 255, np.uint8)
    cv2.putText(image, title, (6, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (60, 60, 60), 1, cv2.LINE_AA)
    return image, scale


def _to_pixel(point, a: int, b: int, scale: float):
    return int(PANEL / 2 + point[a] * scale), int(PANEL / 2 - point[b] * scale)


def _png(panels) -> bytes:
    ok, data = cv2.imencode(".png", np.concatenate(panels, axis=1))
    return data.tobytes()


def render_grasps(extents, T_object_tcps: list[np.ndarray], label: str = "") -> bytes:
    """The object's box and each grasp: a dot at the TCP, a line back along the approach, its index."""
    panels = []
    for name, a, b in VIEWS:
        image, scale = _panel([extents], [T[:3, 3] for T in T_object_tcps] or [np.zeros(3)], f"{label} {name}")
        half = np.asarray(extents) / 2
        cv2.rectangle(image, _to_pixel(-half, a, b, scale), _to_pixel(half, a, b, scale), (120, 120, 120), 2)
        for i, T in enumerate(T_object_tcps):
            tip = T[:3, 3]
            tail = tip - T[:3, 2] * 0.6 * max(half)
            cv2.line(image, _to_pixel(tail, a, b, scale), _to_pixel(tip, a, b, scale), (40, 90, 220), 2)
            cv2.circle(image, _to_pixel(tip, a, b, scale), 4, (30, 30, 200), -1)
            x, y = _to_pixel(tail, a, b, scale)
            cv2.putText(image, str(i), (x + 3, y - 3), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
        panels.append(image)
    return _png(panels)


def render_trajectory(master_extents, keypoint_sets: list[np.ndarray], label: str = "") -> bytes:
    """The master's box and each trajectory of the slave in the master frame, keypoints numbered."""
    colours = [(200, 80, 30), (30, 150, 30), (160, 40, 160), (20, 120, 200), (90, 90, 90)]
    panels = []
    for name, a, b in VIEWS:
        points = [np.asarray(k)[:, :3] for k in keypoint_sets]
        image, scale = _panel([master_extents], points, f"{label} {name}")
        half = np.asarray(master_extents) / 2
        cv2.rectangle(image, _to_pixel(-half, a, b, scale), _to_pixel(half, a, b, scale), (120, 120, 120), 2)
        for n, path in enumerate(points):
            colour = colours[n % len(colours)]
            pixels = [_to_pixel(p, a, b, scale) for p in path]
            cv2.polylines(image, [np.array(pixels, np.int32)], False, colour, 1, cv2.LINE_AA)
            for i, pixel in enumerate(pixels):
                cv2.circle(image, pixel, 3, colour, -1)
                if n == 0:
                    cv2.putText(image, str(i), (pixel[0] + 3, pixel[1] - 3), cv2.FONT_HERSHEY_SIMPLEX, 0.35,
                                (0, 0, 0), 1, cv2.LINE_AA)
        panels.append(image)
    return _png(panels)


# ---- the m x n grid of grasp adaptation ---------------------------------------------------------
# Each view shows the object's box split into m rows and n columns. A cell is named by its row
# letter (A at the top of the picture) and column number (1 at the left): "A1" is top-left.
# Both views share the horizontal axis (object x), which is what makes two views comparable.
GRID_VIEWS = {"top": (0, 1), "side": (0, 2)}      # view -> (horizontal, vertical) object axis
GRID_TITLES = {"top": "top (x right, y up)", "side": "side (x right, z up)"}
GRID_PANEL = 320
_CELL = re.compile(r"^([A-Z])([1-9][0-9]*)$")


def cell_name(row: int, column: int) -> str:
    """'A1' for row 0, column 0; rows are letters (at most 26), columns numbers from 1."""
    if not 0 <= row < 26 or column < 0:
        raise ValueError(f"no cell name for row {row}, column {column}")
    return f"{chr(ord('A') + row)}{column + 1}"


def parse_cell(name: str, grid: tuple[int, int]) -> tuple[int, int]:
    """(row, column) of a cell name on an m x n grid; ValueError for a malformed or off-grid name."""
    match = _CELL.match(str(name).strip().upper())
    rows, columns = grid
    if not match:
        raise ValueError(f"{name!r} is not a cell name like 'B3'")
    row, column = ord(match.group(1)) - ord("A"), int(match.group(2)) - 1
    if not (row < rows and column < columns):
        raise ValueError(f"cell {name!r} is off the {rows} x {columns} grid")
    return row, column


def cell_of(normalised_point, view: str, grid: tuple[int, int]) -> str:
    """The cell a point (object coordinates / half extents) falls in; points outside the box clip to the edge."""
    rows, columns = grid
    h, v = GRID_VIEWS[view]
    column = int(np.clip(np.floor((normalised_point[h] + 1) / 2 * columns), 0, columns - 1))
    row = int(np.clip(np.floor((1 - normalised_point[v]) / 2 * rows), 0, rows - 1))
    return cell_name(row, column)


def cell_bounds(name: str, view: str, grid: tuple[int, int]) -> tuple[tuple[float, float], tuple[float, float]]:
    """((horizontal low, high), (vertical low, high)) of a cell in normalised coordinates."""
    rows, columns = grid
    row, column = parse_cell(name, grid)
    horizontal = (-1 + 2 * column / columns, -1 + 2 * (column + 1) / columns)
    vertical = (1 - 2 * (row + 1) / rows, 1 - 2 * row / rows)
    return horizontal, vertical


def grid_cell_hits(T_object_tcps, extents, grid: tuple[int, int]) -> dict[str, dict[str, int]]:
    """Per view, how many grasp contacts (TCP positions) fall in each cell.

    ``extents`` is one object's extents or one per grasp (each grasp normalised by its own object).
    """
    extents = np.asarray(extents, float)
    extents = np.broadcast_to(extents, (len(T_object_tcps), 3)) if extents.ndim == 1 else extents
    hits: dict[str, dict[str, int]] = {view: {} for view in GRID_VIEWS}
    for T, e in zip(T_object_tcps, extents):
        point = np.asarray(T, float)[:3, 3] / (e / 2)
        for view in GRID_VIEWS:
            cell = cell_of(point, view, grid)
            hits[view][cell] = hits[view].get(cell, 0) + 1
    return {view: dict(sorted(cells.items())) for view, cells in hits.items()}


def _grid_panel(view: str, extents, T_object_tcps, grid, selected: list[str], label: str) -> np.ndarray:
    rows, columns = grid
    h, v = GRID_VIEWS[view]
    half = np.asarray(extents, float) / 2
    tips = np.array([np.asarray(T, float)[:3, 3] / half for T in T_object_tcps]).reshape(-1, 3)
    span = max(1.0, float(np.abs(tips[:, [h, v]]).max(initial=0.0)))
    radius = GRID_PANEL / 2 - 46                   # room for the approach tails and labels
    # a flat object would give cells a few pixels tall: keep each axis at least 40% of the larger one
    largest = max(half[h], half[v])
    pixels_per_unit = np.array([radius * max(half[a] / largest, 0.4) / span for a in (h, v)])
    stretched = any(half[a] / largest < 0.4 for a in (h, v))
    centre = np.array([GRID_PANEL / 2, GRID_PANEL / 2 + 8])

    def pixel(u: float, w: float) -> tuple[int, int]:
        return round(centre[0] + u * pixels_per_unit[0]), round(centre[1] - w * pixels_per_unit[1])

    image = np.full((GRID_PANEL, GRID_PANEL, 3), 255, np.uint8)
    title = f"{label} {GRID_TITLES[view]}".strip() + (" (stretched)" if stretched else "")
    cv2.putText(image, title, (6, 15), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (60, 60, 60), 1, cv2.LINE_AA)
    for name in selected:
        (u0, u1), (w0, w1) = cell_bounds(name, view, grid)
        cv2.rectangle(image, pixel(u0, w1), pixel(u1, w0), (170, 225, 255), -1)
    for column in range(1, columns):
        u = -1 + 2 * column / columns
        cv2.line(image, pixel(u, -1), pixel(u, 1), (170, 170, 170), 1)
    for row in range(1, rows):
        w = 1 - 2 * row / rows
        cv2.line(image, pixel(-1, w), pixel(1, w), (170, 170, 170), 1)
    cv2.rectangle(image, pixel(-1, 1), pixel(1, -1), (110, 110, 110), 2)
    for name in selected:
        (u0, u1), (w0, w1) = cell_bounds(name, view, grid)
        cv2.rectangle(image, pixel(u0, w1), pixel(u1, w0), (0, 140, 255), 2)
    cell_px = min(pixels_per_unit) * 2 / max(rows, columns)
    font = 0.42 if cell_px > 40 else 0.32
    for row in range(rows):
        for column in range(columns):
            name = cell_name(row, column)
            (u0, _), (_, w1) = cell_bounds(name, view, grid)
            x, y = pixel(u0, w1)
            cv2.putText(image, name, (x + 3, y + 13), cv2.FONT_HERSHEY_SIMPLEX, font, (90, 90, 90), 1, cv2.LINE_AA)
    for index, (T, tip) in enumerate(zip(T_object_tcps, tips)):
        approach = np.asarray(T, float)[:3, 2]
        # the approach as drawn: per-axis pixel scale of metres, a fixed-length tail back towards the palm
        direction = np.array([approach[h] * pixels_per_unit[0] / half[h], -approach[v] * pixels_per_unit[1] / half[v]])
        length = np.linalg.norm(direction)
        tip_px = np.array(pixel(tip[h], tip[v]))
        tail_px = tip_px - (direction / length * 34 if length > 1e-9 else 0)
        tail = tuple(int(c) for c in tail_px)
        cv2.line(image, tail, tuple(int(c) for c in tip_px), (200, 90, 40), 2, cv2.LINE_AA)
        cv2.circle(image, tuple(int(c) for c in tip_px), 4, (30, 30, 200), -1)
        cv2.putText(image, str(index), (tail[0] + 3, tail[1] - 3), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1,
                    cv2.LINE_AA)
    return image


def render_grasp_grid(extents, T_object_tcps: list[np.ndarray], grid: tuple[int, int] = (3, 3),
                      selected_cells: dict[str, list[str]] | list[str] | None = None, label: str = "") -> bytes:
    """Top and side views of the object's box with an m x n grid, cell names, the grasps and selected cells.

    ``selected_cells`` is {view: [cell, ...]} or one list for both views; selected cells are shaded.
    """
    if selected_cells is None:
        selected_cells = {}
    elif not isinstance(selected_cells, dict):
        selected_cells = {view: list(selected_cells) for view in GRID_VIEWS}
    return _png([_grid_panel(view, extents, list(T_object_tcps), grid, selected_cells.get(view, []), label)
                 for view in GRID_VIEWS])


# ---- demonstrated vs adapted trajectory ---------------------------------------------------------
DEMONSTRATED_COLOUR = (200, 80, 30)       # BGR: blue
ADAPTED_COLOUR = (20, 130, 240)           # BGR: orange
MAX_LABELS = 10


def _dashed_line(image, start, end, colour) -> None:
    start, end = np.asarray(start, float), np.asarray(end, float)
    length = np.linalg.norm(end - start)
    for t in np.arange(0.0, length, 8.0):
        a = start + (end - start) * t / max(length, 1e-9)
        b = start + (end - start) * min(t + 4.0, length) / max(length, 1e-9)
        cv2.line(image, tuple(int(c) for c in a), tuple(int(c) for c in b), colour, 1, cv2.LINE_AA)


def _coincident_runs(pixels, within_px: float = 5.0) -> list[tuple[int, int]]:
    """(first, last) index runs of consecutive keypoints drawn on (nearly) the same pixel, labelled once."""
    runs: list[tuple[int, int]] = []
    for i, point in enumerate(pixels):
        if runs and np.hypot(*np.subtract(point, pixels[runs[-1][0]])) < within_px:
            runs[-1] = (runs[-1][0], i)
        else:
            runs.append((i, i))
    return runs


def render_trajectory_comparison(master_extents, demonstrated_keypoints, adapted_keypoints,
                                 label: str = "") -> bytes:
    """Top and side views of the master's box with the demonstrated (blue) and adapted (orange) slave
    trajectories overlaid, keypoints numbered, a legend and the end points' offset."""
    paths = {"demonstrated": np.asarray(demonstrated_keypoints, float)[:, :3],
             "adapted": np.asarray(adapted_keypoints, float)[:, :3]}
    colours = {"demonstrated": DEMONSTRATED_COLOUR, "adapted": ADAPTED_COLOUR}
    half = np.asarray(master_extents, float) / 2
    end_offset = float(np.linalg.norm(paths["adapted"][-1] - paths["demonstrated"][-1]))
    panels = []
    for view, (h, v) in GRID_VIEWS.items():
        span = max(0.05, float(np.abs(np.concatenate([half[[h, v]], *(p[:, [h, v]].ravel() for p in paths.values())])).max()))
        scale = (GRID_PANEL / 2 - 30) / span
        centre = (GRID_PANEL / 2, GRID_PANEL / 2 - 8)

        def pixel(point, h=h, v=v, scale=scale, centre=centre) -> tuple[int, int]:
            return round(centre[0] + point[h] * scale), round(centre[1] - point[v] * scale)

        image = np.full((GRID_PANEL, GRID_PANEL, 3), 255, np.uint8)
        cv2.putText(image, f"{label} {GRID_TITLES[view]}".strip(), (6, 15), cv2.FONT_HERSHEY_SIMPLEX, 0.42,
                    (60, 60, 60), 1, cv2.LINE_AA)
        cv2.rectangle(image, pixel(-half), pixel(half), (140, 140, 140), 2)
        for offset_sign, (name, path) in zip((1, -1), paths.items()):
            colour = colours[name]
            pixels = [pixel(p) for p in path]
            cv2.polylines(image, [np.array(pixels, np.int32)], False, colour, 2, cv2.LINE_AA)
            for x, y in pixels:
                cv2.circle(image, (x, y), 3, colour, -1)
            groups = _coincident_runs(pixels)
            step = max(1, int(np.ceil(len(groups) / MAX_LABELS)))
            for n, (first, last) in enumerate(groups):
                if n % step and n != len(groups) - 1:
                    continue
                text = str(first) if first == last else f"{first}-{last}"
                x, y = pixels[first]
                dx, dy = (5, -5) if offset_sign > 0 else (-8 - 7 * len(text), 14)
                cv2.putText(image, text, (x + dx, y + dy), cv2.FONT_HERSHEY_SIMPLEX, 0.36, colour, 1, cv2.LINE_AA)
        _dashed_line(image, pixel(paths["demonstrated"][-1]), pixel(paths["adapted"][-1]), (40, 40, 200))
        # legend and the end offset along the bottom edge
        base = GRID_PANEL - 30
        for row, name in enumerate(paths):
            y = base + row * 14
            cv2.line(image, (8, y - 4), (28, y - 4), colours[name], 2)
            cv2.putText(image, name, (33, y), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (40, 40, 40), 1, cv2.LINE_AA)
        cv2.putText(image, f"end offset {end_offset * 100:.1f} cm", (GRID_PANEL - 150, GRID_PANEL - 16),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.4, (40, 40, 200), 1, cv2.LINE_AA)
        panels.append(image)
    return _png(panels)
