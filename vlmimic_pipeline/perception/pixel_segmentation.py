"""Object masks from RGB-D pixels alone: the "pixels" segmenter.

Per frame: the support plane is found by RANSAC on the depth points and removed; what stands on it
is cut into parts of one colour class that are continuous in depth (a coloured part across its own
depth steps stays whole unless its pieces meet only there: a block in front of a plate of its colour);
parts of neutral colour (white, gray, black: decals, rims, handles) join the coloured part they
touch, so a plate with a white centre or a drawer with a dark handle stays one object. Parts are associated over time with
the tracks of earlier frames by colour and nearest centroid, so an object that is hidden (by the
hand, at contact) keeps its track and its name when it shows again. Tracks decide what is one object
over time: a small part first seen attached to a bigger object in depth (a toilet seat's tab) is a
part of that object from then on, and a neutral object tracked on its own (a knife) stays apart when
it is put down on a coloured one instead of joining it as decor.

Names come from what the pixels show: the dominant colour and a coarse shape from the object's
first sighting ("red_box", "blue_disc", "tan_panel"). The rule needs no history, so an evaluation
scene observed once gives its objects the names the demonstration gave them. The recording's
instance labels are never read.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np

from vlmimic_pipeline.perception.pointcloud import backproject
from vlmimic_pipeline.perception.segmentation import register_segmenter

# -- colour classes -------------------------------------------------------------------------------

NEUTRAL = ("white", "gray", "black")
CHROMATIC = ("red", "orange", "yellow", "green", "cyan", "blue", "purple", "pink", "brown", "tan")
COLOURS = NEUTRAL + CHROMATIC
_INDEX = {name: i for i, name in enumerate(COLOURS)}
# OpenCV hue (0..180) upper bounds of the chromatic hue bands, in order
_HUE_BANDS = ((7, "red"), (20, "orange"), (34, "yellow"), (85, "green"), (100, "cyan"), (130, "blue"),
              (150, "purple"), (170, "pink"), (181, "red"))
BLACK_V = 0.22           # darker than this reads as black whatever the hue
NEUTRAL_S = 0.25         # less saturated than this reads as white or gray
BROWN_V = 0.6            # dark, saturated orange/yellow is brown
TAN_S = 0.545            # pale orange/yellow is tan; saturation survives shading, brightness does not


def colour_classes(rgb: np.ndarray) -> np.ndarray:
    """(H, W) uint8 index into COLOURS for every pixel of an RGB image."""
    hsv = cv2.cvtColor(np.ascontiguousarray(rgb, dtype=np.uint8), cv2.COLOR_RGB2HSV)
    h = hsv[..., 0].astype(np.int16)
    s = hsv[..., 1] / 255.0
    v = hsv[..., 2] / 255.0
    out = np.full(h.shape, _INDEX["red"], np.uint8)
    low = 0
    for high, name in _HUE_BANDS:
        out[(h >= low) & (h < high)] = _INDEX[name]
        low = high
    warm = np.isin(out, [_INDEX["orange"], _INDEX["yellow"]])
    out[warm & (s >= TAN_S) & (v < BROWN_V)] = _INDEX["brown"]
    out[warm & (s < TAN_S)] = _INDEX["tan"]
    neutral = s < NEUTRAL_S
    out[neutral] = np.where(v[neutral] > 0.6, _INDEX["white"], _INDEX["gray"])
    out[v < BLACK_V] = _INDEX["black"]
    return out


def is_neutral(index) -> np.ndarray:
    return np.asarray(index) < len(NEUTRAL)


# -- the support plane ----------------------------------------------------------------------------

@dataclass
class SupportPlane:
    """n . p + d = 0 in the camera frame, n of unit length pointing toward the camera (d > 0)."""

    normal: np.ndarray
    offset: float

    def height(self, points: np.ndarray) -> np.ndarray:
        """Signed distance of points above the plane (toward the camera)."""
        return points @ self.normal + self.offset

    def basis(self) -> np.ndarray:
        """3x3 rows e1, e2, n: in-plane axes and the normal (for footprints and heights)."""
        n = self.normal
        helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        e1 = np.cross(n, helper)
        e1 /= np.linalg.norm(e1)
        return np.stack([e1, np.cross(n, e1), n])


def fit_support_plane(points: np.ndarray, threshold_m: float = 0.004, iterations: int = 150,
                      sample: int = 4000, seed: int = 0) -> SupportPlane:
    """The dominant plane of a camera-frame cloud by RANSAC, refined by least squares on its inliers."""
    if len(points) < 3:
        raise ValueError(f"support plane: only {len(points)} valid depth points")
    rng = np.random.default_rng(seed)
    pts = points[rng.choice(len(points), min(sample, len(points)), replace=False)]
    best, best_count = None, -1
    triples = rng.integers(0, len(pts), (iterations, 3))
    a, b, c = pts[triples[:, 0]], pts[triples[:, 1]], pts[triples[:, 2]]
    normals = np.cross(b - a, c - a)
    norms = np.linalg.norm(normals, axis=1)
    for k in np.nonzero(norms > 1e-9)[0]:
        n = normals[k] / norms[k]
        count = int(np.count_nonzero(np.abs(pts @ n - n @ a[k]) < threshold_m))
        if count > best_count:
            best, best_count = (n, -float(n @ a[k])), count
    if best is None:
        raise ValueError("support plane: the depth points are degenerate (collinear)")
    n, d = best
    inliers = pts[np.abs(pts @ n + d) < threshold_m]
    centre = inliers.mean(axis=0)
    n = np.linalg.svd(inliers - centre, full_matrices=False)[2][-1]
    d = -float(n @ centre)
    if d < 0:          # the camera (origin) must lie on the positive side
        n, d = -n, -d
    return SupportPlane(n, d)


# -- parts of one frame ---------------------------------------------------------------------------

@dataclass
class Part:
    """A connected region of one colour class (neutral regions merged in) in one frame."""

    colour: int
    mask: np.ndarray            # (H, W) bool
    centroid: np.ndarray        # camera frame
    pixels: int
    sample: np.ndarray | None = None    # up to SAMPLE_POINTS of its camera-frame points, for nearness
    split: int = -1             # the one-colour component it was split from (_apart_in_depth), if any


_KERNEL = np.ones((3, 3), np.uint8)
NEUTRAL_JOIN_RATIO = 0.5     # a neutral part joins a coloured one at least half its size
# ... and is broad in at most one direction beyond this (its second largest spread along the support or
# up from it): a plate's white centre or a frame's dark edge strip is decor, a pale door in a brown
# frame an object of its own
NEUTRAL_DECOR_MAX_M = 0.13
# ... and, where it is the bigger of the two, lies flush with it: its median height at most this above
# the coloured part's 90th percentile (a plate's white centre is level with its rim; a gray lid on a
# green pan, twice the pan's seen pixels, rises over the pan's rim by its own thickness)
NEUTRAL_FLUSH_M = 0.005


def depth_edges(depth: np.ndarray, jump_m: float = 0.012) -> np.ndarray:
    """Pixels next to a depth discontinuity: parts never grow across them."""
    d = depth.astype(np.float32)
    edges = np.zeros(d.shape, bool)
    dx = np.abs(np.diff(d, axis=1)) > jump_m
    dy = np.abs(np.diff(d, axis=0)) > jump_m
    edges[:, 1:] |= dx
    edges[:, :-1] |= dx
    edges[1:, :] |= dy
    edges[:-1, :] |= dy
    return edges


@dataclass
class FrameParts:
    parts: list[Part]
    points: np.ndarray          # (H, W, 3) camera-frame points (0 where depth is invalid)
    foreground: np.ndarray      # (H, W) bool


def camera_points(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    h, w = depth.shape
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    z = depth.astype(np.float64)
    return np.stack([(u - K[0, 2]) * z / K[0, 0], (v - K[1, 2]) * z / K[1, 1], z], axis=-1)


def height_map(points: np.ndarray, plane: SupportPlane) -> np.ndarray:
    """(H, W) height of each pixel's point above the support plane."""
    return plane.height(points.reshape(-1, 3)).reshape(points.shape[:2])


