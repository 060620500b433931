"""The families beyond carry/pull/replay: revolute, screw, tilt_pour, press, approach_retreat.

Synthetic demonstrations (slave poses in the master frame) for each, their classification, the
fitted parameters, the description and the generated code's shape. The demo builders are reused by
test_family_generalisation.py.
"""

from __future__ import annotations

import ast

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vlmimic_pipeline.skills import families as f
from vlmimic_pipeline.skills.sandbox import check_source

IDENTITY_Q = [0.0, 0.0, 0.0, 1.0]


def demo(keypoints, slave, master) -> dict:
    return {"keypoints": [list(map(float, k)) for k in keypoints], "slave_extents": list(slave),
            "master_extents": list(master)}


# ---- demo builders (master frame; the table is at z = -master_z / 2) ---------------------------
def door_hinge(master, door) -> np.ndarray:
    """A door across the master's +x face, hinged on its -y edge."""
    return np.array([master[0] / 2 + door[0] / 2, -master[1] / 2, 0.0])


def door_demo(master, door, angle_deg: float = 80.0, count: int = 13) -> dict:
    """The door swings outwards: about -z through the hinge, turning with the arc."""
    hinge = door_hinge(master, door)
    closed = np.array([master[0] / 2 + door[0] / 2, -master[1] / 2 + door[1] / 2, 0.0])
    keypoints = []
    for angle in np.radians(np.linspace(0.0, angle_deg, count)):
        turn = Rotation.from_rotvec([0.0, 0.0, -angle])
        keypoints.append(list(hinge + turn.apply(closed - hinge)) + list(turn.as_quat()))
    return demo(keypoints, door, master)


def lid_demo(jar, lid, turns: float = 1.5, pitch: float = 0.003, count: int = 25) -> dict:
    """Unscrew a lid resting on the jar: turn about +z, rising by the thread pitch."""
    keypoints = []
    for fraction in np.linspace(0.0, 1.0, count):
        angle = 2 * np.pi * turns * fraction
        keypoints.append([0.0, 0.0, jar[2] / 2 + lid[2] / 2 + pitch * turns * fraction]
                         + list(Rotation.from_rotvec([0.0, 0.0, angle]).as_quat()))
    return demo(keypoints, lid, jar)


def pour_demo(bowl, cup, start_xy=(0.15, 0.10), goal_xy=(0.01, -0.02), clearance: float = 0.06,
              tilt_deg: float = 100.0) -> dict:
    """Lift the cup from the table, carry it above the bowl, tilt about +x, hold, set it upright there."""
    table_z = -bowl[2] / 2 + cup[2] / 2
    pour_z = bowl[2] / 2 + cup[2] / 2 + clearance
    start = np.array([*start_xy, table_z])
    above_start = np.array([*start_xy, pour_z])
    goal = np.array([*goal_xy, pour_z])
    positions = list(np.linspace(start, above_start, 4)) + list(np.linspace(above_start, goal, 7)[1:])
    keypoints = [list(p) + IDENTITY_Q for p in positions]
    angles = list(np.linspace(0.0, tilt_deg, 6)[1:]) + [tilt_deg] * 3 + list(np.linspace(tilt_deg, 0.0, 6)[1:])
    keypoints += [list(goal) + list(Rotation.from_euler("x", a, degrees=True).as_quat()) for a in angles]
    return demo(keypoints, cup, bowl)


def pour_back_demo(bowl, cup, start_xy=(0.15, 0.10), toward: float = -0.03, clearance: float = 0.04,
                   tilt_deg: float = 115.0) -> dict:
    """Lift the cup from the table, carry it beside the bowl's centre, tilt it towards the bowl (its
    up axis leaning towards the centre), set it upright, carry it back and put it down where it stood.
    The cup spins about its own axis as a round object's tracked pose does."""
    table_z = -bowl[2] / 2 + cup[2] / 2
    pour_z = bowl[2] / 2 + cup[2] / 2 + clearance
    start = np.array([*start_xy, table_z])
    u = -start[:2] / np.linalg.norm(start[:2])
    goal = np.array([*(toward * u), pour_z])
    positions = list(np.linspace(start, [*start_xy, pour_z], 4)) + list(np.linspace([*start_xy, pour_z], goal, 5)[1:])
    keypoints = [list(p) + list(Rotation.from_euler("z", 3 * i, degrees=True).as_quat()) for i, p in enumerate(positions)]
    axis = np.array([-u[1], u[0], 0.0])              # z x u: the top swings towards the bowl
    angles = list(np.linspace(0.0, tilt_deg, 4)[1:]) + [tilt_deg] * 2 + list(np.linspace(tilt_deg, 0.0, 4)[1:])
    keypoints += [list(goal) + list((Rotation.from_rotvec(axis * np.radians(a)) * Rotation.from_euler("z", 20, degrees=True)).as_quat())
                  for a in angles]
    back = list(np.linspace(goal, [*start_xy, pour_z], 4)[1:]) + list(np.linspace([*start_xy, pour_z], start, 4)[1:])
    keypoints += [list(p) + list(Rotation.from_euler("z", 25, degrees=True).as_quat()) for p in back]
    return demo(keypoints, cup, bowl)


