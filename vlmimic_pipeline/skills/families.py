"""Parametric trajectory families: features of a demonstrated slave-in-master motion, fitting, code.

The offline reasoner explains a manipulation by the family that fits its keypoints and writes
trajectory code (DESIGN §6) whose parameters are functions of the object properties it receives at
run time, so the same code serves objects of other sizes and placements.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

LIFT_MIN_M = 0.02          # a carried object rises at least this far above its end points
STRAIGHT_MIN = 0.85        # chord / path length of a prismatic motion
ROTATION_MAX_DEG = 15.0    # a prismatic motion barely rotates
TRAJECTORY_POSES = 24


@dataclass(frozen=True)
class MotionFeatures:
    path_m: float
    chord_m: float
    straightness: float
    lift_m: float
    rotation_deg: float
    displacement: tuple[float, float, float]

    def as_dict(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else round(float(v), 5)) for k, v in self.__dict__.items()}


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
    return MotionFeatures(path, chord, chord / path if path > 1e-9 else 1.0, lift, rotation,
                          tuple(float(x) for x in chord_vec))


def classify_motion(features: MotionFeatures) -> str:
    if features.lift_m >= LIFT_MIN_M:
        return "lift_carry_place"
    if features.straightness >= STRAIGHT_MIN and features.rotation_deg <= ROTATION_MAX_DEG:
        return "prismatic"
    return "keypoint_replay"


def _extent_along(direction: np.ndarray, extents) -> float:
    return float(np.abs(direction) @ np.asarray(extents, dtype=float))


def fit_family(family: str, demos: list[dict]) -> dict:
    """Fit a family's parameters to demonstrations.

    Each demo: ``keypoints`` (N x 7 slave poses in the master frame), ``slave_extents``,
    ``master_extents``. Parameters are normalised by object properties where the family allows.
    """
    if family == "lift_carry_place":
        goal_xy, clearance, lift = [], [], []
        for demo in demos:
            k = np.asarray(demo["keypoints"], float)
            m, s = np.asarray(demo["master_extents"]), np.asarray(demo["slave_extents"])
            goal_xy.append(k[-1, :2] / (m[:2] / 2))
            clearance.append(k[-1, 2] - (m[2] / 2 + s[2] / 2))
            lift.append(k[:, 2].max() - max(k[0, 2], k[-1, 2]))
        return {"goal_xy_normalised": np.mean(goal_xy, axis=0).round(4).tolist(),
                "place_clearance_m": round(float(np.clip(np.mean(clearance), -0.01, 0.03)), 4),
                "lift_m": round(float(np.mean(lift)), 4)}
    if family == "prismatic":
        directions, ratios = [], []
        for demo in demos:
            k = np.asarray(demo["keypoints"], float)
            chord = k[-1, :3] - k[0, :3]
            direction = chord / max(np.linalg.norm(chord), 1e-9)
            directions.append(direction)
            ratios.append(np.linalg.norm(chord) / _extent_along(direction, demo["master_extents"]))
        direction = np.mean(directions, axis=0)
        direction /= max(np.linalg.norm(direction), 1e-9)
        return {"direction": direction.round(4).tolist(), "distance_ratio": round(float(np.mean(ratios)), 4)}
    if family == "keypoint_replay":
        # relative to the start pose: mean displacement of each keypoint across demos
        offsets = [np.asarray(d["keypoints"], float)[:, :3] - np.asarray(d["keypoints"], float)[0, :3]
                   for d in demos]
        count = min(len(o) for o in offsets)
        return {"offsets": np.mean([o[:count] for o in offsets], axis=0).round(4).tolist()}
    raise ValueError(f"unknown trajectory family {family!r}")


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

_CODE = {
    "lift_carry_place": '''
GOAL_XY_NORMALISED = {goal_xy_normalised!r}
PLACE_CLEARANCE_M = {place_clearance_m!r}
LIFT_M = {lift_m!r}


def estimate_parameters(props):
    master = props["master"]["extents"]
    slave = props["slave"]["extents"]
    start = props["slave"]["pose_in_master"]
    goal = [GOAL_XY_NORMALISED[0] * master[0] / 2, GOAL_XY_NORMALISED[1] * master[1] / 2,
            master[2] / 2 + slave[2] / 2 + PLACE_CLEARANCE_M]
    carry_z = max(start[2], goal[2]) + LIFT_M
    return {{"start": list(start[:3]), "orientation": list(start[3:7]), "goal": goal, "carry_z": carry_z}}


def generate_trajectory(params, props):
    s = params["start"]
    g = params["goal"]
    z = params["carry_z"]
    path = resample_path([s, [s[0], s[1], z], [g[0], g[1], z], g], {poses})
    return [p + list(params["orientation"]) for p in path]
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


FAMILIES: tuple[str, ...] = tuple(sorted(_CODE))


def trajectory_code(family: str, parameters: dict, poses: int = TRAJECTORY_POSES) -> str:
    """Python source of the family's trajectory code with the fitted parameters as constants."""
    return _COMMON + _CODE[family].format(poses=poses, **parameters)


def describe(family: str, parameters: dict, slave: str, master: str) -> str:
    """The semantic constraint Φ_s in words."""
    if family == "lift_carry_place":
        return (f"lift the {slave} about {parameters['lift_m'] * 100:.0f} cm clear, carry it over the "
                f"{master} and lower it until it rests on the {master}'s top, keeping its orientation")
    if family == "prismatic":
        return (f"move the {slave} straight along the {master}'s axis "
                f"{[round(x, 2) for x in parameters['direction']]} by {parameters['distance_ratio']:.0%} of the "
                f"{master}'s extent in that direction, without rotating it")
    return f"follow the demonstrated path of the {slave} relative to the {master}"


def props_for(slave_pose_in_master, slave_extents, master_extents) -> dict:
    """The ``props`` document trajectory code receives."""
    return {"slave": {"pose_in_master": [float(x) for x in slave_pose_in_master],
                      "extents": [float(x) for x in slave_extents]},
            "master": {"extents": [float(x) for x in master_extents]}}

