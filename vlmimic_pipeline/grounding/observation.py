"""One pass of perception over a video, shared by the grounding stages.

Two components, each chosen by name: the segmenter (object masks) and the hand tracker (the
demonstrator's gripper or hand per frame). Either may be privileged (reading recorded simulator
channels) or pixel-based; the observation is privileged if any component is.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass

import cv2
import numpy as np
from pydantic import BaseModel
from scipy.spatial import cKDTree

# gripper_tracking registers "gripper_icp" with the hand trackers; imported here, where trackers are made
from vlmimic_pipeline.perception import gripper_tracking  # noqa: F401
from vlmimic_pipeline.geometry import invert, transform_points
from vlmimic_pipeline.perception.hand import hand_model_points, make_hand_tracker
from vlmimic_pipeline.perception.objects import MIN_POINTS
from vlmimic_pipeline.perception.pixel_segmentation import PART_MAX_M, PART_RATIO, same_colour_class
from vlmimic_pipeline.perception.pointcloud import project
from vlmimic_pipeline.perception.segmentation import (
    FrameObservation, make_segmenter, observation_from_masks)


class PerceptionConfig(BaseModel):
    """Which perception components to use.

    ``segmenter``: "instances" reads the recorded masks (privileged), "pixels" segments colour and
    depth. ``hand_pose``: a registered hand tracker: "recorded" reads /hand/pose (privileged),
    "gripper_icp" registers the gripper's model against the pixels, others (e.g. "human") as registered.
    """

    segmenter: str = "instances"
    hand_pose: str = "recorded"
    stride: int = 1
    # a tracking segmenter's track seen in fewer than this share of the frames is noise, not an object
    # (a fringe of the neighbouring hue on a shaded side, a piece showing between the fingers)
    min_track_share: float = 0.05


@dataclass
class VideoObservation:
    frames: list[FrameObservation]
    hand_poses: list[np.ndarray | None]
    apertures: list[float | None]
    stamps_ns: np.ndarray
    labels: dict[int, str]
    privileged: bool
    hand_model: bool = True          # the tracker's hand is a posed gripper model (else: its mask's points)
    hand_kind: str = "gripper"       # whose hand the tracker follows: "gripper" or "human"
    # per frame, whether the opening was measured (else `apertures` holds the tracker's last measured
    # one: fingers hidden behind the palm); None: every known opening was measured (a recorded channel)
    aperture_observed: list[bool] | None = None

    @property
    def perception(self) -> str:
        return "privileged" if self.privileged else "pixels"

    def hand_cloud(self, index: int) -> np.ndarray:
        """The hand's points in frame ``index``: the posed gripper model when the tracker has one and
        the pose is known, else the pixels the tracker (or segmenter) gave the hand."""
        pose = self.hand_poses[index]
        if pose is not None and self.hand_model:
            return hand_model_points(pose, self.apertures[index])
        points = self.frames[index].hand_points()
        if len(points) == 0 and pose is not None:
            return hand_model_points(pose, self.apertures[index])
        return points

    def object_labels(self) -> list[str]:
        labels = []
        for frame in self.frames:
            labels += [label for label in frame.object_labels() if label not in labels]
        return labels


def _accepts_exclude(segmenter) -> bool:
    return "exclude" in inspect.signature(segmenter.masks).parameters


def _transient_labels(frames: list[FrameObservation], min_share: float) -> set[str]:
    """Object labels seen in fewer than ``min_share`` of ``frames`` (objects stay in view; noise does not)."""
    counts: dict[str, int] = {}
    for frame in frames:
        for label in frame.object_labels():
            counts[label] = counts.get(label, 0) + (frame.pixels[label] > 0)
    return {label for label, n in counts.items() if n < min_share * len(frames)}


def _drop_labels(frame: FrameObservation, drop: set[str]) -> None:
    """Remove ``drop`` from a frame's clouds and its instance image (whose ids follow the label order)."""
    labels = list(frame.pixels)
    if not drop & set(labels):
        return
    if frame.instances is not None:
        remap = np.zeros(len(labels) + 1, frame.instances.dtype)
        kept = [label for label in labels if label not in drop]
        for old, label in enumerate(labels, start=1):
            remap[old] = 1 + kept.index(label) if label in kept else 0
        frame.instances = remap[frame.instances]
    for label in drop:
        frame.points.pop(label, None)
        frame.pixels.pop(label, None)