def press_demo(button, finger, xy=(0.0, 0.0), gap: float = 0.03, depth: float = 0.008, count: int = 8) -> dict:
    """From above the master, down until contact and ``depth`` further, then back up."""
    start = np.array([*xy, button[2] / 2 + finger[2] / 2 + gap])
    deepest = start - [0.0, 0.0, gap + depth]
    positions = list(np.linspace(start, deepest, count)) + list(np.linspace(deepest, start, count)[1:])
    return demo([list(p) + IDENTITY_Q for p in positions], finger, button)


def approach_demo(master, slave, standoff: float = 0.01, stroke: float = 0.12, y: float = 0.05,
                  z: float = 0.0, hold: int = 3, count: int = 8) -> dict:
    """Straight in along -x to ``standoff`` in front of the master's +x face, hold, straight out."""
    target = np.array([master[0] / 2 + slave[0] / 2 + standoff, y, z])
    start = target + [stroke, 0.0, 0.0]
    positions = (list(np.linspace(start, target, count)) + [target] * hold
                 + list(np.linspace(target, start, count)[1:]))
    return demo([list(p) + IDENTITY_Q for p in positions], slave, master)


CABINET = [0.30, 0.40, 0.50]
DOOR = [0.02, 0.40, 0.50]
JAR = [0.08, 0.08, 0.10]
LID = [0.085, 0.085, 0.02]
BOWL = [0.14, 0.14, 0.06]
CUP = [0.06, 0.06, 0.10]
BUTTON = [0.06, 0.06, 0.04]
FINGER = [0.02, 0.02, 0.04]
SHELF = [0.20, 0.30, 0.20]
PROBE = [0.04, 0.04, 0.04]

DEMOS = {
    "revolute": door_demo(CABINET, DOOR),
    "screw": lid_demo(JAR, LID),
    "tilt_pour": pour_demo(BOWL, CUP),
    "tilt_pour_back": pour_back_demo(BOWL, CUP),
    "press": press_demo(BUTTON, FINGER),
    "approach_retreat": approach_demo(SHELF, PROBE),
}
NEW_FAMILIES = sorted(DEMOS)


def noisy(keypoints, seed: int, position_m: float = 0.001, rotation_deg: float = 0.5) -> list[list[float]]:
    rng = np.random.default_rng(seed)
    k = np.asarray(keypoints, float)
    positions = k[:, :3] + rng.normal(0.0, position_m, (len(k), 3))
    jitter = Rotation.from_rotvec(rng.normal(0.0, np.radians(rotation_deg), (len(k), 3)))
    return np.concatenate([positions, (jitter * Rotation.from_quat(k[:, 3:7])).as_quat()], axis=1).tolist()


def positions_only(keypoints) -> list[list[float]]:
    """As the subtask stage sees a motion: hand positions with identity orientation."""
    return [list(k[:3]) + IDENTITY_Q for k in keypoints]


# ---- classification ----------------------------------------------------------------------------
@pytest.mark.parametrize("family", NEW_FAMILIES)
def test_each_new_demo_classifies_as_its_family(family):
    assert f.classify_motion(f.motion_features(DEMOS[family]["keypoints"])) == family


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("family", NEW_FAMILIES)
def test_classification_survives_tracking_noise(family, seed):
    assert f.classify_motion(f.motion_features(noisy(DEMOS[family]["keypoints"], seed))) == family


@pytest.mark.parametrize("keypoints, family", [
    (door_demo(CABINET, DOOR, angle_deg=10.0)["keypoints"], "prismatic"),     # a 10 deg nudge is still straight
    (door_demo(CABINET, DOOR, angle_deg=150.0)["keypoints"], "revolute"),
    (door_demo([0.5, 0.8, 0.5], [0.02, 0.8, 0.5])["keypoints"], "revolute"),    # a wider door, a longer arc
    (lid_demo(JAR, LID, turns=2.0)["keypoints"], "screw"),       # whole turns: the end pose equals the start's
    (press_demo(BUTTON, FINGER, gap=0.10)["keypoints"], "approach_retreat"),   # an 11 cm stroke is no press
    (approach_demo(SHELF, PROBE, stroke=0.03)["keypoints"], "press"),
])
def test_classification_boundaries(keypoints, family):
    assert f.classify_motion(f.motion_features(keypoints)) == family