def foreground_mask(depth: np.ndarray, points: np.ndarray, plane: SupportPlane,
                    min_height_m: float = 0.005, height: np.ndarray | None = None) -> np.ndarray:
    """Pixels standing on the support; ``height`` is `height_map` where the caller has it already."""
    height = height_map(points, plane) if height is None else height
    return (depth > 0) & (height > min_height_m)


SUPPORT_COLOUR_SHARE = 0.9   # the support's own colours: the commonest classes covering this share of it
FLAT_BELOW_M = 0.004         # a flat piece may seem this far below the plane (the fit's and depth's noise)


def support_colours(classes: np.ndarray, on_support: np.ndarray) -> np.ndarray:
    """The colour classes of the support itself: the commonest on it, covering SUPPORT_COLOUR_SHARE."""
    counts = np.bincount(classes[on_support], minlength=len(COLOURS))
    order = np.argsort(-counts, kind="stable")
    cover = np.cumsum(counts[order]) / max(int(counts.sum()), 1)
    return order[:int(np.searchsorted(cover, SUPPORT_COLOUR_SHARE)) + 1]


def flat_pieces(classes: np.ndarray, depth: np.ndarray, height: np.ndarray, foreground: np.ndarray,
                min_pixels: int, exclude: np.ndarray | None = None) -> list[np.ndarray]:
    """Masks of thin pieces lying on the support that touch what stands on it: a knife's blade (3 mm)
    beside its handle. They are too low for the height test, but not of the support's colours; a piece
    touching nothing standing is left out (a stain is no object), as is a fringe a pixel or two wide
    (an object's edge blended into the support), and so is one touching the ``exclude``d pixels (the
    hand's fingertips come down to the support beside what they grasp)."""
    band = (depth > 0) & (height >= -FLAT_BELOW_M) & ~foreground
    off_colour = band & ~np.isin(classes, support_colours(classes, band))
    # a line along an object's foot is its edge blended into the support, and no piece of what it touches
    off_colour = _without_long_lines(off_colour.astype(np.uint8)).astype(bool)
    if not off_colour.any():
        return []
    core = cv2.erode(off_colour.astype(np.uint8), _KERNEL)
    count, labels, stats, _ = cv2.connectedComponentsWithStats(off_colour.astype(np.uint8), connectivity=8)
    near_standing = cv2.dilate(foreground.astype(np.uint8), _KERNEL, iterations=2).astype(bool)
    near_hand = (cv2.dilate(exclude.astype(np.uint8), _KERNEL, iterations=3).astype(bool)
                 if exclude is not None else None)
    out = []
    # most components are specks along object edges: the area test skips them before any mask is made
    for k in np.flatnonzero(stats[:, cv2.CC_STAT_AREA] >= min_pixels):
        if k == 0:
            continue
        piece = labels == k
        if (np.count_nonzero(core[piece]) >= min_pixels // 2 and (piece & near_standing).any()
                and not (near_hand is not None and (piece & near_hand).any())):
            out.append(piece)
    return out