SAME_PLACE_M = 0.003      # voxel of the "same place" test: static surfaces seen twice agree this closely
STATIC_SHARE = 0.9        # an object this much of whose points are where they are later has not moved
SWALLOWED_SHARE = 0.1     # ... and this share of another's points there (at least SWALLOWED_POINTS) are its own
SWALLOWED_POINTS = 30


def _cells(points: np.ndarray) -> np.ndarray:
    """Sorted voxel keys of a cloud (for membership tests by searchsorted)."""
    cells = np.floor(points / SAME_PLACE_M).astype(np.int64) + (1 << 20)
    return np.unique((cells[:, 0] << 42) | (cells[:, 1] << 21) | cells[:, 2])


def _near_cells(points: np.ndarray) -> np.ndarray:
    """Voxel keys of a cloud and of the voxels next to them: what lies within about a voxel of it."""
    steps = np.array([[x, y, z] for x in (-1, 0, 1) for y in (-1, 0, 1) for z in (-1, 0, 1)]) * SAME_PLACE_M
    return np.unique(np.concatenate([_cells(points + step) for step in steps]))


def _inside(points: np.ndarray, keys: np.ndarray) -> np.ndarray:
    if not len(points) or not len(keys):
        return np.zeros(len(points), bool)
    cells = np.floor(points / SAME_PLACE_M).astype(np.int64) + (1 << 20)
    mine = (cells[:, 0] << 42) | (cells[:, 1] << 21) | cells[:, 2]
    at = np.clip(np.searchsorted(keys, mine), 0, len(keys) - 1)
    return keys[at] == mine


def return_swallowed(frames: list[FrameObservation]) -> None:
    """Give back, with hindsight, the surface one pixel track swallowed of another (in place).

    Two objects of one neutral colour that touch (a grey lid on a grey pan) are one part to a
    segmenter until they come apart, and the part's track keeps only one of them. Once both are seen
    apart, at the frame j B is seen best with A beside it, the points A showed before j where B is then,
    while B has not moved (what B showed then, if anything, is still where it is or hidden behind
    something else), and A is not (A has left), are B's: objects do not move by themselves, so B was
    there all along.
    """
    labels = _labels_in_order(frames)
    for b in labels:
        both = [i for i, f in enumerate(frames) if len(f.points.get(b, ())) and len(
            [a for a in f.object_labels() if a != b and len(f.points[a])])]
        if not both:
            continue
        j = max(both, key=lambda i: len(frames[i].points[b]))
        where_b, nearest = _near_cells(frames[j].points[b]), _nearest_depth(frames[j])
        # B must stand where it was first seen: seen best while carried (a cup tilted over another to
        # pour), it only passes by what it comes near
        first_b = next(f.points[b] for f in frames if len(f.points.get(b, ())))
        if np.mean(_still_there(first_b, where_b, frames[j], nearest)) < STATIC_SHARE:
            continue
        for a in labels:
            if a == b or not len(frames[j].points.get(a, ())):
                continue
            where_a = _near_cells(frames[j].points[a])
            # only before j: after it, what A shows where B was is what B uncovered (a cup emptied of its beads)
            for i, frame in enumerate(frames[:j]):
                if not len(frame.points.get(a, ())):
                    continue
                # B wholly swallowed (or hidden) has nothing to show it stood still but A's points
                b_points = frame.points.get(b, np.zeros((0, 3)))
                if len(b_points) and np.mean(_still_there(b_points, where_b, frames[j], nearest)) < STATIC_SHARE:
                    continue
                a_points = frame.points[a]
                theirs = _inside(a_points, where_b) & ~_inside(a_points, where_a)
                if theirs.sum() < max(SWALLOWED_POINTS, SWALLOWED_SHARE * len(a_points)):
                    continue
                _move_points(frame, a, b, theirs)