def carry_with_a_flip() -> list[list[float]]:
    """A carried block whose tracked orientation flips by 90 deg mid-way (a symmetric cube)."""
    positions = [[0.15, 0.1, 0.015], [0.15, 0.1, 0.135], [0.08, 0.05, 0.135], [0.02, -0.01, 0.135],
                 [0.02, -0.01, 0.035]]
    quats = [IDENTITY_Q, IDENTITY_Q, list(Rotation.from_euler("x", 90, degrees=True).as_quat()), IDENTITY_Q,
             IDENTITY_Q]
    return [p + q for p, q in zip(positions, quats)]


def flip_in_place() -> list[list[float]]:
    quats = [IDENTITY_Q, list(Rotation.from_euler("x", 90, degrees=True).as_quat()), IDENTITY_Q]
    return [[0.0, 0.0, 0.05] + q for q in quats]


def classify_as_before(features: f.MotionFeatures) -> str:
    """The three rules there were before the new families."""
    if features.lift_m >= f.LIFT_MIN_M:
        return "lift_carry_place"
    if features.straightness >= f.STRAIGHT_MIN and features.rotation_deg <= f.ROTATION_MAX_DEG:
        return "prismatic"
    return "keypoint_replay"


@pytest.mark.parametrize("keypoints", [
    carry_with_a_flip(),                                  # carrying wins over any tilt
    flip_in_place(),                                      # a one-step flip is tracking, not a pour
    positions_only(DEMOS["revolute"]["keypoints"]),       # no turning seen: no hinge claimed
    positions_only(DEMOS["tilt_pour"]["keypoints"]),
    positions_only(DEMOS["screw"]["keypoints"]),
    lid_demo(JAR, LID, turns=0.1)["keypoints"],           # 36 deg is too little turning for a screw
], ids=["carry_with_flip", "flip_in_place", "door_positions", "pour_positions", "lid_positions", "lid_36deg"])
def test_cases_no_new_family_fits_classify_as_before(keypoints):
    features = f.motion_features(keypoints)
    assert f.classify_motion(features) == classify_as_before(features)


def test_features_written_before_the_new_fields_still_classify():
    old = {"path_m": 0.3, "chord_m": 0.29, "straightness": 0.97, "lift_m": 0.0, "rotation_deg": 2.0,
           "displacement": (-0.29, 0.0, 0.0)}
    assert f.classify_motion(f.MotionFeatures(**old)) == "prismatic"
    assert f.classify_motion(f.MotionFeatures(**{**old, "straightness": 0.5})) == "keypoint_replay"


def test_new_features_round_trip_through_as_dict():
    features = f.motion_features(DEMOS["revolute"]["keypoints"])
    rebuilt = f.MotionFeatures(**{k: tuple(v) if k == "displacement" else v for k, v in features.as_dict().items()})
    assert f.classify_motion(rebuilt) == "revolute"
    assert features.arc_radius_m == pytest.approx(0.2, abs=1e-6)
    assert features.arc_sweep_deg == pytest.approx(80.0, abs=1e-3)
    assert features.turned_deg == pytest.approx(80.0, abs=1e-3)
    np.testing.assert_allclose(features.rotation_axis, [0.0, 0.0, -1.0], atol=1e-6)


# ---- fitting -----------------------------------------------------------------------------------
def test_fit_revolute_finds_the_hinge_axis_point_and_angle():
    params = f.fit_family("revolute", [DEMOS["revolute"]])
    np.testing.assert_allclose(params["axis"], [0.0, 0.0, -1.0], atol=1e-4)
    hinge = door_hinge(CABINET, DOOR) / (np.asarray(CABINET) / 2)
    np.testing.assert_allclose(params["hinge_normalised"], hinge, atol=1e-4)
    assert params["angle_deg"] == pytest.approx(80.0, abs=1e-3)


def test_fit_revolute_under_noise_keeps_the_hinge_within_millimetres():
    params = f.fit_family("revolute", [demo(noisy(DEMOS["revolute"]["keypoints"], seed), DOOR, CABINET)
                                       for seed in range(3)])
    # the hinge may be kept in either frame: find it where the generated code swings the door about
    hinge = generated_hinge(params, DEMOS["revolute"]["keypoints"][0], DOOR, CABINET)
    assert np.linalg.norm((hinge - door_hinge(CABINET, DOOR))[:2]) < 0.005
    assert params["angle_deg"] == pytest.approx(80.0, abs=1.5)


