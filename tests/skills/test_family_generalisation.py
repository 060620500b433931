"""Learn each family from demos of one size and placement, run its code (sandboxed) on other sizes and
placements, and check the result in the master frame: valid, ending where the family says, and clear
of the master's box where it should be."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tests.skills import test_new_families as new
from tests.skills.test_families import BLOCK, CARRY_DEMO, PLATE, PULL_DEMO, arc
from vlmimic_pipeline.geometry import interpolate_poses
from vlmimic_pipeline.skills import families as f
from vlmimic_pipeline.skills.sandbox import run_trajectory_code

IDENTITY_Q = [0.0, 0.0, 0.0, 1.0]
REPLAY_DEMO = {"keypoints": arc(0.1, 90.0, count=5, turn_with_it=False), "slave_extents": BLOCK,
               "master_extents": PLATE}
LEARNED_FROM = {"lift_carry_place": CARRY_DEMO, "prismatic": PULL_DEMO, "keypoint_replay": REPLAY_DEMO,
                **new.DEMOS}


def on_table(master, slave, xy) -> list[float]:
    return [*xy, -master[2] / 2 + slave[2] / 2] + IDENTITY_Q


def yawed(pose, degrees: float) -> list[float]:
    return list(pose[:3]) + list(Rotation.from_euler("z", degrees, degrees=True).as_quat())


# (family, case id) -> (slave extents, master extents, start pose); the first of each is the demo's own set-up
CASES = {
    ("lift_carry_place", "demo"): (BLOCK, PLATE, CARRY_DEMO["keypoints"][0]),
    ("lift_carry_place", "larger_taller"): ([0.06, 0.06, 0.08], [0.30, 0.30, 0.06],
                                            on_table([0.30, 0.30, 0.06], [0.06, 0.06, 0.08], (0.25, -0.12))),
    ("lift_carry_place", "other_side"): (BLOCK, [0.40, 0.24, 0.10], on_table([0.40, 0.24, 0.10], BLOCK, (-0.30, 0.2))),
    ("prismatic", "demo"): (PULL_DEMO["slave_extents"], PULL_DEMO["master_extents"], PULL_DEMO["keypoints"][0]),
    ("prismatic", "deeper"): ([0.46, 0.30, 0.10], [0.50, 0.40, 0.20], [0.05, 0.01, 0.05] + IDENTITY_Q),
    ("prismatic", "shallower"): ([0.16, 0.30, 0.10], [0.20, 0.40, 0.20], [0.0, -0.02, -0.03] + IDENTITY_Q),
    ("keypoint_replay", "demo"): (BLOCK, PLATE, REPLAY_DEMO["keypoints"][0]),
    ("keypoint_replay", "moved"): (BLOCK, [0.5, 0.5, 0.1], [0.3, -0.2, 0.1] + IDENTITY_Q),
    ("revolute", "demo"): (new.DOOR, new.CABINET, new.DEMOS["revolute"]["keypoints"][0]),
    ("revolute", "wider_deeper"): ([0.02, 0.60, 0.50], [0.40, 0.60, 0.50],
                                   new.door_demo([0.40, 0.60, 0.50], [0.02, 0.60, 0.50])["keypoints"][0]),
    ("revolute", "smaller"): ([0.02, 0.30, 0.40], [0.25, 0.30, 0.40],
                              new.door_demo([0.25, 0.30, 0.40], [0.02, 0.30, 0.40])["keypoints"][0]),
    ("screw", "demo"): (new.LID, new.JAR, new.DEMOS["screw"]["keypoints"][0]),
    ("screw", "larger_jar"): ([0.125, 0.125, 0.03], [0.12, 0.12, 0.15], [0.0, 0.0, 0.09] + IDENTITY_Q),
    ("screw", "small_jar_lid_yawed"): ([0.065, 0.065, 0.015], [0.06, 0.06, 0.08],
                                       yawed([0.0, 0.0, 0.0475], 30.0)),
    ("tilt_pour", "demo"): (new.CUP, new.BOWL, new.DEMOS["tilt_pour"]["keypoints"][0]),
    ("tilt_pour", "larger_bowl_other_side"): ([0.08, 0.08, 0.12], [0.20, 0.20, 0.08],
                                              on_table([0.20, 0.20, 0.08], [0.08, 0.08, 0.12], (-0.2, 0.1))),
    ("tilt_pour", "small_bowl"): ([0.05, 0.05, 0.08], [0.10, 0.12, 0.05],
                                  on_table([0.10, 0.12, 0.05], [0.05, 0.05, 0.08], (0.1, -0.15))),
    ("press", "demo"): (new.FINGER, new.BUTTON, new.DEMOS["press"]["keypoints"][0]),
    ("press", "taller_button_higher_start"): ([0.03, 0.03, 0.05], [0.10, 0.10, 0.08],
                                             [0.02, -0.01, 0.04 + 0.025 + 0.06] + IDENTITY_Q),
    ("press", "flat_button_close_start"): (new.FINGER, [0.04, 0.04, 0.02], [0.0, 0.01, 0.01 + 0.02 + 0.01] + IDENTITY_Q),
    ("approach_retreat", "demo"): (new.PROBE, new.SHELF, new.DEMOS["approach_retreat"]["keypoints"][0]),
    ("approach_retreat", "larger_both"): ([0.06, 0.06, 0.06], [0.30, 0.40, 0.30], [0.45, 0.08, 0.05] + IDENTITY_Q),
    ("approach_retreat", "start_behind"): (new.PROBE, new.SHELF, [-0.25, 0.0, 0.0] + IDENTITY_Q),
}
CASE_IDS = [f"{family}-{case}" for family, case in CASES]


@lru_cache(maxsize=None)
def learned(family: str) -> tuple[dict, str]:
    parameters = f.fit_family(family, [LEARNED_FROM[family]])
    return parameters, f.trajectory_code(family, parameters)


@lru_cache(maxsize=None)
def generated(family: str, case: str) -> np.ndarray:
    slave, master, start = CASES[family, case]
    return np.asarray(run_trajectory_code(learned(family)[1], f.props_for(start, slave, master), 5.0))


def box_points(pose, extents) -> np.ndarray:
    """The slave box's 8 corners and centre in the master frame."""
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)] + [[0, 0, 0]], float)
    return Rotation.from_quat(pose[3:7]).apply(signs * np.asarray(extents) / 2) + pose[:3]