LINE_REACH_PX = 4    # of a line a pixel or two wide, what lies this near a wider surface is that surface's


def _without_long_lines(binary: np.ndarray) -> np.ndarray:
    """``binary`` less its lines a pixel or two wide, but for their first few pixels off a wider area.
    A long one is an edge blended with what lies behind it (a brown cabinet's outline over a tan table
    reads tan), not a surface, and it must not chain far points to the part it touches (the tan drawer
    front); a short one is a sliver of a surface between two others (a board beside a strip on it)."""
    wide = cv2.morphologyEx(binary, cv2.MORPH_OPEN, _KERNEL)
    if not wide.any():
        return wide
    reach = cv2.distanceTransform((wide == 0).astype(np.uint8), cv2.DIST_L2, 3)
    return (binary.astype(bool) & (reach <= LINE_REACH_PX)).astype(np.uint8)


def frame_parts(color: np.ndarray, depth: np.ndarray, K: np.ndarray, plane: SupportPlane,
                exclude: np.ndarray | None = None, min_pixels: int = 8, min_height_m: float = 0.005,
                apart: Callable[[list[Part]], list[bool]] | None = None) -> FrameParts:
    """Coloured parts of what stands on the support plane, with touching neutral parts merged in
    (but not the neutral parts ``apart`` says are objects of their own: one put down on a coloured
    one; it is asked about all of the frame's candidates at once, so it can compare them)."""
    points = camera_points(depth, K)
    height = height_map(points, plane)
    foreground = foreground_mask(depth, points, plane, min_height_m, height)
    if exclude is not None:
        foreground &= ~exclude
    classes = colour_classes(color)
    flat = flat_pieces(classes, depth, height, foreground, min_pixels, exclude)
    usable = foreground & ~depth_edges(depth)
    neutral = is_neutral(classes)
    # components: each chromatic colour on its own, all neutral shades together (shading turns white gray)
    group = np.where(neutral, 0, classes.astype(np.int32))
    raw: list[tuple[int, np.ndarray, int]] = []    # (group, mask, the component it was split from or -1)
    for g in np.unique(group[usable]):
        # a coloured object stays whole across its own depth steps (a drawer's front and inside);
        # neutral parts are split there, so a dark handle and the dark fingers on it come apart
        allowed = usable if g == 0 else foreground
        binary = (allowed & (group == g)).astype(np.uint8)
        if g != 0:
            binary = _without_long_lines(binary)
        count, labels = cv2.connectedComponents(binary, connectivity=8)
        for k in range(1, count):
            mask = labels == k
            if np.count_nonzero(mask) < min_pixels:
                continue
            # a coloured fringe one or two pixels wide is the background blended into an edge
            if g != 0 and np.count_nonzero(cv2.erode(mask.astype(np.uint8), _KERNEL)) < min_pixels // 2:
                continue
            pieces = _apart_in_depth(mask, points, height, min_pixels) if g != 0 else [mask]
            split = len(raw) if len(pieces) > 1 else -1
            raw.extend((int(g), piece, split) for piece in pieces)
    chromatic = [(g, m) for g, m, _ in raw if g != 0]
    merged = [m.copy() for _, m in chromatic]
    neutral_parts = []
    candidates = []
    for g, mask, _ in raw:
        if g != 0:
            continue
        if _spreads(points[mask], plane)[1] > NEUTRAL_DECOR_MAX_M:
            neutral_parts.append(mask)
        else:
            candidates.append(mask)
    own = (apart([_part(_neutral_shade(classes, mask), mask, points) for mask in candidates])
           if apart is not None and candidates else [False] * len(candidates))
    for mask, is_own in zip(candidates, own):
        if is_own:
            neutral_parts.append(mask)
            continue
        # join the coloured part sharing the longest border, if it is continuous in depth there; decor
        # is smaller than what carries it: a coloured fringe never swallows a white body
        best = _attached_to(mask, [other for _, other in chromatic], points,
                            NEUTRAL_JOIN_RATIO * np.count_nonzero(mask))
        if best is not None and _rises_over(mask, chromatic[best][1], height):
            best = None
        if best is None:
            neutral_parts.append(mask)
        else:
            merged[best] |= mask
    for piece in _attach_flat_pieces(flat, merged + neutral_parts):
        foreground |= piece
    masks = merged + neutral_parts
    colours = [g for g, _ in chromatic] + [_neutral_shade(classes, mask) for mask in neutral_parts]
    kept = _join_raised_faces(masks, colours, color, points, height)
    splits = [split for g, _, split in raw if g != 0] + [-1] * len(neutral_parts)
    return FrameParts([_part(colours[i], masks[i], points, splits[i]) for i in kept], points, foreground)