ABSORBED_SHARE = 0.5      # a track showing at most this share of its points where it never was, grew by another's


def _behind(frame: FrameObservation, label: str):
    """A test of which points fall in ``label``'s pixels in ``frame`` (none without an instance image)."""
    if frame.instances is None or frame.K is None or label not in frame.pixels:
        return lambda points: np.zeros(len(points), bool)
    own = 1 + list(frame.pixels).index(label)

    def test(points: np.ndarray) -> np.ndarray:
        uv, ok = _pixels(points, frame)
        out = np.zeros(len(points), bool)
        out[ok] = frame.instances[uv[ok, 1], uv[ok, 0]] == own
        return out
    return test


def return_absorbed(frames: list[FrameObservation]) -> None:
    """Give back, with hindsight, an object carried up to another of its colour class, which then
    showed it as its own (in place).

    A blue block lowered onto a tower borders, in the image, the blue plate behind the tower: one part
    to a segmenter, and the plate's track takes it over; the block's track ends before it is let go.
    After the last frame B is seen in, the points A shows where A was never seen before then are B's,
    where there are at least SWALLOWED_POINTS of them and at most ABSORBED_SHARE of A's: objects do
    not grow, and A still stands where it stood. What A shows behind where B first stood (in B's pixels
    then) is A's, uncovered: B taken off it and out of view.
    """
    labels = _labels_in_order(frames)
    for b in labels:
        sightings = [i for i, f in enumerate(frames) if len(f.points.get(b, ())) >= PIECE_MIN_POINTS]
        if not sightings or sightings[-1] == len(frames) - 1:
            continue
        last = sightings[-1]
        behind_b = _behind(frames[sightings[0]], b)
        for a in labels:
            if a == b or not same_colour_class(a, b):
                continue
            # where A stood is a voxel set over many frames: built only for an A seen after B's end
            later = [f for f in frames[last + 1:] if len(f.points.get(a, ())) >= SWALLOWED_POINTS]
            before = [f.points[a] for f in frames[:last + 1] if len(f.points.get(a, ()))]
            if not later or not before:
                continue
            where_a = _near_cells(np.vstack(before))
            for frame in later:
                points = frame.points[a]
                new = ~_inside(points, where_a) & ~behind_b(points)
                if SWALLOWED_POINTS <= new.sum() <= ABSORBED_SHARE * len(points):
                    _move_points(frame, a, b, new)


PIECE_TOUCH_M = 0.01      # two pieces of one object meet: this many of their points this near each other
PIECE_TOUCH_POINTS = 10
PIECE_BORDER_PIXELS = 10  # ... or share this long a border in the image
PIECE_MIN_POINTS = 20     # sightings smaller than this say nothing about whether a track stood still


def static_labels(frames: list[FrameObservation]) -> set[str]:
    """The object tracks that never moved: in every frame it is seen in, at least STATIC_SHARE of a
    track's points are where it is in the frame it shows most of itself (or hidden there behind
    something nearer the camera)."""
    static = set()
    for label in _labels_in_order(frames):
        seen = [f for f in frames if len(f.points.get(label, ())) >= PIECE_MIN_POINTS]
        if not seen:
            continue
        best = max(seen, key=lambda f: len(f.points[label]))
        where, nearest = _near_cells(best.points[label]), _nearest_depth(best)
        if all(np.mean(_still_there(f.points[label], where, best, nearest)) >= STATIC_SHARE for f in seen):
            static.add(label)
    return static