def deepest_penetration(trajectory, slave, master) -> float:
    """How far (m) any sampled point of the slave's box gets inside the master's box; <= 0 is clear."""
    half = np.asarray(master) / 2
    samples = np.concatenate([trajectory, interpolate_poses(trajectory, 6 * len(trajectory))])
    points = np.concatenate([box_points(pose, slave) for pose in samples])
    return float((half - np.abs(points)).min(axis=1).max())


def axis_angle_between(a, b, axis) -> float:
    """Signed angle (deg) from vector a to vector b about the unit axis."""
    return float(np.degrees(np.arctan2(np.cross(a, b) @ axis, a @ b)))


# ---- every family, every case: valid output that starts at the slave ----------------------------
@pytest.mark.parametrize("family, case", list(CASES), ids=CASE_IDS)
def test_generated_trajectory_is_valid_and_starts_at_the_slave(family, case):
    trajectory = generated(family, case)
    assert trajectory.ndim == 2 and trajectory.shape[1] == 7 and len(trajectory) >= 8
    assert np.isfinite(trajectory).all()
    np.testing.assert_allclose(np.linalg.norm(trajectory[:, 3:], axis=1), 1.0, atol=1e-9)
    start = CASES[family, case][2]
    np.testing.assert_allclose(trajectory[0, :3], start[:3], atol=1e-6)
    assert abs(float(np.dot(trajectory[0, 3:], start[3:7]))) == pytest.approx(1.0, abs=1e-6)


# Collision-free where the family should be (the drawer starts inside its cabinet; a press pushes in).
CLEAR_FAMILIES = ["lift_carry_place", "revolute", "screw", "tilt_pour", "approach_retreat"]