APART_M = 0.03           # neighbouring pixels of one colour this far apart in 3D lie on two surfaces
APART_MIN_SHARE = 4      # ... that are two objects where each has this many times the smallest part's pixels
APART_STANDS_M = 0.015   # ... and reaches down this near the support: stands on it (or lies on it)
# right, down and the two diagonals: each pixel pair of the 8-neighbourhood once
_NEIGHBOURS = ((0, 1), (1, 0), (1, 1), (1, -1))


def _apart_in_depth(mask: np.ndarray, points: np.ndarray, height: np.ndarray, min_pixels: int) -> list[np.ndarray]:
    """A component of one colour split into the objects it joins in the image only: its pixels linked
    to their neighbours nearer than APART_M in 3D, and the pieces so connected kept apart where two or
    more are big and stand on the support (the others go to the nearest of those). A blue block
    standing in front of a blue plate meets it in the camera's view across a step of centimetres; a
    cup's wall and its inside meet across a step too, but continue into each other at their sides, and
    the inside of a drawer opening shows, across the step at its front's top edge, above the table."""
    rows, cols = np.nonzero(mask)
    if len(rows) < 2 * APART_MIN_SHARE * min_pixels:
        return [mask]
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    # pixel indices within the mask's bounding box (the whole frame's would be allocated per component)
    top, left = rows.min(), cols.min()
    local_rows, local_cols = rows - top, cols - left
    index = np.full((local_rows.max() + 1, local_cols.max() + 1), -1, np.int64)
    index[local_rows, local_cols] = np.arange(len(rows))
    n_rows, n_cols = index.shape
    here = points[rows, cols]
    links_from, links_to, cut = [], [], False
    for dr, dc in _NEIGHBOURS:
        r2, c2 = local_rows + dr, local_cols + dc
        inside = (r2 < n_rows) & (c2 >= 0) & (c2 < n_cols)
        a, b = np.nonzero(inside)[0], index[r2[inside], c2[inside]]
        a, b = a[b >= 0], b[b >= 0]
        step = here[a] - here[b]
        near = np.einsum("ij,ij->i", step, step) < APART_M ** 2
        links_from.append(a[near])
        links_to.append(b[near])
        cut = cut or not near.all()
    if not cut:             # every neighbour is near its neighbours: one piece (most objects, most frames)
        return [mask]
    a, b = np.concatenate(links_from), np.concatenate(links_to)
    graph = coo_matrix((np.ones(len(a), np.int8), (a, b)), shape=(len(rows), len(rows)))
    count, piece = connected_components(graph, directed=False)
    if count < 2:
        return [mask]
    sizes = np.bincount(piece, minlength=count)
    lowest = np.full(count, np.inf)
    np.minimum.at(lowest, piece, height[rows, cols])
    big = np.nonzero((sizes >= APART_MIN_SHARE * min_pixels) & (lowest < APART_STANDS_M))[0]
    if len(big) < 2:
        return [mask]
    from scipy.spatial import cKDTree

    # the other pieces (a corner's few pixels, a fringe, an inside) go to the one their points lie nearest
    small = ~np.isin(piece, big)
    if small.any():
        distances = np.stack([cKDTree(_sample(here[piece == k])).query(here[small], k=1)[0] for k in big])
        piece[small] = big[np.argmin(distances, axis=0)]
    out = []
    for k in big:
        part = np.zeros_like(mask)
        part[rows[piece == k], cols[piece == k]] = True
        out.append(part)
    return out


FACE_THICKNESS_M = 0.003     # a part this level (10-90 percentile of its height) ...
FACE_RAISED_M = 0.02         # ... this far above the support is one face of a body, not an object
SAME_TINT = 0.03             # chromaticity (r, g, b over their sum) this close: one surface, shaded otherwise


def _chromaticity(color: np.ndarray, mask: np.ndarray) -> np.ndarray:
    mean = color[mask].reshape(-1, 3).astype(float).mean(axis=0)
    return mean / max(float(mean.sum()), 1e-6)


