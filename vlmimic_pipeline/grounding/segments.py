"""Video parsing into interaction segments (paper §3.1).

Per frame, the distance between the hand's and each object's point cloud; an interaction starts
when it falls below ε (``contact_threshold_m``) and ends when it rises above; a segment whose hand
path is shorter than γ (``min_hand_path_m``) is an incidental touch and is dropped. Within it, the
gripper's opening gives the grasp frame (closed) and the release frame (open again), where the
manipulation starts and ends; a grasp lasts until the fingers open (docs/perception.md, "Segment
boundaries").
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import pandas as pd
from pydantic import BaseModel
from scipy.spatial import cKDTree

from vlmimic_pipeline.geometry import invert, pose_to_matrix, transform_points
from vlmimic_pipeline.grounding.observation import VideoObservation
from vlmimic_pipeline.grounding.task import box_of
from vlmimic_pipeline.perception.pointcloud import project
from vlmimic_pipeline.perception.segmentation import HAND_LABELS


class SegmentConfig(BaseModel):
    contact_threshold_m: float = 0.012      # ε
    min_hand_path_m: float = 0.05           # γ
    # a touch (the fingers do not close on the object) shorter than γ is still an interaction when it
    # moved the object this far (a press, a push) or when the video ends in it (a reach to a target)
    touch_moved_m: float = 0.005
    min_contact_frames: int = 2             # shorter dips below ε are noise
    max_gap_frames: int = 2                 # brief losses of contact (occlusion) are bridged
    min_visible_fraction: float = 0.3       # below this share of its best view, an object's distance is unknown
    min_seen_frames: int = 2                # a track seen in fewer frames is a flicker of the segmentation


def cloud_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Smallest distance between two point clouds (nan when either is empty)."""
    if len(a) == 0 or len(b) == 0:
        return float("nan")
    small, large = (a, b) if len(a) < len(b) else (b, a)
    distances, _ = cKDTree(large).query(small, k=1)
    return float(distances.min())


def find_markers(distances: np.ndarray, eps: float, min_frames: int = 1, max_gap: int = 0) -> list[tuple[int, int]]:
    """(t_i, t_e) pairs: first frame below ε and last frame before it rises above ε again."""
    d = pd.Series(np.asarray(distances, dtype=float)).ffill().bfill().to_numpy()
    below = d < eps
    runs, start = [], None
    for i, flag in enumerate(below):
        if flag and start is None:
            start = i
        elif not flag and start is not None:
            runs.append([start, i - 1])
            start = None
    if start is not None:
        runs.append([start, len(below) - 1])
    merged: list[list[int]] = []
    for run in runs:
        if merged and run[0] - merged[-1][1] - 1 <= max_gap:
            merged[-1][1] = run[1]
        else:
            merged.append(run)
    return [(s, e) for s, e in merged if e - s + 1 >= min_frames]


def path_length(positions: np.ndarray) -> float:
    positions = np.asarray([p for p in positions if p is not None and np.all(np.isfinite(p))], float)
    if len(positions) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(positions, axis=0), axis=1).sum())


@dataclass
class SegmentsResult:
    distances: pd.DataFrame       # frame, stamp_ns, object, distance_m
    segments: pd.DataFrame        # segment, object, start_frame, end_frame, hand_path_m, kept, reason
    frames: int
    perception: str
    masks: list[np.ndarray]           # per-frame instance images (ids per `mask_labels`)
    mask_labels: dict[int, str]

    @property
    def kept(self) -> pd.DataFrame:
        return self.segments[self.segments["kept"].astype(bool)].reset_index(drop=True)


def hand_positions(observation: VideoObservation) -> list:
    """Hand positions per frame: the recorded pose, else the hand cloud's centroid."""
    out = []
    for pose, frame in zip(observation.hand_poses, observation.frames):
        if pose is not None:
            out.append(np.asarray(pose[:3], float))
        else:
            hand = frame.hand_points()
            out.append(hand.mean(axis=0) if len(hand) else None)
    return out