@pytest.mark.parametrize("family, case", [c for c in CASES if c[0] in CLEAR_FAMILIES],
                         ids=[i for c, i in zip(CASES, CASE_IDS) if c[0] in CLEAR_FAMILIES])
def test_generated_path_stays_out_of_the_master_box(family, case):
    slave, master, _ = CASES[family, case]
    assert deepest_penetration(generated(family, case), slave, master) <= 1e-6


# ---- where each family ends --------------------------------------------------------------------
@pytest.mark.parametrize("case", ["demo", "larger_taller", "other_side"])
def test_lift_carry_place_ends_on_top_of_the_master_at_the_scaled_spot(case):
    slave, master, _ = CASES["lift_carry_place", case]
    goal = learned("lift_carry_place")[0]["goal_xy_normalised"]
    end = generated("lift_carry_place", case)[-1, :3]
    np.testing.assert_allclose(end, [goal[0] * master[0] / 2, goal[1] * master[1] / 2, master[2] / 2 + slave[2] / 2],
                               atol=1e-9)


@pytest.mark.parametrize("case", ["demo", "deeper", "shallower"])
def test_prismatic_pulls_the_same_fraction_and_never_pushes_in(case):
    _, master, start = CASES["prismatic", case]
    trajectory = generated("prismatic", case)
    np.testing.assert_allclose(trajectory[-1, :3] - start[:3], [-0.5 * master[0], 0.0, 0.0], atol=1e-6)
    travelled = (trajectory[:, :3] - start[:3]) @ np.array([-1.0, 0.0, 0.0])
    assert (np.diff(travelled) >= -1e-12).all()


def test_keypoint_replay_replays_the_offsets_from_a_moved_start():
    trajectory = generated("keypoint_replay", "moved")
    np.testing.assert_allclose(trajectory[-1, :3] - trajectory[0, :3], [-0.1, 0.1, 0.0], atol=1e-4)


@pytest.mark.parametrize("case", ["demo", "wider_deeper", "smaller"])
def test_revolute_swings_the_demonstrated_angle_about_the_scaled_hinge(case):
    slave, master, start = CASES["revolute", case]
    parameters = learned("revolute")[0]
    axis = np.asarray(parameters["axis"])
    hinge = np.asarray(parameters["hinge_normalised"]) * np.asarray(master) / 2
    trajectory = generated("revolute", case)
    radial = trajectory[:, :3] - hinge
    radial -= (radial @ axis)[:, None] * axis
    radii = np.linalg.norm(radial, axis=1)
    np.testing.assert_allclose(radii, radii[0], atol=1e-6)                 # a circle about the moved hinge
    assert axis_angle_between(radial[0], radial[-1], axis) == pytest.approx(80.0, abs=0.01)
    turn = Rotation.from_quat(trajectory[-1, 3:]) * Rotation.from_quat(trajectory[0, 3:]).inv()
    np.testing.assert_allclose(turn.as_rotvec(), np.radians(80.0) * axis, atol=1e-4)   # turns with the arc
    # and about where the door of that cabinet would really end up (the hinge scales, the door's thickness not)
    truth = new.door_demo(master, slave)["keypoints"][-1]
    assert np.linalg.norm(trajectory[-1, :3] - truth[:3]) < 0.005


@pytest.mark.parametrize("case", ["demo", "larger_jar", "small_jar_lid_yawed"])
def test_screw_turns_one_and_a_half_turns_rising_by_the_pitch(case):
    _, _, start = CASES["screw", case]
    trajectory = generated("screw", case)
    np.testing.assert_allclose(trajectory[:, :2], np.tile(start[:2], (len(trajectory), 1)), atol=1e-9)
    assert trajectory[-1, 2] - start[2] == pytest.approx(0.003 * 1.5, abs=1e-6)
    rotations = Rotation.from_quat(trajectory[:, 3:])
    turned = (rotations[1:] * rotations[:-1].inv()).as_rotvec()
    assert np.degrees(turned[:, 2].sum()) == pytest.approx(540.0, abs=0.1)
    np.testing.assert_allclose(turned[:, :2], 0.0, atol=1e-6)