def _pieces_meet(frame: FrameObservation, a: str, b: str) -> bool:
    """Whether two tracks could be pieces of one object in a frame: they touch in 3D (at least
    PIECE_TOUCH_POINTS of ``a``'s points within PIECE_TOUCH_M of ``b``'s), or share a border in the
    image of at least PIECE_BORDER_PIXELS and lie no farther apart than the smaller is long (a pan's
    rim is cut away at the depth step between its wall and its inside: they meet across it only in
    the image)."""
    points_a, points_b = frame.points.get(a, ()), frame.points.get(b, ())
    if min(len(points_a), len(points_b)) < PIECE_TOUCH_POINTS:
        return False
    distances, _ = cKDTree(points_b).query(points_a, k=1)
    if np.count_nonzero(distances < PIECE_TOUCH_M) >= PIECE_TOUCH_POINTS:
        return True
    if frame.instances is None:
        return False
    labels = list(frame.pixels)
    mask_a = (frame.instances == 1 + labels.index(a)).astype(np.uint8)
    ring = cv2.dilate(mask_a, np.ones((3, 3), np.uint8), iterations=2).astype(bool)
    border = np.count_nonzero(ring & (frame.instances == 1 + labels.index(b)))
    length = min(_length(points_a), _length(points_b))
    return border >= PIECE_BORDER_PIXELS and float(distances.min()) <= length


def _length(points: np.ndarray) -> float:
    """A cloud's longest extent (10-90 percentile per world axis: a few stray points do not count)."""
    return float(np.max(np.percentile(points, 90, axis=0) - np.percentile(points, 10, axis=0)))


def merge_static_pieces(frames: list[FrameObservation], still: set[str] | None = None) -> dict[str, str]:
    """Join, with hindsight, the tracks that are pieces of one object that never moved (in place);
    returns {piece: the label it joined}.

    A neutral object is cut at its own depth steps (a saucepan's wall, its inside and its handle), and
    pieces first seen apart (a lid hides the rim between them) become tracks of their own. Tracks that
    both stood still all video, are of one colour class and touch in 3D in some frame are one object:
    two objects placed touching are not told apart this way, but as neither is ever moved, no stage
    acts on either alone. The merged track keeps the label seen first. ``still``: `static_labels`, if known.
    """
    still = static_labels(frames) if still is None else still

    def pieces(a: str, b: str) -> bool:
        return same_colour_class(a, b) and any(
            _pieces_meet(f, a, b) for f in frames if a in f.points and b in f.points)
    return _join_tracks(frames, [label for label in _labels_in_order(frames) if label in still], pieces)


RIGID_SPAN_M = 0.02       # pieces of one object keep their centres this steady a distance apart (occlusion)
MOVING_TOGETHER_FRAMES = 3
MOVING_MEET_SHARE = 0.5


def merge_moving_pieces(frames: list[FrameObservation], still: set[str] | None = None) -> dict[str, str]:
    """Join, with hindsight, the tracks that are pieces of one object moved about (in place); returns
    {piece: the label it joined}.

    An object of several colours (a toy figure: a yellow torso, blue legs, a skin-coloured head) is
    several parts to a segmenter that parts by colour, each its own track, and each a fraction of the
    object's size. Two tracks are pieces of one object when both moved (neither is in ``still``, by
    default `static_labels`), and in the frames both show at least PIECE_MIN_POINTS (at least
    MOVING_TOGETHER_FRAMES of them) their centres stay a steady distance apart (within RIGID_SPAN_M:
    what the fingers hide shifts a centre) and they meet (`_pieces_meet`) in at least MOVING_MEET_SHARE
    of those frames. Two objects carried apart change their distance; one moved past another that
    stands still is not a moved track pair. The merged track keeps the label seen first.
    """
    still = static_labels(frames) if still is None else still
    moving = [label for label in _labels_in_order(frames) if label not in still]

    def pieces(a: str, b: str) -> bool:
        both = [f for f in frames if min(len(f.points.get(a, ())), len(f.points.get(b, ()))) >= PIECE_MIN_POINTS]
        if len(both) < MOVING_TOGETHER_FRAMES:
            return False
        apart = [float(np.linalg.norm(f.points[a].mean(axis=0) - f.points[b].mean(axis=0))) for f in both]
        if max(apart) - min(apart) > RIGID_SPAN_M:
            return False
        return sum(_pieces_meet(f, a, b) for f in both) >= MOVING_MEET_SHARE * len(both)
    return _join_tracks(frames, moving, pieces)


def _labels_in_order(frames: list[FrameObservation]) -> list[str]:
    return list(dict.fromkeys(label for f in frames for label in f.object_labels()))


