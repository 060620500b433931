"""Trajectory families: motion features, classification, fitting, and the generated code run in the
sandbox on objects of other sizes."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vlmimic_pipeline.skills import families as f
from vlmimic_pipeline.skills.sandbox import run_trajectory_code

IDENTITY_Q = [0.0, 0.0, 0.0, 1.0]


def with_identity(points) -> list[list[float]]:
    return [list(map(float, p)) + IDENTITY_Q for p in points]


def lift_carry_place(start, goal, carry_z) -> list[list[float]]:
    return with_identity([start, [start[0], start[1], carry_z], [goal[0], goal[1], carry_z], goal])


def straight(start, end, count: int = 10) -> list[list[float]]:
    return with_identity(np.linspace(start, end, count))


def arc(radius: float, sweep_deg: float, count: int = 13, turn_with_it: bool = True) -> list[list[float]]:
    """Points on a horizontal circle about the origin; the orientation follows the sweep if asked."""
    angles = np.radians(np.linspace(0.0, sweep_deg, count))
    out = []
    for a in angles:
        quat = Rotation.from_euler("z", a).as_quat().tolist() if turn_with_it else IDENTITY_Q
        out.append([radius * np.cos(a), radius * np.sin(a), 0.05] + quat)
    return out


# A block on the table next to a plate, carried 10 cm up and placed on the plate's centre-ish.
PLATE = [0.20, 0.20, 0.02]
BLOCK = [0.05, 0.05, 0.05]
BLOCK_ON_TABLE_Z = -PLATE[2] / 2 + BLOCK[2] / 2            # 0.015 in the plate frame
BLOCK_ON_PLATE_Z = PLATE[2] / 2 + BLOCK[2] / 2             # 0.035
CARRY_DEMO = {"keypoints": lift_carry_place([0.15, 0.10, BLOCK_ON_TABLE_Z], [0.02, -0.01, BLOCK_ON_PLATE_Z], 0.135),
              "slave_extents": BLOCK, "master_extents": PLATE}
# A drawer pulled 0.15 m out of a 0.30 m deep cabinet along the cabinet's -x.
CABINET = [0.30, 0.40, 0.20]
PULL_DEMO = {"keypoints": straight([0.0, 0.0, 0.05], [-0.15, 0.0, 0.05]), "slave_extents": [0.26, 0.30, 0.10],
             "master_extents": CABINET}


# ---- features and classification ---------------------------------------------------------------
def test_motion_features_of_a_straight_pull():
    features = f.motion_features(PULL_DEMO["keypoints"])
    assert features.path_m == pytest.approx(0.15)
    assert features.chord_m == pytest.approx(0.15)
    assert features.straightness == pytest.approx(1.0)
    assert features.lift_m == pytest.approx(0.0)
    assert features.rotation_deg == pytest.approx(0.0)
    assert features.displacement == pytest.approx((-0.15, 0.0, 0.0))


def test_motion_features_of_lift_carry_place():
    features = f.motion_features(CARRY_DEMO["keypoints"])
    horizontal = np.hypot(0.13, 0.11)
    assert features.path_m == pytest.approx(0.12 + horizontal + 0.10)
    assert features.chord_m == pytest.approx(np.linalg.norm([-0.13, -0.11, 0.02]))
    assert features.lift_m == pytest.approx(0.10)        # above the higher end point
    assert features.displacement == pytest.approx((-0.13, -0.11, 0.02))


def test_motion_features_of_a_quarter_arc():
    features = f.motion_features(arc(0.1, 90.0))
    assert features.chord_m == pytest.approx(0.1 * np.sqrt(2))
    assert features.path_m == pytest.approx(0.1 * np.pi / 2, rel=2e-3)     # 12 chords of the arc
    assert features.rotation_deg == pytest.approx(90.0)


def test_motion_features_of_a_single_pose_are_degenerate_not_nan():
    features = f.motion_features(with_identity([[0.1, 0.2, 0.3]]))
    assert (features.path_m, features.chord_m, features.straightness, features.lift_m) == (0.0, 0.0, 1.0, 0.0)


def test_motion_features_as_dict_round_trips():
    features = f.motion_features(CARRY_DEMO["keypoints"])
    doc = features.as_dict()
    assert isinstance(doc["displacement"], list)
    rebuilt = f.MotionFeatures(**{k: tuple(v) if k == "displacement" else v for k, v in doc.items()})
    assert f.classify_motion(rebuilt) == "lift_carry_place"
    assert rebuilt.lift_m == pytest.approx(features.lift_m, abs=1e-5)


@pytest.mark.parametrize("keypoints, family", [
    (CARRY_DEMO["keypoints"], "lift_carry_place"),
    (lift_carry_place([0.1, 0.0, 0.0], [0.0, 0.0, 0.0], 0.019), "keypoint_replay"),  # a 1.9 cm hop is no lift
    (lift_carry_place([0.1, 0.0, 0.0], [0.0, 0.0, 0.0], 0.021), "lift_carry_place"),  # 2.1 cm is
    (PULL_DEMO["keypoints"], "prismatic"),
    (straight([0.0, 0.0, 0.0], [0.0, 0.2, -0.01]), "prismatic"),
    (arc(0.1, 90.0, turn_with_it=True), "revolute"),              # an arc whose orientation turns with it
    (arc(0.1, 180.0, turn_with_it=False), "keypoint_replay"),     # no turn but a chord of 0.64 of the path
    (arc(0.1, 20.0, turn_with_it=False), "prismatic"),            # a slight curve still counts as straight
])
def test_classify_motion(keypoints, family):
    assert f.classify_motion(f.motion_features(keypoints)) == family


# ---- fitting -----------------------------------------------------------------------------------
def test_fit_lift_carry_place_normalises_by_the_master():
    params = f.fit_family("lift_carry_place", [CARRY_DEMO])
    assert params["goal_xy_normalised"] == pytest.approx([0.2, -0.1])
    assert params["place_clearance_m"] == pytest.approx(0.0, abs=1e-9)
    assert params["lift_m"] == pytest.approx(0.10)


def test_fit_lift_carry_place_averages_demos_and_clips_the_clearance():
    high = {**CARRY_DEMO, "keypoints": lift_carry_place([0.15, 0.1, 0.015], [-0.02, 0.01, 0.135], 0.2)}
    params = f.fit_family("lift_carry_place", [CARRY_DEMO, high])
    assert params["goal_xy_normalised"] == pytest.approx([0.0, 0.0])
    # clearances 0.0 and 0.10 average to 0.05, clipped to the 0.03 limit
    assert params["place_clearance_m"] == pytest.approx(0.03)
    assert params["lift_m"] == pytest.approx((0.10 + 0.065) / 2)


def test_fit_prismatic_direction_and_distance_ratio():
    params = f.fit_family("prismatic", [PULL_DEMO])
    assert params["direction"] == pytest.approx([-1.0, 0.0, 0.0])
    assert params["distance_ratio"] == pytest.approx(0.5)          # 0.15 m of a 0.30 m deep cabinet


def test_fit_prismatic_distance_ratio_is_the_mean_over_the_demos():
    short = {**PULL_DEMO, "keypoints": straight([0.0, 0.0, 0.05], [-0.09, 0.0, 0.05])}
    assert f.fit_family("prismatic", [PULL_DEMO, short])["distance_ratio"] == pytest.approx((0.5 + 0.3) / 2)


def test_fit_keypoint_replay_offsets_are_relative_to_the_start():
    demo = {"keypoints": arc(0.1, 90.0, count=5), "slave_extents": BLOCK, "master_extents": PLATE}
    offsets = np.asarray(f.fit_family("keypoint_replay", [demo])["offsets"])
    assert offsets.shape == (5, 3)
    np.testing.assert_allclose(offsets[0], 0.0)
    np.testing.assert_allclose(offsets[-1], [-0.1, 0.1, 0.0], atol=1e-4)


def test_fit_family_rejects_unknown_families():
    with pytest.raises(ValueError, match="unknown trajectory family 'spiral'"):
        f.fit_family("spiral", [CARRY_DEMO])


# ---- generated code, run in the sandbox --------------------------------------------------------
def run_family(family: str, demos: list[dict], slave_pose, slave_extents, master_extents, poses: int = 24):
    code = f.trajectory_code(family, f.fit_family(family, demos), poses=poses)
    return np.asarray(run_trajectory_code(code, f.props_for(slave_pose, slave_extents, master_extents), 5.0))


@pytest.mark.parametrize("master, slave", [
    (PLATE, BLOCK),                                  # the demonstrated sizes
    ([0.30, 0.30, 0.06], [0.06, 0.06, 0.08]),        # a larger, taller plate and a taller block
    ([0.40, 0.24, 0.10], [0.05, 0.05, 0.05]),
])
def test_lift_carry_place_code_places_on_top_of_the_master(master, slave):
    start = [0.2, 0.1, 0.025] + IDENTITY_Q
    trajectory = run_family("lift_carry_place", [CARRY_DEMO], start, slave, master)
    assert trajectory.shape == (24, 7)
    np.testing.assert_allclose(trajectory[0], start, atol=1e-9)
    # the goal scales with the master: normalised xy times half extents, resting on the top face
    np.testing.assert_allclose(trajectory[-1, :3], [0.2 * master[0] / 2, -0.1 * master[1] / 2,
                                                    master[2] / 2 + slave[2] / 2], atol=1e-9)
    goal_z = master[2] / 2 + slave[2] / 2
    assert trajectory[:, 2].max() == pytest.approx(max(0.025, goal_z) + 0.10)
    np.testing.assert_allclose(trajectory[:, 3:], np.tile(IDENTITY_Q, (24, 1)), atol=1e-9)


def test_lift_carry_place_place_height_follows_the_master_height():
    start = [0.2, 0.1, 0.025] + IDENTITY_Q
    low = run_family("lift_carry_place", [CARRY_DEMO], start, BLOCK, [0.2, 0.2, 0.02])
    high = run_family("lift_carry_place", [CARRY_DEMO], start, BLOCK, [0.2, 0.2, 0.12])
    assert high[-1, 2] - low[-1, 2] == pytest.approx(0.05)       # half of the 0.10 m taller master


@pytest.mark.parametrize("cabinet_depth, expected_pull", [(0.30, 0.15), (0.50, 0.25), (0.20, 0.10)])
def test_prismatic_code_pull_distance_follows_the_master_depth(cabinet_depth, expected_pull):
    start = [0.05, 0.01, 0.05] + IDENTITY_Q
    trajectory = run_family("prismatic", [PULL_DEMO], start, [0.26, 0.30, 0.10], [cabinet_depth, 0.40, 0.20])
    np.testing.assert_allclose(trajectory[0, :3], start[:3], atol=1e-9)
    np.testing.assert_allclose(trajectory[-1, :3] - trajectory[0, :3], [-expected_pull, 0.0, 0.0], atol=1e-6)
    # a straight line, evenly spaced
    steps = np.linalg.norm(np.diff(trajectory[:, :3], axis=0), axis=1)
    np.testing.assert_allclose(steps, expected_pull / 23, atol=1e-9)


def test_keypoint_replay_code_replays_the_offsets_from_the_new_start():
    demo = {"keypoints": arc(0.1, 90.0, count=5), "slave_extents": BLOCK, "master_extents": PLATE}
    start = [0.3, -0.2, 0.1] + IDENTITY_Q
    trajectory = run_family("keypoint_replay", [demo], start, BLOCK, [1.0, 1.0, 1.0], poses=9)
    assert trajectory.shape == (9, 7)
    np.testing.assert_allclose(trajectory[0, :3], start[:3], atol=1e-9)
    np.testing.assert_allclose(trajectory[-1, :3], [0.2, -0.1, 0.1], atol=1e-4)


def test_props_for_is_plain_floats():
    props = f.props_for(np.array([1, 2, 3, 0, 0, 0, 1]), np.array([0.1, 0.2, 0.3]), (1, 1, 1))
    assert props == {"slave": {"pose_in_master": [1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0], "extents": [0.1, 0.2, 0.3]},
                     "master": {"extents": [1.0, 1.0, 1.0]}}
    assert all(type(v) is float for v in props["slave"]["pose_in_master"])


@pytest.mark.parametrize("family, parameters, words", [
    ("lift_carry_place", {"lift_m": 0.1, "goal_xy_normalised": [0, 0], "place_clearance_m": 0.0},
     ["lift the block about 10 cm", "rests on the plate's top"]),
    ("prismatic", {"direction": [-1.0, 0.0, 0.0], "distance_ratio": 0.5}, ["[-1.0, 0.0, 0.0]", "by 50% of"]),
    ("keypoint_replay", {"offsets": []}, ["follow the demonstrated path of the block relative to the plate"]),
])
def test_describe(family, parameters, words):
    text = f.describe(family, parameters, "block", "plate")
    for word in words:
        assert word in text


# ---- placement orientation ---------------------------------------------------------------------
def yawed_carry(start_yaw_deg: float, end_yaw_deg: float) -> dict:
    """A carry whose slave starts and ends at the given yaws in the master frame (a knife onto a board)."""
    keypoints = lift_carry_place([0.15, 0.10, 0.015], [0.0, 0.0, 0.035], 0.135)
    quats = [Rotation.from_euler("z", a, degrees=True).as_quat().tolist()
             for a in (start_yaw_deg, start_yaw_deg, end_yaw_deg, end_yaw_deg)]
    return {"keypoints": [k[:3] + q for k, q in zip(keypoints, quats)], "slave_extents": [0.25, 0.03, 0.02],
            "master_extents": [0.32, 0.18, 0.02]}


def test_demos_that_end_along_one_axis_learn_a_placement_yaw():
    # started at -14..15 deg, every demo laid the slave along the master's x (179 deg is the same axis)
    demos = [yawed_carry(s, e) for s, e in ((15, -1), (-14, 1), (9, 179), (11, -2))]
    assert np.degrees(f.fit_family("lift_carry_place", demos)["place_yaw"]) == pytest.approx(-0.75, abs=0.1)


def test_demos_set_down_as_they_came_learn_no_placement_yaw():
    demos = [yawed_carry(s, s + 3) for s in (52, -59, -43, 76)]
    assert f.fit_family("lift_carry_place", demos)["place_yaw"] is None


@pytest.mark.parametrize("start_yaw_deg, end_yaw_deg", [(50.0, 0.0), (-55.0, 0.0), (120.0, 180.0), (0.0, 0.0)])
def test_a_learned_placement_yaw_turns_the_slave_the_nearer_way_during_the_carry(start_yaw_deg, end_yaw_deg):
    demos = [yawed_carry(10, 0), yawed_carry(-10, 0)]
    start = [0.2, 0.1, 0.025] + Rotation.from_euler("z", start_yaw_deg, degrees=True).as_quat().tolist()
    trajectory = run_family("lift_carry_place", demos, start, [0.25, 0.03, 0.02], [0.32, 0.18, 0.02])
    yaws = Rotation.from_quat(trajectory[:, 3:]).as_euler("zyx", degrees=True)[:, 0]
    assert yaws[0] == pytest.approx(start_yaw_deg, abs=1e-6)
    assert np.angle(np.exp(1j * np.radians(yaws[-1] - end_yaw_deg)), deg=True) == pytest.approx(0.0, abs=1e-6)
    # turned while carried over, not while lifting off or setting down
    assert yaws[1] == pytest.approx(start_yaw_deg, abs=1e-6)


def test_knowledge_learned_before_placement_yaws_still_generates_code():
    parameters = {k: v for k, v in f.fit_family("lift_carry_place", [CARRY_DEMO]).items() if k != "place_yaw"}
    trajectory = np.asarray(run_trajectory_code(f.trajectory_code("lift_carry_place", parameters, poses=8),
                                                f.props_for([0.2, 0.1, 0.025] + IDENTITY_Q, BLOCK, PLATE), 5.0))
    np.testing.assert_allclose(trajectory[:, 3:], np.tile(IDENTITY_Q, (8, 1)), atol=1e-9)


# ---- putting a slave down beside its master, on the surface the master stands on ------------------
PAN = [0.20, 0.20, 0.08]
LID = [0.19, 0.19, 0.04]
LID_ON_TABLE_Z = -PAN[2] / 2 + LID[2] / 2


def lid_off_demo(side_deg: float) -> dict:
    """A lid lifted off the pan's top and put down on the table 22 cm from the pan's axis."""
    goal = 0.22 * np.array([np.cos(np.radians(side_deg)), np.sin(np.radians(side_deg))])
    return {"keypoints": lift_carry_place([0.0, 0.0, PAN[2] / 2 + LID[2] / 2], [*goal, LID_ON_TABLE_Z], 0.18),
            "slave_extents": LID, "master_extents": PAN}


def test_a_slave_put_down_beside_the_master_is_placed_on_its_support_not_on_its_top():
    parameters = f.fit_family("lift_carry_place", [lid_off_demo(90.0), lid_off_demo(60.0)])
    assert parameters["place_on"] == "support"
    assert parameters["place_clearance_m"] == pytest.approx(0.0, abs=1e-9)
    props = f.props_for([0.0, 0.0, PAN[2] / 2 + LID[2] / 2, *IDENTITY_Q], LID, PAN)
    end = run_trajectory_code(f.trajectory_code("lift_carry_place", parameters), props)[-1]
    assert end[2] == pytest.approx(LID_ON_TABLE_Z, abs=1e-9)          # on the table, not on the pan at z 0.06
    assert np.linalg.norm(end[:2]) > (PAN[0] + LID[0]) / 2 - 0.01    # clear of the pan


def test_a_slave_put_on_or_into_the_master_keeps_the_top_level():
    assert f.fit_family("lift_carry_place", [CARRY_DEMO])["place_on"] == "top"
    # ended within the master's footprint, low in it (a toy on a drawer's floor): still reached from the top
    into = {"keypoints": lift_carry_place([0.3, 0.0, -0.05], [0.0, 0.0, -0.05], 0.2), "slave_extents": BLOCK,
            "master_extents": [0.3, 0.3, 0.15]}
    assert f.fit_family("lift_carry_place", [into])["place_on"] == "top"


def test_carry_parameters_fitted_before_place_levels_still_generate_code():
    code = f.trajectory_code("lift_carry_place", {"goal_xy_normalised": [0.0, 0.0], "place_clearance_m": 0.0,
                                                  "lift_m": 0.1})
    end = run_trajectory_code(code, f.props_for([0.1, 0.0, BLOCK_ON_TABLE_Z, *IDENTITY_Q], BLOCK, PLATE))[-1]
    assert end[2] == pytest.approx(BLOCK_ON_PLATE_Z, abs=1e-9)