@pytest.mark.parametrize("case", ["demo", "larger_bowl_other_side", "small_bowl"])
def test_tilt_pour_tilts_above_the_scaled_spot_and_ends_upright(case):
    slave, master, start = CASES["tilt_pour", case]
    parameters = learned("tilt_pour")[0]
    trajectory = generated("tilt_pour", case)
    tilts = (Rotation.from_quat(trajectory[:, 3:]) * Rotation.from_quat(start[3:7]).inv()).as_rotvec()
    peak = int(np.argmax(np.linalg.norm(tilts, axis=1)))
    np.testing.assert_allclose(tilts[peak], np.radians(100.0) * np.array([1.0, 0.0, 0.0]), atol=1e-4)
    goal = parameters["goal_xy_normalised"]
    pour = trajectory[peak, :3]
    np.testing.assert_allclose(pour[:2], [goal[0] * master[0] / 2, goal[1] * master[1] / 2], atol=1e-9)
    assert pour[2] >= master[2] / 2 + slave[2] / 2 + parameters["pour_clearance_m"] - 1e-9
    np.testing.assert_allclose(trajectory[-1, :3], pour, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(tilts[-1]), 0.0, atol=1e-6)
    assert (np.linalg.norm(tilts, axis=1) >= np.radians(100.0) - 1e-6).sum() >= 2     # it holds the tilt


@pytest.mark.parametrize("case", ["demo", "taller_button_higher_start", "flat_button_close_start"])
def test_press_pushes_the_demonstrated_depth_past_contact_and_comes_back(case):
    slave, master, start = CASES["press", case]
    trajectory = generated("press", case)
    contact_z = master[2] / 2 + slave[2] / 2
    assert trajectory[:, 2].min() == pytest.approx(contact_z - 0.008, abs=1e-6)
    np.testing.assert_allclose(trajectory[-1], trajectory[0], atol=1e-9)
    np.testing.assert_allclose(trajectory[:, :2], np.tile(start[:2], (len(trajectory), 1)), atol=1e-9)
    assert deepest_penetration(trajectory, slave, master) == pytest.approx(0.008, abs=1e-6)


def test_press_without_contact_repeats_the_demonstrated_stroke():
    start = [0.2, 0.0, 0.07] + IDENTITY_Q                       # beside the button: the line down misses it
    trajectory = np.asarray(run_trajectory_code(learned("press")[1], f.props_for(start, new.FINGER, new.BUTTON), 5.0))
    assert start[2] - trajectory[:, 2].min() == pytest.approx(0.038, abs=1e-6)
    assert deepest_penetration(trajectory, new.FINGER, new.BUTTON) <= 0.0


@pytest.mark.parametrize("case", ["demo", "larger_both", "start_behind"])
def test_approach_retreat_goes_straight_in_to_the_scaled_target_and_back_out(case):
    slave, master, _ = CASES["approach_retreat", case]
    parameters = learned("approach_retreat")[0]
    direction = np.asarray(parameters["direction"])
    target = np.asarray(parameters["target_normalised"]) * (np.asarray(master) / 2 + np.asarray(slave) / 2)
    trajectory = generated("approach_retreat", case)
    at_target = np.linalg.norm(trajectory[:, :3] - target, axis=1) < 1e-9
    assert at_target.sum() >= 2                                                    # it gets there and holds
    reached = int(np.argmax(at_target))
    inward = np.diff(trajectory[reached - 3:reached + 1, :3], axis=0) @ direction
    assert (inward > 0).all()                                                      # moving in along the line
    before = target - direction * parameters["stroke_m"]
    np.testing.assert_allclose(trajectory[-1, :3], before, atol=1e-9)             # out along the same line
    # the last approach leg and the retreat lie on the line through the target along the direction
    on_line = trajectory[-(len(trajectory) // 2):, :3] - target
    lateral = on_line - (on_line @ direction)[:, None] * direction
    np.testing.assert_allclose(lateral, 0.0, atol=1e-9)