CLOSED_MARGIN_M = 0.002          # tolerance on "closed" / "open" for exact (recorded) openings, at most
CLOSED_SHARE = 0.1               # ... of the closing stroke: a cup's stroke is ~1 cm
NOISE_TOLERANCE = 3.0            # an estimated opening's tolerance: this many standard deviations of the hold
OPEN_WINDOW_S = 1.0              # the opening the fingers reach within this long after the hold is "open"
HOLD_GAP_FRAMES = 2              # a hold goes on through this many frames of a noisy opening above tolerance
MIN_STROKE_M = 0.005             # fingers closing by less are not a grasp: gripper_icp's estimate moves in 2 mm steps


def _known(apertures: list, start: int, end: int) -> np.ndarray | None:
    span = apertures[start:end + 1]
    if not span or any(a is None for a in span):
        return None
    return np.asarray(span, float)


def closed_opening(span: np.ndarray) -> tuple[float, float]:
    """(opening while holding, tolerance) over a contact's openings.

    The holding opening is the median of the held frames (those in the lowest third of the stroke
    above its 10th percentile), not the minimum: an estimated opening (gripper_icp) comes in ~2 mm
    steps, with outliers and drift of that size. The tolerance grows with the spread of the held
    frames (only the lowest third: a span can hold a second, wider grasp), so a noisy hold still
    counts as closed; exact (recorded) openings get `CLOSED_MARGIN_M`, or a tenth of a small stroke.
    """
    lowest = float(np.percentile(span, 10))
    stroke = float(span.max()) - lowest
    held = span[span <= lowest + stroke / 3]
    q1, q3 = np.percentile(held, [25, 75])
    spread = float(q3 - q1) / 1.349        # a standard deviation the closing and opening frames hardly move
    return float(np.median(held)), max(min(CLOSED_MARGIN_M, CLOSED_SHARE * stroke), NOISE_TOLERANCE * spread)


def hold_end(apertures: list, first: int, closed_below: float) -> int:
    """The last frame of the hold that is closed at ``first``: it goes on while the opening stays below
    ``closed_below``, through up to `HOLD_GAP_FRAMES` frames above it (or unknown)."""
    last, misses = first, 0
    for i in range(first + 1, len(apertures)):
        if apertures[i] is not None and apertures[i] <= closed_below:
            last, misses = i, 0
        else:
            misses += 1
            if misses > HOLD_GAP_FRAMES:
                break
    return last


def closing_in(apertures: list, start: int, end: int) -> tuple[int, float] | None:
    """(first closed frame, closed-below opening) if the fingers closed on something during the contact
    [start, end] (open at its start, closed later): a grasp, not a touch. None otherwise or unknown."""
    span = _known(apertures, start, end)
    if span is None:
        return None
    closed, tolerance = closed_opening(span)
    grasped = span <= closed + tolerance
    if span[0] <= closed + tolerance or not grasped.any() or span.max() - closed < MIN_STROKE_M:
        return None
    return start + int(np.argmax(grasped)), closed + tolerance


def held_contacts(markers: list[tuple[int, int]], apertures: list,
                  nearest_at: Callable[[int], bool] = lambda frame: True) -> list[tuple[int, int]]:
    """Contacts with one object (sorted), each lasting while the gripper holds it: a contact in which
    the fingers closed on it (a grasp: the object is the nearest to the hand, ``nearest_at``, when they
    have closed) goes on until they open again, and contacts it then overlaps are one. The distance
    can leave ε while the hand holds the object, with the held part hidden behind the fingers (a cup
    tilted to pour, a lid lifted by its knob); a touch with closed fingers (a press), or an object
    beside the held one (beads in a cup), does not extend."""
    out: list[tuple[int, int]] = []
    for start, end in markers:
        grasp = closing_in(apertures, start, end)
        if grasp is not None and nearest_at(grasp[0]):
            end = max(end, hold_end(apertures, *grasp))
        if out and start <= out[-1][1] + 1:
            out[-1] = (out[-1][0], max(out[-1][1], end))
        else:
            out.append((start, end))
    return out


# -- the object's motion: carried with the hand, or left where it is ------------------------------
CARRY_SEPARATION_M = 0.01        # two views tell carried from left once the hand has moved the object's points this far
CARRY_RESIDUAL_M = 0.004         # ... and the better of the two explains the later view this closely (median)
STILL_STEP_M = 0.0015            # a hand moving less than this per frame is still (gripper_icp's noise: ~0.5 mm)
CARRY_MIN_POINTS = 15            # fewer points of the object in view tell nothing
CARRY_NEAR_M = 0.1               # only views with the hand this near the object are compared
CARRY_LOOKBACK_S = 1.0
CARRY_SAMPLE = 200