def generated_hinge(params, start, slave, master) -> np.ndarray:
    """The hinge (master frame) the revolute code swings about, fitted to the trajectory it generates."""
    from vlmimic_pipeline.skills.sandbox import run_trajectory_code

    trajectory = run_trajectory_code(f.trajectory_code("revolute", params), f.props_for(start, slave, master))
    return f.fit_hinge(trajectory)[0]


def wobbling_lid_demo(seed: int, master_yaw_deg: float) -> dict:
    """A box lid lifted 95 deg about its back edge, its tracked centre wobbling 1.5 cm out of the arc's
    plane (a thin part seen edge-on), in a master frame turned by ``master_yaw_deg`` (a box mostly hidden
    under its lid gets another frame in every video)."""
    rng = np.random.default_rng(seed)
    lid, box = [0.24, 0.27, 0.01], [0.24, 0.27, 0.09]
    hinge, closed = np.array([-0.12, 0.0, 0.05]), np.array([0.0, 0.0, 0.05])
    frame = Rotation.from_euler("z", master_yaw_deg, degrees=True).inv()
    keypoints = []
    for angle in np.radians(np.linspace(0.0, 95.0, 10)):
        turn = Rotation.from_rotvec([0.0, -angle, 0.0])
        wobble = np.array([0.0, 0.015, 0.0]) * np.sin(3 * angle) + rng.normal(0.0, 0.002, 3)
        position = frame.apply(hinge + turn.apply(closed - hinge) + wobble)
        keypoints.append(list(position) + list((frame * turn).as_quat()))
    return demo(keypoints, lid, box)


def test_a_wobbling_tracked_centre_is_still_a_revolute_motion():
    # the circle through the positions alone misses by more than a tenth of the radius; the rigid turn
    # the whole poses make about one axis does not
    features = f.motion_features(wobbling_lid_demo(0, 0.0)["keypoints"])
    assert features.arc_residual_m > f.ARC_RESIDUAL_MAX * features.arc_radius_m
    assert features.hinge_residual_m < f.ARC_RESIDUAL_MAX * features.hinge_radius_m
    assert f.classify_motion(features) == "revolute"


def test_revolute_keeps_the_hinge_on_the_part_when_the_master_frame_turns_between_videos():
    demos = [wobbling_lid_demo(seed, yaw) for seed, yaw in enumerate((0.0, 90.0, -35.0))]
    params = f.fit_family("revolute", demos)
    assert params["frame"] == "slave"
    np.testing.assert_allclose(params["axis"], [0.0, -1.0, 0.0], atol=0.05)
    assert params["hinge_normalised"][0] == pytest.approx(-1.0, abs=0.1)          # the lid's back edge
    # in a scene whose box frame is turned yet another way, the lid still swings about its back edge
    start = wobbling_lid_demo(9, 60.0)["keypoints"][0]
    truth = Rotation.from_euler("z", 60.0, degrees=True).inv().apply([-0.12, 0.0, 0.05])
    hinge = generated_hinge(params, start, [0.24, 0.27, 0.01], [0.24, 0.27, 0.09])
    assert np.linalg.norm((hinge - truth)[:2]) < 0.01


def test_fit_screw_axis_angle_and_pitch():
    params = f.fit_family("screw", [DEMOS["screw"]])
    np.testing.assert_allclose(params["axis"], [0.0, 0.0, 1.0], atol=1e-4)
    assert params["angle_deg"] == pytest.approx(540.0, abs=1e-2)
    assert params["pitch_m_per_turn"] == pytest.approx(0.003, abs=1e-5)


def test_fit_tilt_pour_goal_clearance_and_tilt():
    params = f.fit_family("tilt_pour", [DEMOS["tilt_pour"]])
    np.testing.assert_allclose(params["goal_xy_normalised"], [0.01 / 0.07, -0.02 / 0.07], atol=1e-4)
    assert params["pour_clearance_m"] == pytest.approx(0.06)
    np.testing.assert_allclose(params["tilt_axis"], [1.0, 0.0, 0.0], atol=1e-4)
    assert params["tilt_deg"] == pytest.approx(100.0, abs=1e-3)
    assert params["hold_fraction"] == pytest.approx(round(4 / 23, 3))   # the peak and the three held poses


