"""Parametric trajectory families: features of a demonstrated slave-in-master motion, fitting, code.

The offline reasoner explains a manipulation by the family that fits its keypoints and writes
trajectory code (DESIGN §6) whose parameters are functions of the object properties it receives at
run time, so the same code serves objects of other sizes and placements.
"""

from __future__ import annotations

from dataclasses import dataclass

import math

import numpy as np
from scipy.spatial.transform import Rotation

LIFT_MIN_M = 0.02          # a carried object rises at least this far above its end points
STRAIGHT_MIN = 0.85        # chord / path length of a prismatic motion
ROTATION_MAX_DEG = 15.0    # a prismatic motion barely rotates
TRAJECTORY_POSES = 24
TILT_MIN_DEG = 30.0        # a pour tilts at least this far away from its start orientation ...
TILT_AXIS_MAX_Z = 0.5      # ... about a roughly horizontal axis, and is upright again at the end
TILT_TRAVEL_MAX_M = 0.05   # ... while staying put (a swinging door moves a long way while turned)
SCREW_MIN_DEG = 45.0       # a screw turns at least this far in total ...
SCREW_OFF_AXIS_MAX_M = 0.01  # ... while staying on its own axis
REVOLUTE_MIN_DEG = 20.0    # an arc turns at least this far ...
ARC_MIN_RADIUS_M = 0.02    # ... about a hinge this far away (closer is a screw)
ARC_RESIDUAL_MAX = 0.1     # of the radius: positions off the fitted circle
ARC_AXIS_ALIGNMENT_MIN = 0.9  # |cos| between the circle's normal and the rotation axis
RETURN_MAX = 0.25          # an out-and-back motion ends within this fraction of its excursion from the start
LINE_DEVIATION_MAX = 0.2   # ... and stays within this fraction of it from the line out
EXCURSION_MIN_M = 0.005
PRESS_MAX_M = 0.05         # a press is a short stroke; a longer out-and-back is approach_retreat
POUR_BACK_SMOOTH = 0.75    # a pour carried there and back tilts over in steps of at most this share of
                           # its peak (a tracking flip of a symmetric object jumps the whole way at once)


@dataclass(frozen=True)
class MotionFeatures:
    path_m: float
    chord_m: float
    straightness: float
    lift_m: float
    rotation_deg: float
    displacement: tuple[float, float, float]
    # Defaults keep documents written before these existed readable (they then classify as before).
    turned_deg: float = 0.0           # cumulative rotation about the dominant rotation axis
    rotation_axis: tuple[float, float, float] = (0.0, 0.0, 0.0)
    max_step_deg: float = 0.0         # largest rotation between neighbouring keypoints
    peak_tilt_deg: float = 0.0        # largest rotation away from the start orientation
    peak_tilt_axis: tuple[float, float, float] = (0.0, 0.0, 0.0)
    tilted_travel_m: float = 0.0      # path length while turned more than 5 deg from the start
    off_axis_m: float = 0.0           # furthest position from the rotation axis through the start
    excursion_m: float = 0.0          # furthest position from the start
    line_deviation_m: float = 0.0     # furthest position from the line start -> furthest point
    arc_radius_m: float = 0.0
    arc_residual_m: float = 0.0       # off the fitted circle (in plane and out of it)
    arc_sweep_deg: float = 0.0        # about the circle normal oriented along the rotation axis
    arc_axis_alignment: float = 0.0   # |cos| between the circle normal and the rotation axis
    hinge_radius_m: float = 0.0       # start position's distance from the hinge fitted to the whole poses
    hinge_residual_m: float = 0.0     # rms of the positions off that rigid rotation
    # of the slave's up (+z) axis, which a spin about it (ill-defined for a round object) leaves alone
    up_tilt_deg: float = 0.0          # largest angle from its start direction
    up_tilt_end_deg: float = 0.0      # at the end
    up_tilt_step_deg: float = 0.0     # largest change between neighbouring keypoints

    def as_dict(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else round(float(v), 5)) for k, v in self.__dict__.items()}


def _unit(vector, fallback=(0.0, 0.0, 0.0)) -> np.ndarray:
    vector = np.asarray(vector, dtype=float)
    length = float(np.linalg.norm(vector))
    return vector / length if length > 1e-9 else np.asarray(fallback, dtype=float)