def frames_in(stamps_ns, seconds: float) -> int:
    """How many frames of a video (its mean frame rate) last ``seconds``."""
    stamps = np.asarray(stamps_ns)
    if len(stamps) < 2 or stamps[-1] <= stamps[0]:
        return 1
    return max(int(round(seconds * (len(stamps) - 1) / ((stamps[-1] - stamps[0]) / 1e9))), 1)


def _sample(points: np.ndarray) -> np.ndarray:
    return points[:: len(points) // CARRY_SAMPLE + 1]


def motion_labels(observation: VideoObservation, label: str, near: np.ndarray) -> list[tuple[str, int] | None]:
    """Per frame, ("carried" | "left", reference frame) or None: whether the object's points in view
    moved rigidly with the hand since the latest earlier view from which the hand has moved them at
    least `CARRY_SEPARATION_M`, or stayed where they were. The reference is no earlier than the frame
    the hand last stood still in, so that one motion is judged (else the start of moving away after
    a release counts as carried, with the motion that set the object down). ``near``: frames with the
    hand near the object.

    What the fingers do can be out of view (seen from behind, the palm hides them), but an object
    moves with the hand only once held and stays behind once let go."""
    stamps = np.asarray(observation.stamps_ns)
    views = {}
    for i, frame in enumerate(observation.frames):
        points = frame.points.get(label, np.zeros((0, 3)))
        if near[i] and observation.hand_poses[i] is not None and len(points) >= CARRY_MIN_POINTS:
            views[i] = (_sample(points), pose_to_matrix(observation.hand_poses[i]))
    hands = hand_positions(observation)
    out: list[tuple[str, int] | None] = [None] * len(observation.frames)
    order = sorted(views)
    for k, t in enumerate(order):
        points_t, T_t = views[t]
        still = _last_still(hands, t, 0)
        for s in reversed(order[:k]):
            if stamps[t] - stamps[s] > CARRY_LOOKBACK_S * 1e9 or s < still:
                break
            points_s, T_s = views[s]
            carried = transform_points(T_t @ invert(T_s), points_s)
            if np.median(np.linalg.norm(carried - points_s, axis=1)) < CARRY_SEPARATION_M:
                continue
            left = float(np.median(cKDTree(points_s).query(points_t, k=1)[0]))
            moved = float(np.median(cKDTree(carried).query(points_t, k=1)[0]))
            if min(left, moved) < CARRY_RESIDUAL_M and max(left, moved) > 2 * min(left, moved):
                out[t] = ("carried" if moved < left else "left", s)
            break
    return out


def _step(hands: list, frame: int) -> float:
    """How far the hand moved into ``frame`` (0 when unknown)."""
    a, b = (hands[frame - 1], hands[frame]) if frame > 0 else (None, None)
    return 0.0 if a is None or b is None else float(np.linalg.norm(b - a))


def _last_still(hands: list, frame: int, first: int) -> int:
    """Walking back from ``frame`` to no earlier than ``first``: the first frame into which the hand did
    not move (more than `STILL_STEP_M`), where a motion that ended at ``frame`` began."""
    while frame > first and _step(hands, frame) > STILL_STEP_M:
        frame -= 1
    return frame


def carried_spans(observation: VideoObservation, label: str, near: np.ndarray) -> list[tuple[int, int, int | None]]:
    """(grasp, last frame seen carried, release) of each time the hand carried the object, from its
    motion alone: the fingers had closed when the hand stood still last before it moved the object
    (the grasp), and had opened when it stood still last before it moved away from it (the release;
    None if the object is not seen left behind). A view of it left behind that a carried one follows within
    `CARRY_LOOKBACK_S` does not end the carry (setting an object down, the hand moves on a little)."""
    labels = motion_labels(observation, label, near)
    hands = hand_positions(observation)
    lookback = frames_in(observation.stamps_ns, CARRY_LOOKBACK_S)
    spans, grasp, last_carried, left = [], None, None, None
    for t, mark in enumerate(labels):
        if left is not None and t - left > lookback:
            spans.append((grasp, last_carried, _last_still(hands, left - 1, last_carried)))
            grasp, left = None, None
        if mark is None:
            continue
        if mark[0] == "carried":
            if grasp is None:
                grasp = _last_still(hands, t - 1, max(t - lookback, 0))
            # it was held while the hand moved it: until the motion since the reference view ended
            moving = [k for k in range(mark[1] + 1, t + 1) if _step(hands, k) > STILL_STEP_M]
            last_carried, left = max(moving[-1] if moving else t, last_carried or 0), None
        elif grasp is not None and left is None and mark[1] > last_carried:
            # judged from a view after the last motion it was carried in: one from during it calls the
            # object left as it lands and the hand sinks on a little, the fingers still closed (with the
            # recorded masks, put_block_on_plate seed 1 released at frame 72, not 79)
            left = t
    if grasp is not None:
        spans.append((grasp, last_carried, None if left is None else _last_still(hands, left - 1, last_carried)))
    return spans


HIDDEN_BESIDE_M = 0.03           # a hidden carry starts and ends with the hand this near the object (openings unknown)
HIDDEN_MOVED_M = 0.02            # ... the object reappears at least this far from where it vanished
HIDDEN_MATCH_M = 0.03            # ... and this near to where the hand's motion between grasp and release took it


def hidden_carries(observation: VideoObservation, label: str, min_pixels: float) -> list[tuple[int, int, int]]:
    """(grasp, last frame carried, release) of each time the object went out of view beside the hand and
    came back into view beside it elsewhere, moved as the hand moved between standing still at its old
    place and at its new one: it was carried hidden in the hand (a block inside the fingers, seen from
    above, is not seen from grasp to release; `carried_spans` needs it in view). The grasp is where the
    hand stood still last before it left the old place, the release where it stood still last before it
    left the new one. ``min_pixels``: fewer of the object's pixels are no view of it."""
    frames, hands = observation.frames, hand_positions(observation)
    seen = [i for i, frame in enumerate(frames) if frame.pixels.get(label, 0) >= max(min_pixels, 1)
            and len(frame.points.get(label, ())) >= CARRY_MIN_POINTS]
    spans = []
    for a, b in zip(seen, seen[1:]):
        before, after = frames[a].points[label], frames[b].points[label]
        if b - a < 2 or np.linalg.norm(after.mean(axis=0) - before.mean(axis=0)) < HIDDEN_MOVED_M:
            continue
        near_before = [cloud_distance(observation.hand_cloud(t), before) < HIDDEN_BESIDE_M for t in range(a, b)]
        if not any(near_before):
            continue
        first = a + near_before.index(True)
        away = next((t for t in range(first + 1, b) if not near_before[t - a]), None)
        if away is None:
            continue
        grasp = _last_still(hands, away - 1, first)
        # the hand arrives beside the object's new place, then leaves it (measured only that far)
        near_after = (cloud_distance(observation.hand_cloud(t), after) < HIDDEN_BESIDE_M
                      for t in range(away, len(frames)))
        arrived = next((k for k, near in enumerate(near_after) if near), None)
        if arrived is None:
            continue
        leave = next((away + arrived + 1 + k for k, near in enumerate(near_after) if not near), len(frames))
        release = _last_still(hands, leave - 1, grasp)
        if hands[grasp] is None or hands[release] is None or release <= grasp:
            continue
        carried_by_hand = hands[release] - hands[grasp]
        if np.linalg.norm(after.mean(axis=0) - before.mean(axis=0) - carried_by_hand) < HIDDEN_MATCH_M:
            spans.append((grasp, release, release))
    return spans


def _observed_share(observed: list[bool] | None, start: int, end: int) -> float:
    return 1.0 if observed is None else float(np.mean(observed[start:end + 1])) if end >= start else 0.0


def with_carry(grasp: int, release: int, carry: tuple[int, int, int | None] | None, observed: list[bool] | None,
               closed: bool) -> tuple[int, int]:
    """The grasp and release frames from the openings (``closed``: they show the fingers closing in the
    contact), checked against a carry of the object (`carried_spans`) in it: the fingers close before
    the object moves with the hand and open after it last does, before the hand moves away. The
    openings' grasp stands if it comes no later than the carry's and the opening was measured in at
    least half the frames between (else they may be the last value seen before the fingers went behind
    the palm); their release if it is measured and falls between the last carried frame and the
    carry's release."""
    if carry is None:
        return grasp, release
    carry_grasp, last_carried, carry_release = carry
    if not (closed and grasp <= carry_grasp and _observed_share(observed, grasp, carry_grasp) >= 0.5):
        grasp = carry_grasp
    if carry_release is not None and not (last_carried <= release <= carry_release
                                          and (observed is None or observed[release])):
        release = carry_release
    return grasp, release


def absorb_touches(contacts: list[tuple[int, int]], grasped: Callable[[int, int], bool],
                   max_gap: int) -> list[tuple[int, int]]:
    """Contacts with one object (sorted) with each touch that is not a grasp joined to a grasp that
    follows it within ``max_gap`` frames: the open fingers reaching round an object graze it first
    (stack_blocks seed 1: a 3-frame touch 4 frames before the grasp became a segment of its own)."""
    out: list[tuple[int, int]] = []
    for start, end in contacts:
        if out and start - out[-1][1] <= max_gap and not grasped(*out[-1]) and grasped(start, end):
            out[-1] = (out[-1][0], end)
        else:
            out.append((start, end))
    return out


@dataclass
class HiddenContact:
    """A contact with an object that went out of view while the hand touched it (behind the fingers,
    down in a drawer, a drawer pushed shut). It goes on while the object stays out of view, until the
    fingers open on it (by `MIN_STROKE_M` from their narrowest since): from then on the object is where
    they let go of it, and its distance is the hand's from there. An object does not follow a hand
    that let go of it; without this a block set down in a drawer, never well in view again, was in
    contact to the end of the video and swallowed the drawer's push (tidy_blocks_into_drawer seed 1),
    and so did a drawer pushed shut (sort_blocks seed 3: the second block's pick and place)."""
    narrowest: float = float("inf")
    let_go_at: np.ndarray | None = None

    def distance(self, aperture: float | None, hand_at: np.ndarray | None) -> float:
        """The hand's distance from where it let go; nan while it holds on, or when unknown."""
        if aperture is not None and hand_at is not None and self.let_go_at is None:
            self.narrowest = min(self.narrowest, aperture)
            if aperture >= self.narrowest + MIN_STROKE_M:
                self.let_go_at = hand_at
        if self.let_go_at is None or hand_at is None:
            return float("nan")
        return float(np.linalg.norm(hand_at - self.let_go_at))


VOXEL_M = 0.003                  # the remembered cloud of an object is kept at this resolution


def _thin(points: np.ndarray) -> np.ndarray:
    if len(points) == 0:
        return points
    cells = np.floor(points / VOXEL_M).astype(np.int64)
    cells -= cells.min(axis=0)
    size = cells.max(axis=0) + 1
    _, first = np.unique((cells[:, 0] * size[1] + cells[:, 1]) * size[2] + cells[:, 2], return_index=True)
    return points[np.sort(first)]


def hidden_points(remembered: np.ndarray, frame) -> np.ndarray:
    """The points of ``remembered`` (an untouched object as seen before, world frame) that ``frame``
    shows the hand in front of: they are still there, behind the fingers reaching for them. Those in
    view of anything else are not kept (another object in front may have moved it: a drawer pushed
    shut carries what is inside). Without a camera on the frame, or a hand in it, none."""
    if len(remembered) == 0 or frame.K is None or frame.T_world_camera is None or frame.instances is None:
        return np.zeros((0, 3))
    in_camera = transform_points(invert(frame.T_world_camera), remembered)
    ahead = in_camera[:, 2] > 1e-6
    uv = np.full((len(remembered), 2), -1, np.int64)
    uv[ahead] = np.floor(project(in_camera[ahead], frame.K)).astype(np.int64)
    height, width = frame.instances.shape
    inside = ahead & (uv[:, 0] >= 0) & (uv[:, 0] < width) & (uv[:, 1] >= 0) & (uv[:, 1] < height)
    hand = [1 + i for i, label in enumerate(frame.pixels) if label in HAND_LABELS]
    ids = np.zeros(len(remembered), np.int64)
    ids[inside] = frame.instances[uv[inside, 1], uv[inside, 0]]
    return remembered[inside & np.isin(ids, hand)]


TOUCH_SETTLE_M = 0.0015         # a touch has arrived once the distance is this close to its smallest
TOUCH_STILL_M = 0.005           # in a touch the opening stays within this (a grasp or release moves it cm)
TOUCH_APART_S = 0.5             # a touch this close to a grasp of the same object belongs to that grasp
TOUCH_MIN_S = 0.3               # a touch shorter than γ is a deed of its own only if it lasts this long


def touch_frame(distances: np.ndarray, start: int, end: int) -> int:
    """The frame at which a touch arrives: the first of the contact [start, end] at which the hand is
    within `TOUCH_SETTLE_M` of its closest to the object. It plays the grasp frame's part: the hand's
    pose there, in the object's frame, is where the fingers have to go; before it they approach."""
    span = pd.Series(np.asarray(distances[start:end + 1], float)).ffill().bfill().to_numpy()
    if not np.isfinite(span).any():
        return start
    return start + int(np.argmax(span <= np.nanmin(span) + TOUCH_SETTLE_M))


def object_shift(observation: VideoObservation, label: str, start: int, end: int, min_pixels: float) -> float:
    """How far the object's box centre moved from the last frame before the contact [start, end] in
    which it shows at least ``min_pixels`` to the first such after it (nan when there is none on a side):
    a mostly hidden object's box would move with what hides it."""
    def centre(frames) -> np.ndarray | None:
        for i in frames:
            frame = observation.frames[i]
            if frame.pixels.get(label, 0) >= min_pixels and len(frame.points.get(label, ())):
                return np.mean(box_of(frame.points[label]), axis=0)
        return None

    before = centre(range(start - 1, -1, -1))
    after = centre(range(end + 1, len(observation.frames)))
    return float("nan") if before is None or after is None else float(np.linalg.norm(after - before))


def grasp_frame(apertures: list, start: int, end: int) -> int:
    """First frame of a contact at which the gripper has closed (opening near its holding value).

    Manipulation starts there: before it the hand is still closing in on the object. Without an
    opening channel, the contact's first frame.
    """
    span = _known(apertures, start, end)
    if span is None:
        return start
    closed, tolerance = closed_opening(span)
    return start + int(np.argmax(span <= closed + tolerance))


def release_frame(apertures: list, stamps_ns, start: int, end: int) -> int:
    """The frame at which the gripper has let go of the object: the first after the end of the hold that
    began at the contact's grasp frame at which the opening is back within tolerance of the open value
    (the opening it reaches within `OPEN_WINDOW_S` of the hold's end). The manipulation ends there, as
    the ground truth's does (docs/perception.md, "Segment boundaries"). Without an opening channel,
    the contact's last frame; if the fingers do not open again, the hold's last frame.
    """
    span = _known(apertures, start, end)
    if span is None:
        return end
    closed, tolerance = closed_opening(span)        # over the whole contact: its stroke needs the approach
    grasp = start + int(np.argmax(span <= closed + tolerance))
    held = min(hold_end(apertures, grasp, closed + tolerance), end)     # held_contacts ran the contact on
    stamps = np.asarray(stamps_ns)
    after = [i for i in range(held + 1, len(apertures))
             if apertures[i] is not None and stamps[i] - stamps[held] <= OPEN_WINDOW_S * 1e9]
    opening = np.asarray([apertures[i] for i in after], float)
    if not after or np.percentile(opening, 80) <= closed + 2 * tolerance:
        return held
    return after[int(np.argmax(opening >= np.percentile(opening, 80) - tolerance))]


def drop_touches_beside_grasps(table: pd.DataFrame, stamps_ns, within_s: float = TOUCH_APART_S) -> None:
    """Unkeep (in place) a touch that ends within ``within_s`` of the start of a grasp of the same object
    or starts within it of one's end: the hand is still there, so it is that grasp's approach (fingers
    not yet closing) or its release (the object settling after the fingers let go), not a deed of its own."""
    stamps = np.asarray(stamps_ns)
    grasps = table[table["kept"].astype(bool) & ~table["touch"].astype(bool)]
    for i, row in table[table["kept"].astype(bool) & table["touch"].astype(bool)].iterrows():
        for _, grasp in grasps[grasps["object"] == row["object"]].iterrows():
            before = 0 <= stamps[grasp["start_frame"]] - stamps[row["end_frame"]] <= within_s * 1e9
            after = 0 <= stamps[row["start_frame"]] - stamps[max(grasp["end_frame"], grasp["release_frame"])] \
                <= within_s * 1e9
            if before or after:
                table.loc[i, ["kept", "reason"]] = [False, f"a touch beside the grasp of segment frames "
                                                           f"{grasp['start_frame']}-{grasp['end_frame']}"]
                break


def drop_nested_contacts(table: pd.DataFrame) -> None:
    """Unkeep (in place) a contact whose grasp-to-release span lies inside an earlier-starting kept
    contact with another object (its markers, or up to its release, which can come after the hand
    has moved out of ε): one gripper holds one thing, so the fingers closed and opened for that other
    object (an object inside a drawer being pushed shut touches the hand too)."""
    for i, row in table.iterrows():
        for j, other in table.iterrows():
            if i == j or not other["kept"] or other["object"] == row["object"]:
                continue
            earlier = (other["start_frame"], -other["end_frame"]) < (row["start_frame"], -row["end_frame"])
            outer_end = max(other["end_frame"], other["release_frame"])
            if earlier and other["start_frame"] <= row["grasp_frame"] and row["release_frame"] <= outer_end:
                table.loc[i, ["kept", "reason"]] = [False, f"within the contact with {other['object']}"]
                break


def parse_segments(observation: VideoObservation, config: SegmentConfig) -> SegmentsResult:
    # a track seen in one frame would keep that frame's distance for the whole video, before and after
    # it (open_drawer seed 3 with gripper_icp: a 92-pixel track in frame 27 alone was in contact 0-84)
    objects = [label for label in observation.object_labels()
               if sum(f.pixels.get(label, 0) > 0 for f in observation.frames) >= config.min_seen_frames]
    best_view = {label: max(f.pixels.get(label, 0) for f in observation.frames) for label in objects}
    rows = []
    last_points = {label: np.zeros((0, 3)) for label in objects}
    remembered = {label: np.zeros((0, 3)) for label in objects}
    last_distance = {label: float("inf") for label in objects}
    last_with_hidden = {label: float("inf") for label in objects}
    out_of_view = {label: HiddenContact() for label in objects}
    hands = hand_positions(observation)
    eps = config.contact_threshold_m
    for index, (frame, stamp) in enumerate(zip(observation.frames, observation.stamps_ns)):
        hand = observation.hand_cloud(index)
        for label in objects:
            # A mostly hidden object is measured where it was last seen while untouched (objects
            # do not move by themselves); once in contact, it stays in contact until seen again or
            # until the hand lets go of it (`HiddenContact`).
            with_hidden = float("nan")
            if frame.pixels.get(label, 0) >= config.min_visible_fraction * best_view[label]:
                out_of_view[label] = HiddenContact()
                last_points[label] = frame.points[label]
                distance = cloud_distance(hand, last_points[label])
                # ... and a partly hidden one also by the parts of it last seen while untouched that
                # the hand now covers (a knob under the closing fingers); once it has been touched
                # it may have moved, so only what is seen is remembered again
                covered = hidden_points(remembered[label], frame)
                with_hidden = min(distance, cloud_distance(hand, covered))
                if np.isfinite(with_hidden):
                    untouched = last_with_hidden[label] >= eps and with_hidden >= eps
                    if untouched or last_with_hidden[label] < eps <= with_hidden:
                        # one view needs no thinning; the covered parts would pile up over frames
                        remembered[label] = (_thin(np.vstack([frame.points[label], covered]))
                                             if untouched and len(covered) else frame.points[label])
                    last_with_hidden[label] = with_hidden
            elif last_distance[label] < eps or out_of_view[label].let_go_at is not None:
                distance = out_of_view[label].distance(observation.apertures[index], hands[index])
            else:
                distance = cloud_distance(hand, last_points[label])
            if np.isfinite(distance):
                last_distance[label] = distance
            rows.append((frame.index, int(stamp), label, distance, with_hidden))
    distances = pd.DataFrame(rows, columns=["frame", "stamp_ns", "object", "distance_m", "with_hidden_m"])
    nearest = (distances.assign(d=distances[["distance_m", "with_hidden_m"]].min(axis=1))
               .pivot_table(index="frame", columns="object", values="d").fillna(np.inf).idxmin(axis=1))
    lookback = frames_in(observation.stamps_ns, CARRY_LOOKBACK_S)
    segments = []
    for label in objects:

        def nearest_at(index: int, label=label) -> bool:
            return nearest.get(observation.frames[index].index) == label

        rows_of = distances["object"] == label
        d = distances.loc[rows_of, "distance_m"].to_numpy(copy=True)
        markers = find_markers(d, eps, config.min_contact_frames, config.max_gap_frames)
        # the covered parts count only for a contact in which the fingers closed (a grasp of a part
        # hidden behind them) or which the video ends in (the hand came to rest there: a target it
        # reached, hidden behind the fingers), not the hand passing in front of an object
        hidden = distances.loc[rows_of, "with_hidden_m"].fillna(distances.loc[rows_of, "distance_m"]).to_numpy()
        grasps = []
        for start, end in find_markers(hidden, eps, config.min_contact_frames, config.max_gap_frames):
            closing = closing_in(observation.apertures, start, end)
            if (closing is not None and nearest_at(closing[0])) or end == len(observation.frames) - 1:
                grasps.append((start, end))
                d[start:end + 1] = hidden[start:end + 1]
        distances.loc[rows_of, "distance_m"] = d
        # the object's motion tells a grasp the openings may not show (fingers behind the palm)
        carries = carried_spans(observation, label, ~(d >= CARRY_NEAR_M))
        carries += [h for h in hidden_carries(observation, label, config.min_visible_fraction * best_view[label])
                    if not any(g <= h[2] and h[0] <= (r if r is not None else last) for g, last, r in carries)]
        carries = sorted(c for c in carries if nearest_at(c[0]))
        carried = [(g, r if r is not None else last) for g, last, r in carries]

        def carry_in(start: int, end: int, carries=carries):
            return next((c for c in carries if start <= c[0] <= end), None)

        def grasped(start: int, end: int, carry_in=carry_in) -> bool:
            return closing_in(observation.apertures, start, end) is not None or carry_in(start, end) is not None

        contacts = held_contacts(sorted(markers + grasps + carried), observation.apertures, nearest_at)
        for start, end in absorb_touches(contacts, grasped, lookback):
            hand_path = path_length(hands[start:end + 1])
            kept = hand_path >= config.min_hand_path_m
            reason = "" if kept else f"hand path {hand_path:.3f} m < γ"
            carry = carry_in(start, end)
            # the fingers kept their opening throughout and the object never moved with the hand: it was
            # touched (pressed, pushed, reached), not held (fingers closing on it) nor let go
            span = _known(observation.apertures, start, end)
            touch = bool(span is not None and np.ptp(span) <= TOUCH_STILL_M and carry is None
                         and closing_in(observation.apertures, start, end) is None)
            lasted_s = (observation.stamps_ns[end] - observation.stamps_ns[start]) / 1e9
            if touch and not kept and lasted_s >= TOUCH_MIN_S:
                # γ drops incidental touches (a brush lasts a moment); one that moved the object or that
                # the video ends in is what the demonstration did
                shift = object_shift(observation, label, start, end,
                                     max(1.0, config.min_visible_fraction * best_view[label]))
                kept = bool(shift >= config.touch_moved_m or end == len(observation.frames) - 1)
                reason = "" if kept else reason
            release = release_frame(observation.apertures, observation.stamps_ns, start, end)
            if touch:
                grasp = touch_frame(d, start, end)     # there is no closing to wait for
            else:
                grasp, release = with_carry(grasp_frame(observation.apertures, start, end), release, carry,
                                            observation.aperture_observed,
                                            closing_in(observation.apertures, start, end) is not None)
            segments.append({"object": label, "start_frame": start, "end_frame": end, "grasp_frame": grasp,
                             "release_frame": release, "hand_path_m": hand_path, "kept": kept, "touch": touch,
                             "reason": reason})
    distances = distances.drop(columns="with_hidden_m")
    table = pd.DataFrame(segments, columns=["object", "start_frame", "end_frame", "grasp_frame", "release_frame",
                                            "hand_path_m", "kept", "touch", "reason"])
    table = table.sort_values("start_frame").reset_index(drop=True)
    drop_touches_beside_grasps(table, observation.stamps_ns)
    drop_nested_contacts(table)
    table.insert(0, "segment", np.arange(len(table)))
    first = observation.frames[0] if observation.frames else None
    mask_labels = {i: label for i, label in enumerate(first.pixels, start=1)} if first else {}
    return SegmentsResult(distances, table, len(observation.frames), observation.perception,
                          [f.instances for f in observation.frames], mask_labels)