def _join_tracks(frames: list[FrameObservation], labels: list[str], pieces) -> dict[str, str]:
    """Join the ``labels`` that ``pieces(a, b)`` says are of one object, transitively, under the label
    first in ``labels`` (in place); returns {piece: the label it joined}."""
    root = {label: label for label in labels}

    def find(label: str) -> str:
        while root[label] != label:
            label = root[label]
        return label

    for i, a in enumerate(labels):
        for b in labels[i + 1:]:
            if find(a) != find(b) and pieces(a, b):
                root[find(b)] = find(a)
    joined = {label: find(label) for label in labels if find(label) != label}
    for frame in frames:
        for piece, whole in joined.items():
            if piece in frame.pixels:
                _join_label(frame, piece, whole)
    return joined


BEHIND_GAP_PX = 3         # a piece ending this near another's pixels in the image ...
BEHIND_M = 0.005          # ... and this much farther from the camera there goes on behind it
BEHIND_BORDER_PIXELS = 3
HANGING_M = 0.02          # a piece whose bottom is this far above the object's hangs from something


def join_pieces_behind(frame: FrameObservation) -> dict[str, str]:
    """Join, at a single look, a small piece to the object of its colour class it goes on behind (in
    place); returns {piece: the label it joined}.

    A saucepan's handle reaching back past the pan's lid: its near end is hidden behind the pan, so the
    view shows it as a piece of its own, centimetres from anything seen of the pan. A video shows the
    two meet once the lid is off (merge_static_pieces); one look has only this: the piece ends, in the
    image, at the object's outline and farther from the camera than the object there; it is the size
    of a part (a handle, a tab: at most PART_RATIO of the object's pixels, no side longer than
    PART_MAX_M); and it hangs, its bottom HANGING_M above the object's: a block standing on the table
    behind a plate of its colour is an object of its own. Labels not made from the look (a recording's
    instances) are never joined; nor is anything in a frame without a camera pose (no "up").
    """
    if frame.instances is None or frame.K is None or frame.T_world_camera is None:
        return {}
    joined: dict[str, str] = {}
    kernel = np.ones((3, 3), np.uint8)
    for piece in sorted((l for l in frame.pixels if frame.pixels[l] > 0), key=lambda l: frame.pixels[l]):
        if piece not in frame.pixels or _length(frame.points[piece]) > PART_MAX_M:
            continue
        labels = list(frame.pixels)
        mask = frame.instances == 1 + labels.index(piece)
        near_piece = cv2.dilate(mask.astype(np.uint8), kernel, iterations=BEHIND_GAP_PX).astype(bool)
        best, best_border = None, 0
        for whole in labels:
            if (whole == piece or not same_colour_class(piece, whole)
                    or frame.pixels[piece] > PART_RATIO * frame.pixels[whole]
                    or _bottom(frame.points[piece]) < _bottom(frame.points[whole]) + HANGING_M):
                continue
            other = frame.instances == 1 + labels.index(whole)
            border = near_piece & other
            ends = cv2.dilate(other.astype(np.uint8), kernel, iterations=BEHIND_GAP_PX).astype(bool) & mask
            n = int(np.count_nonzero(border))
            if n < BEHIND_BORDER_PIXELS or np.count_nonzero(ends) < BEHIND_BORDER_PIXELS or n <= best_border:
                continue
            behind = _depth_at(frame, piece, ends) - _depth_at(frame, whole, border)
            if np.isfinite(behind) and behind >= BEHIND_M:
                best, best_border = whole, n
        if best is not None:
            _join_label(frame, piece, best)
            joined[piece] = best
    return {piece: _root(joined, whole) for piece, whole in joined.items()}


FLOATING_M = 0.03            # an object whose seen points begin this far above the support ...
RESTS_ON_M = 0.015           # ... that no other object's points come this near ...
HIDDEN_BELOW_SHARE = 0.8     # ... with this share of the column under them behind nearer surfaces
COLUMN_STEP_M = 0.01