def _rotation_profile(k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Master-frame rotation vectors between neighbouring keypoints, and from the start to each."""
    if len(k) < 2:
        return np.zeros((0, 3)), np.zeros((len(k), 3))
    rotations = Rotation.from_quat(k[:, 3:7])
    return (rotations[1:] * rotations[:-1].inv()).as_rotvec(), (rotations * rotations[0].inv()).as_rotvec()


def _plane_normal(positions: np.ndarray, rotation_axis: np.ndarray) -> np.ndarray:
    """Normal of the plane of motion: from the positions when they span a plane, else the rotation axis."""
    normal = rotation_axis
    if len(positions) >= 3:
        singular, vt = np.linalg.svd(positions - positions.mean(axis=0))[1:]
        if singular[1] > 1e-4 and singular[1] > 5 * singular[2]:
            normal = vt[2]
    if np.linalg.norm(normal) < 1e-9:
        normal = np.array([0.0, 0.0, 1.0])
    if float(normal @ rotation_axis) < 0:          # turn the same way as the orientation
        normal = -normal
    return _unit(normal)


def _fit_arc(positions: np.ndarray, normal: np.ndarray) -> tuple[np.ndarray, float, float, float]:
    """Circle in the plane normal to ``normal``: (centre, radius, max residual, signed sweep in rad)."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = _unit(np.cross(normal, helper))
    v = np.cross(normal, u)
    relative = positions - positions[0]
    x, y, height = relative @ u, relative @ v, relative @ normal
    if len(positions) < 3:
        return positions[0].copy(), 0.0, 0.0, 0.0
    # algebraic (Kasa) fit: x^2 + y^2 = 2 a x + 2 b y + c
    system = np.stack([2 * x, 2 * y, np.ones_like(x)], axis=1)
    (a, b, c), *_ = np.linalg.lstsq(system, x * x + y * y, rcond=None)
    radius = float(np.sqrt(max(c + a * a + b * b, 0.0)))
    if not np.isfinite(radius) or radius > 1e3:
        return positions[0].copy(), 0.0, float("inf"), 0.0
    residual = max(float(np.abs(np.hypot(x - a, y - b) - radius).max()), float(np.ptp(height)))
    angles = np.unwrap(np.arctan2(y - b, x - a))
    centre = positions[0] + a * u + b * v + float(height.mean()) * normal
    return centre, radius, residual, float(angles[-1] - angles[0])


def fit_hinge(keypoints) -> tuple[np.ndarray, np.ndarray, float, float, float]:
    """The fixed axis a rigid motion turns about, from whole poses: (point on the axis nearest the start
    position, unit axis, turned angle in rad, start radius, rms position residual), all in the keypoints'
    frame. Each pose k satisfies p_k = c + R_k (p_0 - c) for a hinge through c (R_k: the turn since the
    start), so c is a least-squares solve; unlike a circle through the positions alone, it holds when the
    tracked centre wobbles out of the arc's plane (a thin part seen edge-on as it turns)."""
    k = np.asarray(keypoints, dtype=float)
    step_rotations, _ = _rotation_profile(k)
    axis = _unit(step_rotations.sum(axis=0)) if len(step_rotations) else np.zeros(3)
    if len(k) < 3 or np.linalg.norm(axis) < 1e-9:
        return k[0, :3].copy(), axis, 0.0, 0.0, float("inf")
    angle = float((step_rotations @ axis).sum())
    rotations = Rotation.from_quat(k[:, 3:7])
    turns = (rotations * rotations[0].inv()).as_matrix()
    system = np.concatenate([np.eye(3) - turn for turn in turns])
    target = np.concatenate([position - turn @ k[0, :3] for turn, position in zip(turns, k[:, :3])])
    centre = np.linalg.lstsq(system, target, rcond=None)[0]
    centre = centre - float((centre - k[0, :3]) @ axis) * axis       # the axis point level with the start
    predicted = centre + (turns @ (k[0, :3] - centre)[:, None])[:, :, 0]
    residual = float(np.sqrt(np.mean(np.sum((predicted - k[:, :3]) ** 2, axis=1))))
    return centre, axis, angle, float(np.linalg.norm(k[0, :3] - centre)), residual


def motion_features(keypoints) -> MotionFeatures:
    """Shape of a slave-in-master keypoint sequence (N x 7)."""
    k = np.asarray(keypoints, dtype=float)
    steps = np.linalg.norm(np.diff(k[:, :3], axis=0), axis=1)
    path = float(steps.sum())
    chord_vec = k[-1, :3] - k[0, :3]
    chord = float(np.linalg.norm(chord_vec))
    lift = float(k[:, 2].max() - max(k[0, 2], k[-1, 2]))
    rotation = float(np.degrees(np.linalg.norm(
        (Rotation.from_quat(k[0, 3:7]).inv() * Rotation.from_quat(k[-1, 3:7])).as_rotvec())))

    positions = k[:, :3]
    step_rotations, from_start = _rotation_profile(k)
    axis = _unit(step_rotations.sum(axis=0))
    turned = float(np.degrees((step_rotations @ axis).sum())) if len(step_rotations) else 0.0
    tilt = np.linalg.norm(from_start, axis=1)
    peak = int(np.argmax(tilt))
    tilted = tilt >= np.radians(5.0)
    tilted_travel = float(steps[tilted[1:] & tilted[:-1]].sum()) if len(steps) else 0.0
    relative = positions - positions[0]
    along = relative @ axis
    off_axis = float(np.linalg.norm(relative - along[:, None] * axis, axis=1).max())
    distances = np.linalg.norm(relative, axis=1)
    excursion = float(distances.max())
    out_line = _unit(relative[int(np.argmax(distances))])
    line_deviation = float(np.linalg.norm(relative - (relative @ out_line)[:, None] * out_line, axis=1).max())
    normal = _plane_normal(positions, axis)
    _, radius, residual, sweep = _fit_arc(positions, normal)
    _, _, _, hinge_radius, hinge_residual = fit_hinge(k)
    up = _up_tilts(k)
    return MotionFeatures(path, chord, chord / path if path > 1e-9 else 1.0, lift, rotation,
                          tuple(float(x) for x in chord_vec),
                          turned, tuple(float(x) for x in axis.round(5)),
                          float(np.degrees(np.linalg.norm(step_rotations, axis=1).max())) if len(step_rotations) else 0.0,
                          float(np.degrees(tilt[peak])), tuple(float(x) for x in _unit(from_start[peak]).round(5)),
                          tilted_travel, off_axis, excursion, line_deviation,
                          radius, residual if np.isfinite(residual) else 1e3, float(np.degrees(sweep)),
                          abs(float(normal @ axis)), hinge_radius,
                          hinge_residual if np.isfinite(hinge_residual) else 1e3, float(up.max()), float(up[-1]),
                          float(np.abs(np.diff(up)).max()) if len(up) > 1 else 0.0)


def _up_tilts(k: np.ndarray) -> np.ndarray:
    """Degrees between the slave's up axis at each keypoint and at the start."""
    up = Rotation.from_quat(k[:, 3:7]).as_matrix()[:, :, 2]
    return np.degrees(np.arccos(np.clip(up @ up[0], -1.0, 1.0)))


def _is_tilt_pour(f: MotionFeatures) -> bool:
    return (f.peak_tilt_deg >= TILT_MIN_DEG and f.rotation_deg <= ROTATION_MAX_DEG
            and abs(float(np.asarray(f.peak_tilt_axis)[2])) <= TILT_AXIS_MAX_Z
            and f.turned_deg < f.peak_tilt_deg / 2             # went there and back, not round
            and f.max_step_deg <= 0.6 * f.peak_tilt_deg        # smooth, not a pose-tracking flip
            and f.tilted_travel_m <= TILT_TRAVEL_MAX_M)


def _is_pour_back(f: MotionFeatures) -> bool:
    """Tilted over and upright again, smoothly, and set down near where it started (a lifted pour)."""
    return (f.up_tilt_deg >= TILT_MIN_DEG and f.up_tilt_end_deg <= ROTATION_MAX_DEG
            and f.up_tilt_step_deg <= POUR_BACK_SMOOTH * f.up_tilt_deg
            and f.excursion_m >= EXCURSION_MIN_M and f.chord_m <= RETURN_MAX * f.excursion_m)


def _is_screw(f: MotionFeatures) -> bool:
    return f.turned_deg >= SCREW_MIN_DEG and f.off_axis_m <= SCREW_OFF_AXIS_MAX_M


def _is_revolute(f: MotionFeatures) -> bool:
    if f.turned_deg < REVOLUTE_MIN_DEG:
        return False
    arc = (f.arc_radius_m >= ARC_MIN_RADIUS_M and f.arc_residual_m <= ARC_RESIDUAL_MAX * f.arc_radius_m
           and f.arc_axis_alignment >= ARC_AXIS_ALIGNMENT_MIN
           and abs(f.arc_sweep_deg - f.turned_deg) <= 0.25 * f.turned_deg + 5.0)
    # or the whole poses fit one rigid turn about a fixed axis (the positions wobble, the turn is clean)
    hinge = f.hinge_radius_m >= ARC_MIN_RADIUS_M and f.hinge_residual_m <= ARC_RESIDUAL_MAX * f.hinge_radius_m
    return arc or hinge


def _is_out_and_back(f: MotionFeatures) -> bool:
    return (f.rotation_deg <= ROTATION_MAX_DEG and f.peak_tilt_deg <= ROTATION_MAX_DEG
            and f.excursion_m >= EXCURSION_MIN_M and f.chord_m <= RETURN_MAX * f.excursion_m
            and f.line_deviation_m <= LINE_DEVIATION_MAX * f.excursion_m)


def classify_motion(features: MotionFeatures) -> str:
    """First matching rule wins; the rotation-based rules need orientations that actually change, so
    position-only keypoints (identity quaternions) classify as before they existed."""
    if features.lift_m >= LIFT_MIN_M:
        # carried over to the master, tilted towards it and brought back: a pour that returns the slave
        return "tilt_pour_back" if _is_pour_back(features) else "lift_carry_place"
    # a pour that ends upright and a screw of whole turns look like straight moves by their end points
    if _is_tilt_pour(features):
        return "tilt_pour"
    if _is_screw(features):
        return "screw"
    if features.straightness >= STRAIGHT_MIN and features.rotation_deg <= ROTATION_MAX_DEG:
        return "prismatic"
    if _is_revolute(features):
        return "revolute"
    if _is_out_and_back(features):
        return "press" if features.excursion_m <= PRESS_MAX_M else "approach_retreat"
    return "keypoint_replay"


def _extent_along(direction: np.ndarray, extents) -> float:
    return float(np.abs(direction) @ np.asarray(extents, dtype=float))


PLACE_LEVELS = ("top", "support")     # where a carried slave is put down: the master's top, or what it stands on


def place_level(master_extents, place_on: str) -> float:
    """Height (master frame) of the surface a slave is put down on: the master's top, or its bottom,
    where the surface it stands on is (a lid taken off a pan goes down on the table beside it)."""
    half = float(np.asarray(master_extents, dtype=float)[2]) / 2
    return half if place_on == "top" else -half


def nearer_place_level(end_pose, slave_extents, master_extents) -> str:
    """"support" for a slave let go beside the master's footprint, nearer its bottom than its top; else
    "top" (on the master, or into it: a drawer's floor is reached from its top as before)."""
    half = np.asarray(master_extents, dtype=float) / 2
    if np.all(np.abs(np.asarray(end_pose[:2], dtype=float)) <= half[:2]):
        return "top"
    bottom = float(end_pose[2]) - float(slave_extents[2]) / 2
    return min(PLACE_LEVELS, key=lambda level: abs(bottom - place_level(master_extents, level)))


def place_clearance(end_pose, slave_extents, master_extents, place_on: str) -> float:
    """How far above the place level the slave's bottom was let go (m)."""
    return float(end_pose[2]) - float(slave_extents[2]) / 2 - place_level(master_extents, place_on)


def clip_place_clearance(clearance: float, place_on: str) -> float:
    # a slave may be pressed a little into a master's soft or uneven top, never into the support: the
    # planner would refuse the held object in the table (and a master's seen bottom is a few mm up)
    return round(float(np.clip(clearance, -0.01 if place_on == "top" else 0.0, 0.03)), 4)


def fit_family(family: str, demos: list[dict]) -> dict:
    """Fit a family's parameters to demonstrations.

    Each demo: ``keypoints`` (N x 7 slave poses in the master frame), ``slave_extents``,
    ``master_extents``. Parameters are normalised by object properties where the family allows.
    """
    if family == "lift_carry_place":
        goal_xy, lift, levels, end_yaw = [], [], [], []
        for demo in demos:
            k = np.asarray(demo["keypoints"], float)
            m, s = np.asarray(demo["master_extents"]), np.asarray(demo["slave_extents"])
            goal_xy.append(k[-1, :2] / (m[:2] / 2))
            lift.append(k[:, 2].max() - max(k[0, 2], k[-1, 2]))
            levels.append(nearer_place_level(k[-1], s, m))
            end_yaw.append(_yaw_of(k[-1, 3:7]))
        place_on = max(PLACE_LEVELS, key=levels.count)        # on the master, or beside it on its support
        clearance = [place_clearance(np.asarray(d["keypoints"], float)[-1], d["slave_extents"], d["master_extents"],
                                     place_on) for d in demos]
        return {"goal_xy_normalised": np.mean(goal_xy, axis=0).round(4).tolist(),
                "place_clearance_m": clip_place_clearance(float(np.mean(clearance)), place_on),
                "lift_m": round(float(np.mean(lift)), 4), "place_on": place_on,
                "place_yaw": _consistent_axis(end_yaw)}
    if family == "prismatic":
        directions, ratios = [], []
        for demo in demos:
            k = np.asarray(demo["keypoints"], float)
            chord = k[-1, :3] - k[0, :3]
            direction = chord / max(np.linalg.norm(chord), 1e-9)
            directions.append(direction)
            # a demo that did not move (chord 0) has no extent along its direction: ratio 0, not nan
            ratios.append(np.linalg.norm(chord) / max(_extent_along(direction, demo["master_extents"]), 1e-9))
        direction = np.mean(directions, axis=0)
        direction /= max(np.linalg.norm(direction), 1e-9)
        return {"direction": direction.round(4).tolist(), "distance_ratio": round(float(np.mean(ratios)), 4)}
    if family == "keypoint_replay":
        # relative to the start pose: mean displacement of each keypoint across demos
        offsets = [np.asarray(d["keypoints"], float)[:, :3] - np.asarray(d["keypoints"], float)[0, :3]
                   for d in demos]
        count = min(len(o) for o in offsets)
        return {"offsets": np.mean([o[:count] for o in offsets], axis=0).round(4).tolist()}
    if family in _NEW_FITS:
        return _NEW_FITS[family](demos)
    raise ValueError(f"unknown trajectory family {family!r}")


# the demonstrations' final slave axes (yaw mod 180 deg in the master frame) must agree this well
# (mean resultant length of the doubled angles, 1 = identical) to be a learned placement orientation
PLACE_YAW_AGREEMENT = 0.9


def _yaw_of(quaternion) -> float:
    x, y, z, w = (float(v) for v in quaternion)
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def _consistent_axis(yaws: list[float]) -> float | None:
    """The demonstrations' common final axis (yaw in [-90, 90) deg), or None when they do not agree: a
    slave laid along its master (a knife on a board) has one; a block set down as it came has none."""
    doubled = np.mean(np.exp(2j * np.asarray(yaws, float)))
    if len(yaws) < 2 or abs(doubled) < PLACE_YAW_AGREEMENT:
        return None
    return round(float(np.angle(doubled) / 2), 4)


def _rounded(values) -> list[float]:
    return [round(float(x), 4) for x in values]


def _slave_half_extents(quaternion, extents) -> np.ndarray:
    """Half extents of the slave's box, rotated into the master frame (its axis-aligned bound)."""
    return np.abs(Rotation.from_quat(quaternion).as_matrix()) @ (np.asarray(extents, dtype=float) / 2)


def _ray_box_entry(origin, direction, half) -> float | None:
    """Distance along a unit ray to where it enters the centred box (0 if inside), None if it misses."""
    low, high = -np.inf, np.inf
    for o, d, h in zip(origin, direction, half):
        if abs(d) < 1e-12:
            if abs(o) > h:
                return None
            continue
        near, far = sorted(((-h - o) / d, (h - o) / d))
        low, high = max(low, near), min(high, far)
    if low > high or high < 0:
        return None
    return max(float(low), 0.0)


def _spread(points: list) -> float:
    points = np.asarray(points, dtype=float)
    return float(np.linalg.norm(points - points.mean(axis=0), axis=1).mean())


def _fit_revolute(demos: list[dict]) -> dict:
    """The hinge in the master's frame (normalised by its half extents) or, when the demonstrations
    agree better there, in the slave's own frame at the start (normalised by the slave's): a part's
    hinge is fixed on the part too, and a master seen mostly hidden behind its open part (a box under
    its lid) gets a frame that turns from one video to the next, while the part's own stays put."""
    fits = {"master": ([], [], [], []), "slave": ([], [], [], [])}      # axes, hinges (m), normalised, angles
    for demo in demos:
        k = np.asarray(demo["keypoints"], float)
        step_rotations, _ = _rotation_profile(k)
        normal = _plane_normal(k[:, :3], _unit(step_rotations.sum(axis=0)))
        centre, _, _, sweep = _fit_arc(k[:, :3], normal)
        if sweep < 0:                              # express as a positive angle about the axis
            normal, sweep = -normal, -sweep
        for store, value in zip(fits["master"], (normal, centre, centre / (np.asarray(demo["master_extents"], float) / 2),
                                                 np.degrees(sweep))):
            store.append(value)
        point, axis, angle, _, _ = fit_hinge(k)
        if angle < 0:
            axis, angle = -axis, -angle
        start = Rotation.from_quat(k[0, 3:7]).inv()
        hinge = start.apply(point - k[0, :3])
        for store, value in zip(fits["slave"], (start.apply(axis), hinge,
                                                hinge / (np.asarray(demo["slave_extents"], float) / 2), np.degrees(angle))):
            store.append(value)
    frame = "slave" if _spread(fits["slave"][1]) < _spread(fits["master"][1]) else "master"
    axes, _, hinges, angles = fits[frame]
    return {"axis": _rounded(_unit(np.mean(axes, axis=0))), "hinge_normalised": _rounded(np.mean(hinges, axis=0)),
            "angle_deg": round(float(np.mean(angles)), 3), "frame": frame}


def _fit_screw(demos: list[dict]) -> dict:
    axes, angles, pitches = [], [], []
    for demo in demos:
        k = np.asarray(demo["keypoints"], float)
        step_rotations, _ = _rotation_profile(k)
        axis = _unit(step_rotations.sum(axis=0), (0.0, 0.0, 1.0))
        angle = float((step_rotations @ axis).sum())
        axes.append(axis)
        angles.append(np.degrees(angle))
        pitches.append(float((k[-1, :3] - k[0, :3]) @ axis) / max(angle / (2 * np.pi), 1e-9))
    return {"axis": _rounded(_unit(np.mean(axes, axis=0))), "angle_deg": round(float(np.mean(angles)), 3),
            "pitch_m_per_turn": round(float(np.mean(pitches)), 5)}


def _fit_tilt_pour(demos: list[dict]) -> dict:
    goal_xy, clearance, axes, angles, holds = [], [], [], [], []
    for demo in demos:
        k = np.asarray(demo["keypoints"], float)
        m, s = np.asarray(demo["master_extents"], float), np.asarray(demo["slave_extents"], float)
        _, from_start = _rotation_profile(k)
        tilt = np.linalg.norm(from_start, axis=1)
        peak = int(np.argmax(tilt))
        axes.append(_unit(from_start[peak], (1.0, 0.0, 0.0)))
        angles.append(np.degrees(tilt[peak]))
        goal_xy.append(k[peak, :2] / (m[:2] / 2))
        clearance.append(k[peak, 2] - (m[2] / 2 + s[2] / 2))
        holds.append(float(np.mean(tilt >= 0.95 * tilt[peak])))
    return {"goal_xy_normalised": _rounded(np.mean(goal_xy, axis=0)),
            "pour_clearance_m": round(float(max(np.mean(clearance), 0.0)), 4),
            "tilt_axis": _rounded(_unit(np.mean(axes, axis=0), (1.0, 0.0, 0.0))),
            "tilt_deg": round(float(np.mean(angles)), 3), "hold_fraction": round(float(np.mean(holds)), 3)}


def _out_and_back(demo: dict) -> tuple[np.ndarray, np.ndarray, int, float, np.ndarray]:
    """(positions, start, index of the furthest point, stroke length, unit direction out)."""
    k = np.asarray(demo["keypoints"], float)
    relative = k[:, :3] - k[0, :3]
    far = int(np.argmax(np.linalg.norm(relative, axis=1)))
    stroke = float(np.linalg.norm(relative[far]))
    return k, k[0], far, stroke, _unit(relative[far], (0.0, 0.0, -1.0))


def _fit_press(demos: list[dict]) -> dict:
    directions, strokes, depths = [], [], []
    for demo in demos:
        k, start, _, stroke, direction = _out_and_back(demo)
        half = np.asarray(demo["master_extents"], float) / 2 + _slave_half_extents(start[3:7], demo["slave_extents"])
        entry = _ray_box_entry(start[:3], direction, half)
        directions.append(direction)
        strokes.append(stroke)
        if entry is not None:
            depths.append(stroke - entry)
    depth = float(np.clip(np.mean(depths), 0.0, 0.03)) if depths else 0.0
    return {"direction": _rounded(_unit(np.mean(directions, axis=0))), "push_depth_m": round(depth, 4),
            "stroke_m": round(float(np.mean(strokes)), 4)}


def _fit_approach_retreat(demos: list[dict]) -> dict:
    directions, targets, strokes, retreats, holds = [], [], [], [], []
    for demo in demos:
        k, start, far, stroke, direction = _out_and_back(demo)
        target = k[far, :3]
        # normalised by the master's half extents grown by the slave's: > 1 on an axis is clear of the master
        half = np.asarray(demo["master_extents"], float) / 2 + _slave_half_extents(start[3:7], demo["slave_extents"])
        directions.append(direction)
        targets.append(target / half)
        strokes.append(stroke)
        retreats.append(float((target - k[-1, :3]) @ direction) / max(stroke, 1e-9))
        near = np.linalg.norm(k[:, :3] - target, axis=1) <= max(0.002, 0.05 * stroke)
        holds.append(float(np.mean(near)))
    return {"direction": _rounded(_unit(np.mean(directions, axis=0))),
            "target_normalised": _rounded(np.mean(targets, axis=0)), "stroke_m": round(float(np.mean(strokes)), 4),
            "retreat_ratio": round(float(np.clip(np.mean(retreats), 0.0, 2.0)), 4),
            "hold_fraction": round(float(np.mean(holds)), 3)}


def _towards_master(start_xy) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal unit vectors in the master frame: u from the slave's start towards the master's
    centre, v = z x u. A pour's spot and tilt are expressed in them, not in the master's own axes,
    which a round master (a cup, a bowl) does not define."""
    u = _unit(-np.asarray(start_xy, float)[:2], (1.0, 0.0))
    return u, np.array([-u[1], u[0]])


def _fit_tilt_pour_back(demos: list[dict]) -> dict:
    toward, side, clearance, angles, headings, holds = [], [], [], [], [], []
    for demo in demos:
        k = np.asarray(demo["keypoints"], float)
        m, s = np.asarray(demo["master_extents"], float), np.asarray(demo["slave_extents"], float)
        u, v = _towards_master(k[0, :2])
        tilts = _up_tilts(k)
        peak = int(np.argmax(tilts))
        up = Rotation.from_quat(k[peak, 3:7]).as_matrix()[:, 2]
        toward.append(float(k[peak, :2] @ u))
        side.append(float(k[peak, :2] @ v))
        clearance.append(k[peak, 2] - (m[2] / 2 + s[2] / 2))
        angles.append(tilts[peak])
        headings.append(np.arctan2(float(up[:2] @ v), float(up[:2] @ u)))
        holds.append(float(np.mean(tilts >= 0.9 * tilts[peak])))
    heading = np.degrees(np.arctan2(np.mean(np.sin(headings)), np.mean(np.cos(headings))))
    return {"toward_m": round(float(np.mean(toward)), 4), "side_m": round(float(np.mean(side)), 4),
            "pour_clearance_m": round(float(max(np.mean(clearance), 0.0)), 4),
            "tilt_deg": round(float(np.mean(angles)), 3), "tilt_heading_deg": round(float(heading), 3),
            "hold_fraction": round(float(np.mean(holds)), 3)}


_NEW_FITS = {"revolute": _fit_revolute, "screw": _fit_screw, "tilt_pour": _fit_tilt_pour, "press": _fit_press,
             "approach_retreat": _fit_approach_retreat, "tilt_pour_back": _fit_tilt_pour_back}


_COMMON = '''import numpy as np
import math


def resample_path(waypoints, count):
    points = np.array(waypoints, dtype=float)
    lengths = np.linalg.norm(np.diff(points, axis=0), axis=1)
    at = np.concatenate([[0.0], np.cumsum(lengths)])
    if at[-1] <= 0:
        return [points[0].tolist() for i in range(count)]
    targets = np.linspace(0.0, at[-1], count)
    return np.stack([np.interp(targets, at, points[:, i]) for i in range(3)], axis=1).tolist()
'''

_ORIGINAL_FAMILIES = ("lift_carry_place", "prismatic", "keypoint_replay")
_CODE = {
    "lift_carry_place": '''
GOAL_XY_NORMALISED = {goal_xy_normalised!r}
PLACE_CLEARANCE_M = {place_clearance_m!r}
LIFT_M = {lift_m!r}
PLACE_ON = {place_on!r}
PLACE_YAW = {place_yaw!r}


def estimate_parameters(props):
    master = props["master"]["extents"]
    slave = props["slave"]["extents"]
    start = props["slave"]["pose_in_master"]
    level = master[2] / 2 if PLACE_ON == "top" else -master[2] / 2
    goal = [GOAL_XY_NORMALISED[0] * master[0] / 2, GOAL_XY_NORMALISED[1] * master[1] / 2,
            level + slave[2] / 2 + PLACE_CLEARANCE_M]
    carry_z = max(start[2], goal[2]) + LIFT_M
    turn = 0.0
    if PLACE_YAW is not None:
        x, y, z, w = start[3:7]
        yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        turn = (PLACE_YAW - yaw + math.pi / 2) % math.pi - math.pi / 2
    return {{"start": list(start[:3]), "orientation": list(start[3:7]), "goal": goal, "carry_z": carry_z,
            "turn": turn}}


def turned(quaternion, angle):
    x, y, z, w = quaternion
    c = math.cos(angle / 2)
    s = math.sin(angle / 2)
    return [c * x - s * y, c * y + s * x, c * z + s * w, c * w - s * z]


def generate_trajectory(params, props):
    s = params["start"]
    g = params["goal"]
    z = params["carry_z"]
    path = resample_path([s, [s[0], s[1], z], [g[0], g[1], z], g], {poses})
    span = max(math.hypot(g[0] - s[0], g[1] - s[1]), 1e-6)
    turn = params.get("turn", 0.0)
    return [p + turned(params["orientation"], turn * min(1.0, math.hypot(p[0] - s[0], p[1] - s[1]) / span))
            for p in path]
''',
    "prismatic": '''
DIRECTION = {direction!r}
DISTANCE_RATIO = {distance_ratio!r}


def estimate_parameters(props):
    master = props["master"]["extents"]
    extent = sum(abs(d) * e for d, e in zip(DIRECTION, master))
    return {{"start": list(props["slave"]["pose_in_master"]), "distance": DISTANCE_RATIO * extent}}


def generate_trajectory(params, props):
    s = np.array(params["start"][:3])
    goal = s + np.array(DIRECTION) * params["distance"]
    path = resample_path([s.tolist(), goal.tolist()], {poses})
    return [p + list(params["start"][3:7]) for p in path]
''',
    "keypoint_replay": '''
OFFSETS = {offsets!r}


def estimate_parameters(props):
    return {{"start": list(props["slave"]["pose_in_master"])}}


def generate_trajectory(params, props):
    s = params["start"]
    path = resample_path([[s[0] + o[0], s[1] + o[1], s[2] + o[2]] for o in OFFSETS], {poses})
    return [p + list(s[3:7]) for p in path]
''',
}


# Rotations and boxes for the families that turn the slave or need the master's shape. Kept apart
# from _COMMON so the older families' code stays byte-for-byte what it was.
_SPATIAL = """

def quat_multiply(a, b):
    ax, ay, az, aw = [float(v) for v in a]
    bx, by, bz, bw = [float(v) for v in b]
    return [aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz]


def axis_angle_quat(axis, angle):
    a = np.array(axis, dtype=float)
    a = a / max(float(np.linalg.norm(a)), 1e-12)
    s = math.sin(angle / 2)
    return [float(a[0] * s), float(a[1] * s), float(a[2] * s), math.cos(angle / 2)]


def quat_matrix(q):
    x, y, z, w = np.array(q, dtype=float) / max(float(np.linalg.norm(q)), 1e-12)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def slave_half_extents(props):
    rotation = quat_matrix(props["slave"]["pose_in_master"][3:7])
    return np.abs(rotation) @ (np.array(props["slave"]["extents"], dtype=float) / 2)


def slab_interval(origin, direction, half):
    low, high = -math.inf, math.inf
    for o, d, h in zip(origin, direction, half):
        if abs(d) < 1e-12:
            if abs(o) > h:
                return None
            continue
        near, far = sorted([(-h - o) / d, (h - o) / d])
        low, high = max(low, near), min(high, far)
    if low > high:
        return None
    return [float(low), float(high)]


def ray_box_entry(origin, direction, half):
    interval = slab_interval(origin, direction, half)
    if interval is None or interval[1] < 0:
        return -1.0
    return max(interval[0], 0.0)


def segment_crosses_box(a, b, half):
    interval = slab_interval(a, np.array(b) - np.array(a), half)
    return interval is not None and interval[0] < 1.0 and interval[1] > 0.0
"""

_CODE.update({
    "revolute": """
AXIS = {axis!r}
HINGE_NORMALISED = {hinge_normalised!r}
ANGLE_DEG = {angle_deg!r}


FRAME = {frame!r}


def estimate_parameters(props):
    start = list(props["slave"]["pose_in_master"])
    if FRAME == "slave":
        # hinge and axis are fixed on the slave: carry them into the master frame by its start pose
        turn = quat_matrix(start[3:7])
        offset = [h * e / 2 for h, e in zip(HINGE_NORMALISED, props["slave"]["extents"])]
        hinge = (np.array(start[:3], dtype=float) + turn @ np.array(offset, dtype=float)).tolist()
        axis = (turn @ np.array(AXIS, dtype=float)).tolist()
    else:
        hinge = [h * e / 2 for h, e in zip(HINGE_NORMALISED, props["master"]["extents"])]
        axis = list(AXIS)
    return {{"start": start, "hinge": hinge, "axis": axis, "angle": math.radians(ANGLE_DEG)}}


def generate_trajectory(params, props):
    start = np.array(params["start"][:3], dtype=float)
    hinge = np.array(params["hinge"], dtype=float)
    out = []
    for angle in np.linspace(0.0, params["angle"], {poses}):
        turn = axis_angle_quat(params["axis"], float(angle))
        position = hinge + quat_matrix(turn) @ (start - hinge)
        out.append(position.tolist() + quat_multiply(turn, params["start"][3:7]))
    return out
""",
    "screw": """
AXIS = {axis!r}
ANGLE_DEG = {angle_deg!r}
PITCH_M_PER_TURN = {pitch_m_per_turn!r}


def estimate_parameters(props):
    return {{"start": list(props["slave"]["pose_in_master"]), "axis": list(AXIS),
            "angle": math.radians(ANGLE_DEG), "advance": PITCH_M_PER_TURN * ANGLE_DEG / 360.0}}


def generate_trajectory(params, props):
    start = np.array(params["start"][:3], dtype=float)
    axis = np.array(params["axis"], dtype=float)
    axis = axis / max(float(np.linalg.norm(axis)), 1e-12)
    out = []
    for fraction in np.linspace(0.0, 1.0, {poses}):
        turn = axis_angle_quat(axis, params["angle"] * float(fraction))
        position = start + axis * params["advance"] * float(fraction)
        out.append(position.tolist() + quat_multiply(turn, params["start"][3:7]))
    return out
""",
    "tilt_pour": """
GOAL_XY_NORMALISED = {goal_xy_normalised!r}
POUR_CLEARANCE_M = {pour_clearance_m!r}
TILT_AXIS = {tilt_axis!r}
TILT_DEG = {tilt_deg!r}
HOLD_FRACTION = {hold_fraction!r}


def estimate_parameters(props):
    master = props["master"]["extents"]
    half = slave_half_extents(props)
    start = props["slave"]["pose_in_master"]
    # tilted, the slave's box swings out to its half diagonal: keep that clear of the master's top too
    reach = max(float(half[2]) + POUR_CLEARANCE_M, float(np.linalg.norm(half)) + 0.01)
    goal = [GOAL_XY_NORMALISED[0] * master[0] / 2, GOAL_XY_NORMALISED[1] * master[1] / 2, master[2] / 2 + reach]
    return {{"start": list(start[:3]), "orientation": list(start[3:7]), "goal": goal,
            "carry_z": max(start[2], goal[2]), "tilt": math.radians(TILT_DEG)}}


def generate_trajectory(params, props):
    count = max({poses}, 8)
    hold = max(1, min(int(round(HOLD_FRACTION * count)), count // 4))
    moving = count // 2
    tilting = max(1, (count - moving - hold) // 2)
    back = count - moving - hold - tilting
    s = params["start"]
    g = params["goal"]
    z = params["carry_z"]
    q = params["orientation"]
    out = [p + list(q) for p in resample_path([s, [s[0], s[1], z], [g[0], g[1], z], g], moving)]
    tilt = params["tilt"]
    angles = ([tilt * (i + 1) / tilting for i in range(tilting)] + [tilt] * hold
              + [tilt * (1.0 - (i + 1) / back) for i in range(back)])
    for angle in angles:
        out.append(list(g) + quat_multiply(axis_angle_quat(TILT_AXIS, angle), q))
    return out
""",
    "tilt_pour_back": """
TOWARD_M = {toward_m!r}
SIDE_M = {side_m!r}
POUR_CLEARANCE_M = {pour_clearance_m!r}
TILT_DEG = {tilt_deg!r}
TILT_HEADING_DEG = {tilt_heading_deg!r}
HOLD_FRACTION = {hold_fraction!r}


def estimate_parameters(props):
    master = props["master"]["extents"]
    start = props["slave"]["pose_in_master"]
    # u: from the slave towards the master's centre, v = z x u (a round master has no axes of its own)
    u = -np.array(start[:2], dtype=float)
    u = u / float(np.linalg.norm(u)) if float(np.linalg.norm(u)) > 1e-9 else np.array([1.0, 0.0])
    v = np.array([-u[1], u[0]])
    goal_xy = TOWARD_M * u + SIDE_M * v
    goal = [float(goal_xy[0]), float(goal_xy[1]),
            master[2] / 2 + props["slave"]["extents"][2] / 2 + POUR_CLEARANCE_M]
    heading = math.radians(TILT_HEADING_DEG)
    lean = math.cos(heading) * u + math.sin(heading) * v
    # turning about z x lean swings the slave's top towards lean
    return {{"start": list(start[:3]), "orientation": list(start[3:7]), "goal": goal,
            "carry_z": max(start[2], goal[2]), "axis": [float(-lean[1]), float(lean[0]), 0.0],
            "tilt": math.radians(TILT_DEG)}}


def generate_trajectory(params, props):
    count = max({poses}, 12)
    hold = max(1, min(int(round(HOLD_FRACTION * count)), count // 4))
    going = count // 3
    coming = count // 4
    tilting = max(1, (count - going - coming - hold) // 2)
    untilting = count - going - coming - hold - tilting
    s = params["start"]
    g = params["goal"]
    z = params["carry_z"]
    q = params["orientation"]
    out = [p + list(q) for p in resample_path([s, [s[0], s[1], z], [g[0], g[1], z], g], going)]
    tilt = params["tilt"]
    angles = ([tilt * (i + 1) / tilting for i in range(tilting)] + [tilt] * hold
              + [tilt * (1.0 - (i + 1) / untilting) for i in range(untilting)])
    for angle in angles:
        out.append(list(g) + quat_multiply(axis_angle_quat(params["axis"], angle), q))
    back = resample_path([g, [g[0], g[1], z], [s[0], s[1], z], s], coming + 1)[1:]
    return out + [p + list(q) for p in back]
""",
    "press": """
DIRECTION = {direction!r}
PUSH_DEPTH_M = {push_depth_m!r}
STROKE_M = {stroke_m!r}


def estimate_parameters(props):
    start = list(props["slave"]["pose_in_master"])
    direction = np.array(DIRECTION, dtype=float)
    direction = direction / max(float(np.linalg.norm(direction)), 1e-12)
    half = np.array(props["master"]["extents"], dtype=float) / 2 + slave_half_extents(props)
    entry = ray_box_entry(np.array(start[:3], dtype=float), direction, half)
    # no contact along the line: repeat the demonstrated stroke
    travel = STROKE_M if entry < 0 else entry + PUSH_DEPTH_M
    return {{"start": start, "direction": direction.tolist(), "travel": float(travel)}}


def generate_trajectory(params, props):
    count = max({poses}, 4)
    inward = count // 2
    travel = params["travel"]
    distances = list(np.linspace(0.0, travel, inward)) + list(np.linspace(travel, 0.0, count - inward + 1)[1:])
    start = np.array(params["start"][:3], dtype=float)
    direction = np.array(params["direction"], dtype=float)
    return [(start + direction * float(t)).tolist() + list(params["start"][3:7]) for t in distances]
""",
    "approach_retreat": """
DIRECTION = {direction!r}
TARGET_NORMALISED = {target_normalised!r}
STROKE_M = {stroke_m!r}
RETREAT_RATIO = {retreat_ratio!r}
HOLD_FRACTION = {hold_fraction!r}


def estimate_parameters(props):
    start = list(props["slave"]["pose_in_master"])
    master = np.array(props["master"]["extents"], dtype=float)
    slave_half = slave_half_extents(props)
    half = master / 2 + slave_half
    direction = np.array(DIRECTION, dtype=float)
    direction = direction / max(float(np.linalg.norm(direction)), 1e-12)
    target = np.array(TARGET_NORMALISED, dtype=float) * half
    before = target - direction * STROKE_M
    transit = [start[:3]]
    if float(np.linalg.norm(np.array(start[:3]) - before)) > 1e-3:
        if segment_crosses_box(start[:3], before, half):
            # go over the master rather than through it
            over = float(half[2]) + 0.02
            transit.append([start[0], start[1], max(start[2], over)])
            transit.append([float(before[0]), float(before[1]), max(float(before[2]), over)])
        transit.append(before.tolist())
    end = target - direction * STROKE_M * RETREAT_RATIO
    return {{"start": start, "transit": transit, "before": before.tolist(), "target": target.tolist(),
            "end": end.tolist()}}


def generate_trajectory(params, props):
    count = max({poses}, 8)
    hold = max(1, min(int(round(HOLD_FRACTION * count)), count // 4))
    moving = count // 4 if len(params["transit"]) > 1 else 0
    # without a transit the start is (within 1 mm) where the straight move in begins
    points = resample_path(params["transit"], moving) if moving else [list(params["transit"][0])]
    inward = max(1, (count - len(points) - hold) // 2)
    outward = count - len(points) - hold - inward
    before = np.array(points[-1], dtype=float)
    target = np.array(params["target"], dtype=float)
    end = np.array(params["end"], dtype=float)
    points += [(before + (target - before) * (i + 1) / inward).tolist() for i in range(inward)]
    points += [target.tolist()] * hold
    points += [(target + (end - target) * (i + 1) / outward).tolist() for i in range(outward)]
    return [list(p) + list(params["start"][3:7]) for p in points]
""",
})


FAMILIES: tuple[str, ...] = tuple(sorted(_CODE))


def trajectory_code(family: str, parameters: dict, poses: int = TRAJECTORY_POSES) -> str:
    """Python source of the family's trajectory code with the fitted parameters as constants."""
    spatial = "" if family in _ORIGINAL_FAMILIES else _SPATIAL
    if family == "revolute":
        parameters = {"frame": "master", **parameters}      # fitted before the slave frame existed
    if family == "lift_carry_place":
        # fitted before support placing or placement yaws existed
        parameters = {"place_on": "top", "place_yaw": None, **parameters}
    return _COMMON + spatial + _CODE[family].format(poses=poses, **parameters)


def describe(family: str, parameters: dict, slave: str, master: str) -> str:
    """The semantic constraint Φ_s in words."""
    if family == "lift_carry_place" and parameters.get("place_on") == "support":
        return (f"lift the {slave} about {parameters['lift_m'] * 100:.0f} cm clear, carry it beside the "
                f"{master} and lower it until it rests on the surface the {master} stands on, keeping its orientation")
    if family == "lift_carry_place":
        return (f"lift the {slave} about {parameters['lift_m'] * 100:.0f} cm clear, carry it over the "
                f"{master} and lower it until it rests on the {master}'s top, "
                + ("keeping its orientation" if parameters.get("place_yaw") is None else
                   f"turning it to lie at {math.degrees(parameters['place_yaw']):.0f} deg to the {master}'s x axis"))
    if family == "prismatic":
        return (f"move the {slave} straight along the {master}'s axis "
                f"{[round(x, 2) for x in parameters['direction']]} by {parameters['distance_ratio']:.0%} of the "
                f"{master}'s extent in that direction, without rotating it")
    if family == "revolute":
        frame = slave if parameters.get("frame", "master") == "slave" else master
        return (f"swing the {slave} by {parameters['angle_deg']:.0f} deg about the hinge axis "
                f"{[round(x, 2) for x in parameters['axis']]} through the point "
                f"{[round(x, 2) for x in parameters['hinge_normalised']]} of the {frame}'s half extents, "
                f"turning it with the arc")
    if family == "screw":
        return (f"turn the {slave} {parameters['angle_deg'] / 360:.2f} turns about the axis "
                f"{[round(x, 2) for x in parameters['axis']]} (in the {master}'s frame) through its own centre, "
                f"advancing {parameters['pitch_m_per_turn'] * 1000:.1f} mm per turn along it")
    if family == "tilt_pour":
        return (f"lift the {slave} to {parameters['pour_clearance_m'] * 100:.0f} cm above the {master}, tilt it "
                f"{parameters['tilt_deg']:.0f} deg about {[round(x, 2) for x in parameters['tilt_axis']]}, hold, "
                f"and set it upright again")
    if family == "tilt_pour_back":
        return (f"lift the {slave}, carry it to {parameters['pour_clearance_m'] * 100:.0f} cm above the {master} "
                f"{-parameters['toward_m'] * 100:.0f} cm short of its centre, tilt it {parameters['tilt_deg']:.0f} deg "
                f"towards the {master}, hold, set it upright and put it back down where it stood")
    if family == "press":
        return (f"press the {slave} along {[round(x, 2) for x in parameters['direction']]} against the {master}, "
                f"{parameters['push_depth_m'] * 1000:.0f} mm past contact, then release back to where it started")
    if family == "approach_retreat":
        return (f"move the {slave} straight along {[round(x, 2) for x in parameters['direction']]} to its place "
                f"by the {master}, hold it there, and back out along the same line")
    return f"follow the demonstrated path of the {slave} relative to the {master}"


def props_for(slave_pose_in_master, slave_extents, master_extents) -> dict:
    """The ``props`` document trajectory code receives."""
    return {"slave": {"pose_in_master": [float(x) for x in slave_pose_in_master],
                      "extents": [float(x) for x in slave_extents]},
            "master": {"extents": [float(x) for x in master_extents]}}