def _join_raised_faces(masks: list[np.ndarray], colours: list[int], color: np.ndarray, points: np.ndarray,
                       height: np.ndarray) -> list[int]:
    """Join (in place) each level face raised above the support into the part it borders longest,
    continuous in depth, where the two are one tint shaded otherwise; the indices of the parts left.
    The joined part has the colour of the larger of the two (the one its track has followed).

    A dark cabinet's lit top reads as another colour class than its shaded sides (charcoal turns blue
    under the light), and the top alone is a sheet a millimetre thick floating at the cabinet's height:
    nothing on a table is that. A lid of another colour on its box keeps its own part."""
    levels = [np.percentile(height[mask], [10, 50, 90]) for mask in masks]
    faces = [i for i, (low, middle, high) in enumerate(levels) if high - low < FACE_THICKNESS_M and middle > FACE_RAISED_M]
    joined = set()
    for i in faces:
        tint = _chromaticity(color, masks[i])

        def body(j: int) -> bool:
            # a body reaches down from its top face (the sides of a cabinet, not a handle held above a
            # board); neutral shades all share one tint and were kept apart where they are (frame_parts)
            return (j not in faces and j not in joined and levels[j][1] < levels[i][1] - FACE_THICKNESS_M
                    and not (is_neutral(colours[i]) and is_neutral(colours[j]))
                    and np.abs(_chromaticity(color, masks[j]) - tint).max() < SAME_TINT)

        bodies = [mask if body(j) else np.zeros_like(mask) for j, mask in enumerate(masks)]
        best = _attached_to(masks[i], bodies, points, 1)
        if best is not None:
            if np.count_nonzero(masks[i]) > np.count_nonzero(masks[best]):
                colours[best] = colours[i]
            masks[best] = masks[best] | masks[i]
            joined.add(i)
    return [i for i in range(len(masks)) if i not in joined]


def _attach_flat_pieces(pieces: list[np.ndarray], masks: list[np.ndarray]) -> list[np.ndarray]:
    """Each flat piece joins (in place) a part it touches in the image: it lies on the support where
    that part stands, so touching in the image is touching (a blade is thinner than its handle, a depth
    step apart from above). Of several, it joins the one it makes the most convex shape with (`_solidity`):
    a blade continues its handle's line, and against a board's side it would stand out of it at an
    angle. Returns the pieces that joined a part."""
    joined = []
    for piece in pieces:
        ring = cv2.dilate(piece.astype(np.uint8), _KERNEL, iterations=2).astype(bool) & ~piece
        touching = [i for i, mask in enumerate(masks) if (ring & mask).any()]
        if not touching:
            continue
        best = (touching[0] if len(touching) == 1
                else max(touching, key=lambda i: _solidity(masks[i] | piece)))
        masks[best] |= piece
        joined.append(piece)
    return joined


def _solidity(mask: np.ndarray) -> float:
    """The share of its convex hull's area a mask fills."""
    hull = cv2.convexHull(cv2.findNonZero(mask.astype(np.uint8)))
    return float(np.count_nonzero(mask)) / max(cv2.contourArea(hull), 1.0)


def _spreads(points: np.ndarray, plane: SupportPlane) -> np.ndarray:
    """How far a part's points reach along the support's two axes and up from it, largest first
    (10-90 percentile: the few pixels bleeding over an edge do not count)."""
    local = points @ plane.basis().T
    return np.sort(np.percentile(local, 90, axis=0) - np.percentile(local, 10, axis=0))[::-1]


def _neutral_shade(classes: np.ndarray, mask: np.ndarray) -> int:
    return int(np.argmax(np.bincount(classes[mask], minlength=len(COLOURS))[:len(NEUTRAL)]))


def _rises_over(neutral: np.ndarray, coloured: np.ndarray, height: np.ndarray) -> bool:
    """Whether a neutral part bigger than the coloured part it borders rises over it (NEUTRAL_FLUSH_M):
    something resting on it, not its decor."""
    if np.count_nonzero(neutral) <= np.count_nonzero(coloured):
        return False
    return float(np.median(height[neutral])) > float(np.percentile(height[coloured], 90)) + NEUTRAL_FLUSH_M


def _attached_to(mask: np.ndarray, others: list[np.ndarray], points: np.ndarray, min_pixels: float) -> int | None:
    """Index of the mask in ``others`` (of at least ``min_pixels``) that shares the longest border with
    ``mask``, continuous in depth there; None if none does."""
    ring = cv2.dilate(mask.astype(np.uint8), _KERNEL, iterations=2).astype(bool) & ~mask
    best, best_border = None, 0
    for i, other in enumerate(others):
        if np.count_nonzero(other) < min_pixels:
            continue
        border = ring & other
        n = int(np.count_nonzero(border))
        if n > best_border and _touches_in_depth(points, mask, border):
            best, best_border = i, n
    return best