def test_fit_press_direction_and_depth_past_contact():
    params = f.fit_family("press", [DEMOS["press"]])
    np.testing.assert_allclose(params["direction"], [0.0, 0.0, -1.0], atol=1e-6)
    assert params["push_depth_m"] == pytest.approx(0.008)
    assert params["stroke_m"] == pytest.approx(0.038)


def test_fit_approach_retreat_target_stroke_and_hold():
    params = f.fit_family("approach_retreat", [DEMOS["approach_retreat"]])
    np.testing.assert_allclose(params["direction"], [-1.0, 0.0, 0.0], atol=1e-6)
    half = np.asarray(SHELF) / 2 + np.asarray(PROBE) / 2
    np.testing.assert_allclose(params["target_normalised"], np.array([0.13, 0.05, 0.0]) / half, atol=1e-4)
    assert params["stroke_m"] == pytest.approx(0.12)
    assert params["retreat_ratio"] == pytest.approx(1.0)
    assert params["hold_fraction"] == pytest.approx(round(4 / 18, 3))


# ---- code and words ----------------------------------------------------------------------------
@pytest.mark.parametrize("family", NEW_FAMILIES)
def test_generated_code_passes_the_sandbox_check_and_names_nothing_private(family):
    code = f.trajectory_code(family, f.fit_family(family, [DEMOS[family]]))
    check_source(code)
    names = {node.id for node in ast.walk(ast.parse(code)) if isinstance(node, ast.Name)}
    names |= {node.name for node in ast.walk(ast.parse(code)) if isinstance(node, ast.FunctionDef)}
    assert not [name for name in names if name.startswith("_")]


def test_families_lists_every_family_once():
    assert f.FAMILIES == tuple(sorted(["lift_carry_place", "prismatic", "keypoint_replay", *NEW_FAMILIES]))


@pytest.mark.parametrize("family, words", [
    ("revolute", ["swing the door by 80 deg", "[0.0, 0.0, -1.0]", "cabinet's half extents"]),
    ("screw", ["turn the door 1.50 turns", "3.0 mm per turn"]),
    ("tilt_pour", ["6 cm above the cabinet", "tilt it 100 deg about [1.0, 0.0, 0.0]", "upright again"]),
    ("press", ["[0.0, 0.0, -1.0] against the cabinet", "8 mm past contact", "release back"]),
    ("approach_retreat", ["straight along [-1.0, 0.0, 0.0]", "back out along the same line"]),
])
def test_describe_new_families(family, words):
    text = f.describe(family, f.fit_family(family, [DEMOS[family]]), "door", "cabinet")
    for word in words:
        assert word in text


def test_fit_tilt_pour_back_spot_and_tilt_are_towards_the_master():
    params = f.fit_family("tilt_pour_back", [DEMOS["tilt_pour_back"]])
    assert params["toward_m"] == pytest.approx(-0.03, abs=1e-4)
    assert params["side_m"] == pytest.approx(0.0, abs=1e-4)
    assert params["pour_clearance_m"] == pytest.approx(0.04, abs=1e-4)
    assert params["tilt_deg"] == pytest.approx(115.0, abs=1e-3)
    assert params["tilt_heading_deg"] == pytest.approx(0.0, abs=1e-3)     # straight towards the master


@pytest.mark.parametrize("start_xy", [(0.15, 0.10), (-0.12, 0.05), (0.0, -0.14)])
def test_tilt_pour_back_pours_from_the_side_it_came_from_and_puts_the_slave_back(start_xy):
    from vlmimic_pipeline.skills.sandbox import run_trajectory_code

    code = f.trajectory_code("tilt_pour_back", f.fit_family("tilt_pour_back", [DEMOS["tilt_pour_back"]]))
    start = [*start_xy, -BOWL[2] / 2 + CUP[2] / 2, *IDENTITY_Q]
    trajectory = np.asarray(run_trajectory_code(code, f.props_for(start, CUP, BOWL)))
    u = -np.asarray(start_xy) / np.linalg.norm(start_xy)
    up = Rotation.from_quat(trajectory[:, 3:7]).as_matrix()[:, :, 2]
    peak = int(np.argmax(np.degrees(np.arccos(np.clip(up[:, 2], -1, 1)))))
    np.testing.assert_allclose(trajectory[peak, :2], -0.03 * u, atol=1e-3)        # 3 cm short, on its side
    assert up[peak, :2] @ u > 0.8                                                   # leaning towards the master
    np.testing.assert_allclose(trajectory[-1, :3], start[:3], atol=1e-6)            # put back where it stood
    np.testing.assert_allclose(up[-1], [0.0, 0.0, 1.0], atol=1e-6)
    assert f.classify_motion(f.motion_features(trajectory)) == "tilt_pour_back"