def hidden_below(frame: FrameObservation, support_z: float) -> list[str]:
    """The objects seen only from some height up, the rest of them hidden: their points begin
    FLOATING_M above the support (``support_z``: its height in the world), no other object's come
    within RESTS_ON_M of them, none holds them in its footprint (`_stands_in`), and the column under
    them, down to the support, lies behind nearer surfaces the frame shows (HIDDEN_BELOW_SHARE of it).
    A bottle standing behind a drawer shows its top over the drawer's front: it stands on the table,
    and is as tall as that. A lid on its pan (whose wall hides what is under the lid) rests on what it
    touches; a block in an open drawer, whose floor the front hides, stands in it; a handle on a
    drawer's front, a toy's head on its body show what is under them. Only frames with a camera pose
    know "down"."""
    if frame.T_world_camera is None:
        return []
    nearest = None       # made for the first object that floats (most looks have none)
    out = []
    for label, points in frame.points.items():
        if len(points) < MIN_POINTS:
            continue
        bottom = float(np.percentile(points[:, 2], 1))
        others = [p for other, p in frame.points.items() if other != label and len(p) >= MIN_POINTS]
        if (bottom < support_z + FLOATING_M or any(_stands_in(points, bottom, other) for other in others)
                or (others and cKDTree(np.vstack(others)).query(points, k=1)[0].min() < RESTS_ON_M)):
            continue
        nearest = _nearest_depth(frame) if nearest is None else nearest
        if nearest is None:         # no instance image to say what is nearer
            return []
        sample = points[::max(1, len(points) // 200)]
        levels = np.arange(support_z + COLUMN_STEP_M, bottom - COLUMN_STEP_M / 2, COLUMN_STEP_M)
        column = np.vstack([np.column_stack([sample[:, :2], np.full(len(sample), z)]) for z in levels])
        uv, ok = _pixels(column, frame)
        hidden = np.zeros(len(column), bool)
        hidden[ok] = nearest[uv[ok, 1], uv[ok, 0]] < _depth(column[ok], frame) - HIDDEN_M
        if hidden.mean() >= HIDDEN_BELOW_SHARE:
            out.append(label)
    return out


def _stands_in(points: np.ndarray, bottom: float, other: np.ndarray) -> bool:
    """Whether ``other``'s footprint (1-99 percentile) holds the centre of ``points`` and ``other``
    reaches down below their ``bottom``: they stand in it or on it."""
    centre = np.median(points[:, :2], axis=0)
    low, high = np.percentile(other[:, :2], [1, 99], axis=0)
    return bool(np.all(centre >= low) and np.all(centre <= high) and np.percentile(other[:, 2], 1) < bottom)


def _bottom(points: np.ndarray) -> float:
    return float(np.percentile(points[:, 2], 10)) if len(points) else float("nan")


def _root(joined: dict[str, str], label: str) -> str:
    while label in joined:
        label = joined[label]
    return label


def _depth_at(frame: FrameObservation, label: str, where: np.ndarray) -> float:
    """Median camera depth of ``label``'s points that fall in the ``where`` pixels (nan if none)."""
    points = frame.points[label]
    uv, ok = _pixels(points, frame)
    ok[ok] = where[uv[ok, 1], uv[ok, 0]]
    return float(np.median(_depth(points[ok], frame))) if ok.any() else float("nan")


def _join_label(frame: FrameObservation, piece: str, whole: str) -> None:
    """Make ``piece`` a part of ``whole`` in a frame: its points, pixels and instance image."""
    if whole not in frame.pixels:       # a new label takes the next instance id
        frame.points[whole], frame.pixels[whole] = np.zeros((0, 3)), 0
    labels = list(frame.pixels)
    if frame.instances is not None:
        frame.instances[frame.instances == 1 + labels.index(piece)] = 1 + labels.index(whole)
    frame.points[whole] = np.vstack([frame.points[whole], frame.points[piece]])
    frame.pixels[whole] += frame.pixels[piece]
    frame.points[piece], frame.pixels[piece] = np.zeros((0, 3)), 0
    _drop_labels(frame, {piece})


HIDDEN_M = 0.01           # a point is hidden where the frame shows something this much nearer the camera


def _nearest_depth(frame: FrameObservation) -> np.ndarray | None:
    """Per pixel, the camera depth of the nearest point the frame shows (inf where none); None without
    a camera and an instance image."""
    if frame.instances is None or frame.K is None:
        return None
    nearest = np.full(frame.instances.shape, np.inf)
    seen = [p for p in frame.points.values() if len(p)]
    if seen:
        seen = np.vstack(seen)
        uv, ok = _pixels(seen, frame)
        np.minimum.at(nearest, (uv[ok, 1], uv[ok, 0]), _depth(seen[ok], frame))
    return nearest


def _still_there(points: np.ndarray, where: np.ndarray, frame: FrameObservation,
                 nearest: np.ndarray | None) -> np.ndarray:
    """Which of an object's earlier points are where it is in ``frame`` (``where``), or hidden there
    behind something nearer the camera (the hand, another object; ``nearest``: `_nearest_depth`)."""
    hidden = np.zeros(len(points), bool)
    if nearest is not None and len(points):
        uv, ok = _pixels(points, frame)
        hidden[ok] = nearest[uv[ok, 1], uv[ok, 0]] < _depth(points[ok], frame) - HIDDEN_M
    return _inside(points, where) | hidden


def _depth(points: np.ndarray, frame: FrameObservation) -> np.ndarray:
    camera = points if frame.T_world_camera is None else transform_points(invert(frame.T_world_camera), points)
    return camera[:, 2]


def _pixels(points: np.ndarray, frame: FrameObservation) -> tuple[np.ndarray, np.ndarray]:
    """(uv, inside) of world points in the frame's image (camera-frame points without a camera pose)."""
    camera = points if frame.T_world_camera is None else transform_points(invert(frame.T_world_camera), points)
    uv = np.full((len(points), 2), -1, int)
    ahead = camera[:, 2] > 1e-6
    uv[ahead] = np.round(project(camera[ahead], frame.K)).astype(int)
    h, w = frame.instances.shape
    return uv, ahead & (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)


def _move_points(frame: FrameObservation, source: str, target: str, which: np.ndarray) -> None:
    """Move the ``which`` points of ``source`` to ``target`` in a frame, clouds and instance image."""
    if target not in frame.pixels:      # a new label takes the next instance id
        frame.points[target], frame.pixels[target] = np.zeros((0, 3)), 0
    moved = frame.points[source][which]
    frame.points[source] = frame.points[source][~which]
    frame.points[target] = np.vstack([frame.points[target], moved])
    labels = list(frame.pixels)
    if frame.instances is not None and frame.K is not None:
        uv, ok = _pixels(moved, frame)
        source_id, target_id = 1 + labels.index(source), 1 + labels.index(target)
        hit = frame.instances[uv[ok, 1], uv[ok, 0]] == source_id
        frame.instances[uv[ok, 1][hit], uv[ok, 0][hit]] = target_id
        frame.pixels[source] = int(np.count_nonzero(frame.instances == source_id))
        frame.pixels[target] = int(np.count_nonzero(frame.instances == target_id))
    else:
        frame.pixels[source] -= int(which.sum())
        frame.pixels[target] += int(which.sum())


BACKFILL_FRAMES = 45      # 3 s at 15 fps: the longest run of frames held for the hand tracker to fill


def observe_video(video, config: PerceptionConfig, indices=None) -> VideoObservation:
    """Segment, track the hand in and back-project every frame (or ``indices``) of a `DemoVideo`."""
    segmenter = make_segmenter(config.segmenter)
    tracker = make_hand_tracker(config.hand_pose)
    if config.hand_pose == "recorded" and not video.info.has_hand_pose:
        raise ValueError(f"{video.info.path}: no /hand/pose channel, which hand_pose='recorded' needs")
    if segmenter.privileged and not video.info.has_instances:
        raise ValueError(f"{video.info.path}: no /camera/instances channel, which segmenter="
                         f"{config.segmenter!r} needs")
    # the recording's instance names are privileged too: only a privileged segmenter sees them
    labels = video.instance_labels if segmenter.privileged else {}
    hand_label = "gripper" if getattr(tracker, "kind", "gripper") == "gripper" else "hand"
    exclude = _accepts_exclude(segmenter)
    stepping = hasattr(tracker, "step")
    if not stepping and config.hand_pose == "recorded":
        # frames are independent for the recorded channel: stream them instead of holding the video
        stepping = True
        tracker.step = lambda frame: tracker.track([frame])[0]
    if stepping:
        if hasattr(tracker, "reset"):
            tracker.reset()
        frames_in = video.frames(indices)
        estimates = None
    else:
        frames_in = list(video.frames(indices))
        estimates = tracker.track(frames_in)
    frames, hands, apertures, aperture_observed = [], [], [], []
    seen_labels: list[str] = []

    def take(frame, estimate) -> None:
        hand_mask = None if estimate is None else estimate.mask
        if hand_mask is None and estimate is not None and hand_label == "gripper" and not segmenter.privileged:
            # a gripper pose without pixels (the recorded channel): its pixels are where its model is
            hand_mask = gripper_tracking.gripper_mask(frame, estimate.pose7, estimate.aperture_m)
        if exclude and hand_mask is not None:
            masks = segmenter.masks(frame, labels, exclude=hand_mask)
        else:
            masks = segmenter.masks(frame, labels)
        if not segmenter.privileged and hand_mask is not None:
            masks[hand_label] = hand_mask
        observed = observation_from_masks(frame, masks, config.stride)
        frames.append(observed)
        seen_labels.extend(label for label in masks if label not in seen_labels)
        if estimate is None:
            hands.append(None)
            apertures.append(None)
        else:
            hands.append(np.asarray(estimate.pose7, float))
            apertures.append(float(estimate.aperture_m) if np.isfinite(estimate.aperture_m) else None)
        aperture_observed.append(estimate is not None and bool(estimate.details.get("opening_observed", True)))

    # a tracker that can follow the hand back in time (gripper_icp) fills the frames it missed before
    # finding it; those frames wait for it (at most BACKFILL_FRAMES of them), as the segmenter must
    # not take the hand's pixels for an object's
    backfill = hasattr(tracker, "track_back")
    pending = []
    for k, frame in enumerate(frames_in):
        estimate = tracker.step(frame) if stepping else estimates[k]
        if not backfill:
            take(frame, estimate)
            continue
        if estimate is None:
            pending.append(frame)
            if len(pending) > BACKFILL_FRAMES:
                take(pending.pop(0), None)
            continue
        found = tracker.track_back(pending[::-1], estimate, frame.index) if pending else []
        for held, filled in zip(pending, [None] * (len(pending) - len(found)) + found[::-1]):
            take(held, filled)
        pending = []
        take(frame, estimate)
    for held in pending:
        take(held, None)
    stamps = video.stamps_ns()
    if indices is not None:
        stamps = stamps[list(indices)]
    if not segmenter.privileged:
        transient = _transient_labels(frames, config.min_track_share)
        for frame in frames:
            _drop_labels(frame, transient)
        seen_labels = [label for label in seen_labels if label not in transient]
        return_swallowed(frames)
        return_absorbed(frames)
        # joining still pieces leaves every other track as it was, so one static pass serves both
        still = static_labels(frames)
        joined = merge_static_pieces(frames, still)
        joined |= merge_moving_pieces(frames, still)
        seen_labels = [label for label in seen_labels if label not in joined]
        if hand_label not in seen_labels:
            seen_labels.append(hand_label)
        labels = {i: label for i, label in enumerate(seen_labels, start=1)}
    hand_model = getattr(tracker, "kind", "gripper") == "gripper" or bool(getattr(tracker, "has_model", False))
    # (interpolating the unmeasured openings between measured ones was tried: a one-frame outlier then
    # spread over the frames before it and ended a pour's hold 46 frames early)
    observed = None if all(o for o, a in zip(aperture_observed, apertures) if a is not None) else aperture_observed
    return VideoObservation(frames, hands, apertures, stamps, labels,
                            privileged=bool(segmenter.privileged or tracker.privileged), hand_model=hand_model,
                            hand_kind=getattr(tracker, "kind", "gripper"), aperture_observed=observed)