def _touches_in_depth(points: np.ndarray, mask: np.ndarray, border: np.ndarray, gap_m: float = 0.01) -> bool:
    """Whether the neutral part's pixels next to ``border`` come within ``gap_m`` of it in 3D."""
    if not border.any():
        return False
    near = cv2.dilate(border.astype(np.uint8), _KERNEL, iterations=2).astype(bool) & mask
    if not near.any():
        return False
    from scipy.spatial import cKDTree

    distances, _ = cKDTree(points[border]).query(points[near], k=1)
    return float(distances.min()) < gap_m


GAP_BEHIND_M = 0.05     # a part this much further from the camera than the object around it is seen through it


def _seen_through(mask: np.ndarray, carrier: np.ndarray, points: np.ndarray) -> bool:
    """Whether a part shows through a gap in ``carrier``: at least half its ring of neighbours is the
    carrier, and its median depth lies GAP_BEHIND_M beyond theirs. A tab, a knob or a handle is level with
    what carries it, or nearer; at a grazing angle the surface behind a handle's loop can still meet the
    carrier's in depth."""
    ring = cv2.dilate(mask.astype(np.uint8), _KERNEL, iterations=2).astype(bool) & ~mask
    around = ring & carrier
    if 2 * np.count_nonzero(around) < np.count_nonzero(ring):
        return False
    return float(np.median(points[mask][:, 2]) - np.median(points[around][:, 2])) > GAP_BEHIND_M


SAMPLE_POINTS = 400


def _sample(points: np.ndarray) -> np.ndarray:
    return points[::max(1, len(points) // SAMPLE_POINTS)]


def _share_near(a: np.ndarray | None, b: np.ndarray | None, within_m: float) -> float:
    """The share of sample ``a``'s points within ``within_m`` of sample ``b``'s."""
    if a is None or b is None or not len(a) or not len(b):
        return 0.0
    from scipy.spatial import cKDTree

    return float(np.isfinite(cKDTree(b).query(a, k=1, distance_upper_bound=within_m)[0]).mean())


def _near(a: np.ndarray | None, b: np.ndarray | None, within_m: float) -> bool:
    """Whether two point samples come within ``within_m`` of each other."""
    return _share_near(a, b, within_m) > 0


def _part(colour: int, mask: np.ndarray, points: np.ndarray, split: int = -1) -> Part:
    inside = points[mask]
    return Part(colour, mask, inside.mean(axis=0), int(np.count_nonzero(mask)), _sample(inside), split)


# -- names ----------------------------------------------------------------------------------------

FLAT_RATIO = 0.35        # height below this share of the footprint's long side: a flat object
THIN_RATIO = 0.35        # footprint's short side below this share of its long side: a thin object
ROUND_FILL = 0.88        # footprint filling less of its bounding rectangle than this: round


def shape_name(points: np.ndarray, plane: SupportPlane) -> str:
    """A coarse shape word from an object's points: disc, slab, panel, bar, cylinder or box."""
    if len(points) < 5:
        return "blob"
    local = points @ plane.basis().T
    # the top's height over the support: what a view from above or from the side agrees on
    height = max(float(np.percentile(plane.height(points), 98)), 1e-4)
    footprint = local[:, :2].astype(np.float32)
    (_, _), (w, h), _ = cv2.minAreaRect(footprint)
    long_side, short_side = max(w, h, 1e-4), max(min(w, h), 1e-4)
    hull_area = cv2.contourArea(cv2.convexHull(footprint))
    round_ = hull_area / (long_side * short_side) < ROUND_FILL
    if height < FLAT_RATIO * long_side and short_side >= THIN_RATIO * long_side:
        return "disc" if round_ else "slab"
    if short_side < THIN_RATIO * long_side:
        return "panel" if height >= THIN_RATIO * long_side else "bar"
    return "cylinder" if round_ else "box"


def object_name(colour: int, points: np.ndarray, plane: SupportPlane) -> str:
    return f"{COLOURS[colour]}_{shape_name(points, plane)}"


SHAPES = ("disc", "slab", "panel", "bar", "cylinder", "box", "blob")


def look_name_parts(label: str) -> tuple[str, str] | None:
    """(colour, shape) of a label this segmenter made ("red_box", "gray_disc_2"); None for any other
    label (a recording's instance names such as "red_block" or "plate")."""
    words = label.split("_")
    if len(words) == 3 and words[2].isdigit():
        words = words[:2]
    if len(words) == 2 and words[0] in COLOURS and words[1] in SHAPES:
        return words[0], words[1]
    return None


def same_colour_class(a: str, b: str) -> bool:
    """Whether two labels this segmenter made name one colour class: both neutral (white, gray and
    black are shades of one surface under the light), or one hue. Labels not named by their look
    never do."""
    looks = look_name_parts(a), look_name_parts(b)
    if None in looks:
        return False
    (colour_a, _), (colour_b, _) = looks
    return colour_a == colour_b or (colour_a in NEUTRAL and colour_b in NEUTRAL)


SYNONYMS = {"block": "box", "cube": "box", "brick": "box", "crate": "box", "cabinet": "box", "plate": "disc",
            "dish": "disc", "saucer": "disc", "lid": "disc", "can": "cylinder", "cup": "cylinder",
            "mug": "cylinder", "bottle": "cylinder", "jar": "cylinder", "board": "slab", "tray": "slab",
            "drawer": "panel", "door": "panel", "handle": "bar", "stick": "bar"}


def resolve_name(phrase: str, labels: list[str]) -> str | None:
    """The pixel-named label a phrase such as "the red block" means, by colour and shape words.

    Colour words count twice as much as shape words (a colour is what the pixels show best); ties
    and phrases that share no word with any label give None.
    """
    words = [SYNONYMS.get(w, w) for w in phrase.lower().replace("_", " ").split()]
    scores = {}
    for label in labels:
        parts = label.split("_")
        scores[label] = sum(2 if w in COLOURS else 1 for w in words if w in parts)
    if not scores:
        return None
    best = max(scores.values())
    winners = [label for label, score in scores.items() if score == best]
    return winners[0] if best > 0 and len(winners) == 1 else None


# -- tracks over time -----------------------------------------------------------------------------

@dataclass
class Track:
    label: str                  # a part's track carries the label of the object it is a part of
    colour: int
    centroid: np.ndarray
    last_seen: int
    seen: int = 1
    part_of: str | None = None
    pixels: int = 0             # at its last sighting as its track's biggest part
    sample: np.ndarray | None = None    # camera-frame points of all its parts at its last sighting


OWN_SIZE_RATIO = 0.33    # a part this close in size to a track's last sighting may be that object
PART_RATIO = 0.15        # an attached part has at most this share of its carrier's pixels ...
PART_MAX_M = 0.12        # ... and no side longer than this: a tab, a handle, a knob; not a drawer's front
TOUCH_M = 0.02           # a part this near a track's last points continues it, however far its centroid is
SAME_PLACE_M = 0.005     # points this near a track's last ones are where it was (a static object's own)


@dataclass
class PixelSegmenterState:
    plane: SupportPlane | None = None
    tracks: list[Track] = field(default_factory=list)
    frames: int = 0


@register_segmenter("pixels")
class PixelSegmenter:
    """Objects from colour and depth alone (see the module doc). Call ``masks`` on frames in order.

    ``gate_m`` bounds how far an object may move between two sightings and still be the same track;
    ``min_new_pixels`` keeps fragments (an object peeking between fingers) from starting new tracks.
    """

    privileged = False

    def __init__(self, gate_m: float = 0.15, min_new_pixels: int = 25, min_pixels: int = 8,
                 plane_threshold_m: float = 0.004, gate_growth_m: float = 0.05, max_gate_m: float = 0.8):
        self.gate_m = gate_m
        self.gate_growth_m = gate_growth_m
        self.max_gate_m = max_gate_m
        self.min_new_pixels = min_new_pixels
        self.min_pixels = min_pixels
        self.plane_threshold_m = plane_threshold_m
        self.state = PixelSegmenterState()

    def reset(self) -> None:
        self.state = PixelSegmenterState()

    def plane_for(self, frame) -> SupportPlane:
        """The support plane, fitted on the first frame and refitted when it stops explaining the depth."""
        plane = self.state.plane
        if plane is not None:
            points = backproject(frame.depth_m, frame.K, stride=8)
            if len(points) and np.mean(np.abs(plane.height(points)) < self.plane_threshold_m) > 0.3:
                return plane
        points = backproject(frame.depth_m, frame.K, stride=2)
        try:
            plane = fit_support_plane(points, self.plane_threshold_m)
        except ValueError as error:
            raise ValueError(f"frame {frame.index}: {error}") from None
        self.state.plane = plane
        return plane

    def masks(self, frame, labels: dict[int, str] | None = None, exclude: np.ndarray | None = None
              ) -> dict[str, np.ndarray]:
        """Masks by track label; ``labels`` (the recording's names) is ignored by design."""
        plane = self.plane_for(frame)
        # every part of this frame is matched against where the tracks were before it: a track's
        # biggest part moving its centroid must not push its other parts out of the gate
        before = {id(t): t.centroid for t in self.state.tracks}
        found = frame_parts(frame.color, frame.depth_m, frame.K, plane, exclude, self.min_pixels,
                            apart=lambda parts: self._own_objects(parts, frame.index))
        out: dict[str, np.ndarray] = {}
        self.state.frames += 1
        claimed: set[int] = set()
        placed: list[tuple[Part, Track]] = []
        samples: dict[int, tuple[Track, list[np.ndarray]]] = {}
        # pieces split apart in depth are two objects: one never joins the track the other took
        taken_by_split: dict[int, set[int]] = {}
        for part in sorted(found.parts, key=lambda p: -p.pixels):
            track = self._match(part, frame.index, before, taken_by_split.get(part.split, set()))
            if track is None:
                carrier = self._carrier(part, placed, found.points, plane)
                if carrier is not None and _seen_through(part.mask, carrier[0].mask, found.points):
                    # what shows through a gap in an object (a drawer handle's loop) lies behind it: a
                    # glimpse of another object, too little to track, and no part of this one
                    continue
                if carrier is not None:
                    # first seen attached to a bigger object (a seat's tab, a pan's handle): a part of it,
                    # for as long as the track lasts, so the contact is with one object, not two
                    label = carrier[1].label
                    track = Track(label, part.colour, part.centroid, frame.index, part_of=label)
                    self.state.tracks.append(track)
                elif part.pixels < self.min_new_pixels:
                    continue
                else:
                    track = self._new_track(part, found.points[part.mask], plane, frame.index)
            else:
                # the biggest part of a track moves its centroid; fragments only join it
                if id(track) not in claimed:
                    track.centroid, track.pixels = part.centroid, part.pixels
                    track.seen += 1
                track.last_seen = frame.index
            claimed.add(id(track))
            if part.split >= 0:
                taken_by_split.setdefault(part.split, set()).add(id(track))
            placed.append((part, track))
            samples.setdefault(id(track), (track, []))[1].append(part.sample)
            out[track.label] = out[track.label] | part.mask if track.label in out else part.mask
        for track, parts in samples.values():
            track.sample = np.concatenate(parts)
        return out

    def _carrier(self, part: Part, placed: list[tuple[Part, Track]], points: np.ndarray,
                 plane: SupportPlane) -> tuple[Part, Track] | None:
        """The bigger object of this frame (its part and track) a small new part is attached to: it shares
        a border with it, continuous in depth (see PART_RATIO, PART_MAX_M); the one sharing the longest."""
        if _spreads(points[part.mask], plane)[0] > PART_MAX_M:
            return None
        best = _attached_to(part.mask, [other.mask for other, _ in placed], points, part.pixels / PART_RATIO)
        return None if best is None else placed[best]

    def _own_objects(self, parts: list[Part], index: int) -> list[bool]:
        """Which of a frame's neutral parts are objects tracked on their own (a knife put down on a
        board): the part nearest its track, of about the track's size, where the track was last seen
        apart; a coloured object's neutral decor never was. Only the nearest, or a piece lying where the
        track's points were: what a moving neutral object uncovers (a door frame's shaded inside) is
        near it too, but is not it."""
        tracks = [self._match(part, index) for part in parts]
        nearest: dict[int, int] = {}
        for i, (part, track) in enumerate(zip(parts, tracks)):
            if track is None:
                continue
            j = nearest.get(id(track))
            if j is None or (np.linalg.norm(track.centroid - part.centroid)
                             < np.linalg.norm(track.centroid - parts[j].centroid)):
                nearest[id(track)] = i
        def own(i: int, part: Part, track: Track | None) -> bool:
            if track is None or track.part_of is not None or track.pixels <= 0:
                return False
            if nearest[id(track)] == i:
                return OWN_SIZE_RATIO <= part.pixels / track.pixels <= 1 / OWN_SIZE_RATIO
            # another piece of it, where it already was (a standing cup cut in two by one tilted over it)
            return _share_near(part.sample, track.sample, SAME_PLACE_M) >= 0.5

        return [own(i, part, track) for i, (part, track) in enumerate(zip(parts, tracks))]

    def _match(self, part: Part, index: int, centroids: dict[int, np.ndarray] | None = None,
               excluded: set[int] = frozenset()) -> Track | None:
        """The nearest track of the part's colour within the gate; a track hidden for a while (carried
        behind the hand) may have gone further, so its gate grows with the frames it was missed.
        ``centroids`` (by track id) overrides where tracks are taken to be; ``excluded`` (track ids)
        are not candidates."""
        candidates = [t for t in self.state.tracks if (t.colour == part.colour
                      or (is_neutral(t.colour) and is_neutral(part.colour))) and id(t) not in excluded]
        if not candidates:
            return None
        where = centroids or {}
        distances = [float(np.linalg.norm(where.get(id(t), t.centroid) - part.centroid)) for t in candidates]
        # a part within its gate or touching what the track last was (a handle at a wide door's far
        # edge, its centroid beyond the gate from the door's); the nearest centroid among those
        for k in np.argsort(distances, kind="stable"):
            track = candidates[k]
            missed = max(index - track.last_seen - 1, 0)
            gate = min(self.gate_m + self.gate_growth_m * missed, self.max_gate_m)
            if distances[k] <= gate or _near(part.sample, track.sample, TOUCH_M):
                return track
        return None

    def _new_track(self, part: Part, points: np.ndarray, plane: SupportPlane, index: int) -> Track:
        base = object_name(part.colour, points, plane)
        taken = {t.label for t in self.state.tracks}
        label, n = base, 2
        while label in taken:
            label, n = f"{base}_{n}", n + 1
        track = Track(label, part.colour, part.centroid, index, pixels=part.pixels)
        self.state.tracks.append(track)
        return track
