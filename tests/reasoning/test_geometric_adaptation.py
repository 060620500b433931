"""The geometric backend's adaptation and failure answers on realistic numbers."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vlmimic_pipeline.geometry import make_matrix
from vlmimic_pipeline.reasoning import queries as q
from vlmimic_pipeline.reasoning.protocol import make_reasoner
from vlmimic_pipeline.skills.families import fit_family, props_for, trajectory_code
from vlmimic_pipeline.skills.grasp import GraspRegion, fit_region
from vlmimic_pipeline.skills.sandbox import run_trajectory_code

IDENTITY_Q = [0.0, 0.0, 0.0, 1.0]
SMALL_BLOCK = [0.05, 0.05, 0.05]
LARGE_BLOCK = [0.08, 0.08, 0.08]
FROM_ABOVE = Rotation.from_euler("x", 180, degrees=True).as_matrix()     # TCP +z down, fingers closing along y


@pytest.fixture(scope="module")
def reasoner():
    return make_reasoner("geometric")


# ---- grasp adaptation --------------------------------------------------------------------------
def top_grasps() -> list[np.ndarray]:
    """Pinches from above near the centre of a 5 cm block, fingertips 8-11 mm below its top."""
    return [make_matrix(FROM_ABOVE, p) for p in ([0.0, 0.0, 0.017], [0.003, -0.002, 0.014], [-0.002, 0.002, 0.015])]


def adaptation_query(region: GraspRegion | dict, region_extents, grasps=None, extents=SMALL_BLOCK,
                     grid=(3, 3)) -> q.GraspAdaptation:
    region = region.as_dict() if isinstance(region, GraspRegion) else region
    numbers = q.GraspAdaptation.numbers_for(region, region_extents, LARGE_BLOCK, grasps or top_grasps(), extents, grid)
    return q.GraspAdaptation(numbers=numbers, object="block")


@pytest.fixture(scope="module")
def demonstrated_region() -> GraspRegion:
    return fit_region(top_grasps(), [SMALL_BLOCK] * 3, [0.049, 0.05, 0.05])


def test_grasp_region_adapts_to_a_larger_block_keeping_depth_and_scaling_the_opening(reasoner, demonstrated_region):
    answer = reasoner.answer(adaptation_query(demonstrated_region, SMALL_BLOCK))
    assert answer.selected_cells == {"top": ["B2"], "side": ["A2"]}
    region = answer.region
    # across the top face the normalised box is kept (it scales with the block) ...
    assert region.position_low[:2] == pytest.approx(demonstrated_region.position_low[:2])
    assert region.position_high[:2] == pytest.approx(demonstrated_region.position_high[:2])
    # ... while the fingertips reach as deep below the top, in metres, as demonstrated
    old_depths = (1 - np.array([demonstrated_region.position_high[2], demonstrated_region.position_low[2]])) * 0.025
    new_depths = (1 - np.array([region.position_high[2], region.position_low[2]])) * 0.04
    assert new_depths == pytest.approx(old_depths, abs=1e-4)
    assert region.position_low[2] > demonstrated_region.position_low[2]        # moved towards the top face
    assert (region.width_low, region.width_high) == pytest.approx((0.049 * 1.6, 0.05 * 1.6), abs=1e-4)
    assert region.approach == demonstrated_region.approach
    assert answer.converged is False
    assert "from above" in answer.semantic and "B2 (top)" in answer.semantic


def test_grasp_adaptation_converges_once_the_region_is_expressed_on_the_new_block(reasoner, demonstrated_region):
    first = reasoner.answer(adaptation_query(demonstrated_region, SMALL_BLOCK))
    second = reasoner.answer(adaptation_query(first.region.model_dump(), LARGE_BLOCK))
    assert second.converged is True
    assert second.region == first.region


def test_samples_of_the_adapted_region_grip_the_large_block_at_the_demonstrated_depth(reasoner, demonstrated_region):
    region = GraspRegion.from_dict(reasoner.answer(adaptation_query(demonstrated_region, SMALL_BLOCK)).region.model_dump())
    depths = [0.04 - T[2, 3] for T in region.sample(LARGE_BLOCK, np.random.default_rng(0), 50)]
    demonstrated = [0.025 - T[2, 3] for T in top_grasps()]
    margin = 0.04 * 0.025                     # fit_region's normalised margin, in metres on the small block
    assert min(demonstrated) - margin - 1e-4 <= min(depths) and max(depths) <= max(demonstrated) + margin + 1e-4


def test_cells_seen_in_one_view_only_are_dropped_and_bound_the_region(reasoner, demonstrated_region):
    # a stray contact on the +x edge shows in the top view's column 3 but in no side-view column 3
    region = {**demonstrated_region.as_dict(), "position_high": [0.6, 0.1, 0.9]}
    query = adaptation_query(region, LARGE_BLOCK)
    query.numbers["cell_hits"] = {"top": {"B2": 3, "B3": 1}, "side": {"A2": 4}}
    answer = reasoner.answer(query)
    assert answer.selected_cells == {"top": ["B2"], "side": ["A2"]}
    assert answer.region.position_high[0] == pytest.approx(1 / 3, abs=1e-4)   # clipped to column 2's edge
    assert answer.converged is False


def test_views_that_never_agree_keep_every_hit_cell_and_say_so(reasoner, demonstrated_region):
    query = adaptation_query(demonstrated_region, LARGE_BLOCK)
    query.numbers["cell_hits"] = {"top": {"B1": 2}, "side": {"A3": 2}}
    answer = reasoner.answer(query)
    assert answer.selected_cells == {"top": ["B1"], "side": ["A3"]}
    assert "disagree" in answer.semantic


# ---- manipulation adaptation -------------------------------------------------------------------
PLATE = [0.3, 0.2, 0.02]
CUBE = [0.05, 0.05, 0.05]


def carry_keypoints(start, goal, carry_z) -> list[list[float]]:
    points = [start, [start[0], start[1], carry_z], [goal[0], goal[1], carry_z], goal]
    return [list(map(float, p)) + IDENTITY_Q for p in points]


def straight_keypoints(start, end, count: int = 10) -> list[list[float]]:
    return [list(p) + IDENTITY_Q for p in np.linspace(start, end, count)]


DEMONSTRATED_CARRY = carry_keypoints([0.15, 0.1, 0.035], [0.02, -0.01, 0.035], 0.135)


def manipulation_query(family, parameters, demonstrated, adapted, master=PLATE, slave=CUBE) -> q.ManipulationAdaptation:
    return q.ManipulationAdaptation(numbers={
        "family": family, "parameters": parameters, "demonstrated": demonstrated, "adapted": adapted,
        "master_extents": master, "slave_extents": slave, "demo_master_extents": PLATE, "demo_slave_extents": CUBE},
        master="plate", slave="block")


def carry_parameters() -> dict:
    return fit_family("lift_carry_place", [{"keypoints": DEMONSTRATED_CARRY, "slave_extents": CUBE,
                                            "master_extents": PLATE}])


def test_an_end_3_cm_off_moves_the_goal_back(reasoner):
    parameters = carry_parameters()
    adapted = carry_keypoints([0.1, -0.05, 0.035], [0.05, -0.01, 0.035], 0.135)       # ends 3 cm too far in +x
    answer = reasoner.answer(manipulation_query("lift_carry_place", parameters, DEMONSTRATED_CARRY, adapted))
    assert answer.discrepancy_m == pytest.approx(0.03, abs=1e-4)
    assert answer.converged is False
    assert answer.parameters["goal_xy_normalised"] == pytest.approx(
        [parameters["goal_xy_normalised"][0] - 0.03 / 0.15, parameters["goal_xy_normalised"][1]], abs=1e-4)
    assert answer.parameters["lift_m"] == pytest.approx(parameters["lift_m"])
    assert answer.parameters["place_clearance_m"] == pytest.approx(parameters["place_clearance_m"])


def test_the_updated_carry_code_puts_the_block_where_it_was_demonstrated(reasoner):
    shifted = {**carry_parameters(), "goal_xy_normalised": [0.3333, -0.1]}               # goal 3 cm off in x
    props = props_for([0.1, -0.05, 0.035, *IDENTITY_Q], CUBE, PLATE)
    adapted = run_trajectory_code(trajectory_code("lift_carry_place", shifted), props)
    answer = reasoner.answer(manipulation_query("lift_carry_place", shifted, DEMONSTRATED_CARRY, adapted))
    again = run_trajectory_code(trajectory_code("lift_carry_place", answer.parameters), props)
    assert np.linalg.norm(np.subtract(again[-1][:3], DEMONSTRATED_CARRY[-1][:3])) < 1e-3


def test_a_low_carry_raises_the_lift_and_a_high_release_lowers_the_place(reasoner):
    parameters = carry_parameters()
    adapted = carry_keypoints([0.1, -0.05, 0.045], [0.02, -0.01, 0.045], 0.095)       # 5 cm lift, 1 cm high
    answer = reasoner.answer(manipulation_query("lift_carry_place", parameters, DEMONSTRATED_CARRY, adapted))
    assert answer.parameters["lift_m"] == pytest.approx(parameters["lift_m"] + 0.05, abs=1e-4)
    assert answer.parameters["place_clearance_m"] == pytest.approx(parameters["place_clearance_m"] - 0.01, abs=1e-4)
    assert answer.discrepancy_m == pytest.approx(0.05, abs=1e-4)


def test_a_carry_on_a_larger_plate_compares_in_normalised_coordinates(reasoner):
    # the same normalised goal on a plate twice as large is no discrepancy
    big_plate = [0.6, 0.4, 0.02]
    adapted = carry_keypoints([0.3, 0.2, 0.035], [0.04, -0.02, 0.035], 0.135)
    answer = reasoner.answer(manipulation_query("lift_carry_place", carry_parameters(), DEMONSTRATED_CARRY, adapted,
                                                master=big_plate))
    assert answer.converged is True
    assert answer.discrepancy_m < 1e-6
    assert answer.parameters == carry_parameters()


def test_a_short_pull_extends_the_travel(reasoner):
    demonstrated = straight_keypoints([0.0, 0.0, 0.0], [-0.15, 0.0, 0.0])
    parameters = fit_family("prismatic", [{"keypoints": demonstrated, "slave_extents": CUBE, "master_extents": PLATE}])
    adapted = straight_keypoints([0.0, 0.0, 0.0], [-0.12, 0.0, 0.0])
    answer = reasoner.answer(manipulation_query("prismatic", parameters, demonstrated, adapted))
    assert answer.discrepancy_m == pytest.approx(0.03, abs=1e-4)
    assert answer.parameters["distance_ratio"] == pytest.approx(parameters["distance_ratio"] + 0.03 / 0.3, abs=1e-4)
    assert answer.parameters["direction"] == pytest.approx(parameters["direction"])


CABINET, DRAWER = [0.3, 0.36, 0.3], [0.3, 0.32, 0.12]


@pytest.mark.parametrize(("open_m", "travel_m"), [(0.15, 0.15), (0.111, 0.111), (0.0, 0.0)],
                         ids=["open as demonstrated", "shoved part shut", "already shut"])
def test_a_push_ends_where_its_demos_left_the_drawer_however_far_it_is_open(reasoner, open_m, travel_m):
    """A closing motion keeps its end in the master, not its travel: the demos pushed a drawer 15 cm
    open shut; one shoved 4 cm in before the push is pushed 11 cm, not 15 past shut."""
    shut = 0.06                    # the drawer's centre in the cabinet's frame when it is shut (+x out)
    demonstrated = straight_keypoints([shut + 0.15, 0.0, 0.0], [shut, 0.0, 0.0])
    parameters = fit_family("prismatic", [{"keypoints": demonstrated, "slave_extents": DRAWER,
                                           "master_extents": CABINET}])
    adapted = straight_keypoints([shut + open_m, 0.0, 0.0], [shut + open_m - 0.15, 0.0, 0.0])
    answer = reasoner.answer(q.ManipulationAdaptation(numbers={
        "family": "prismatic", "parameters": parameters, "demonstrated": demonstrated, "adapted": adapted,
        "master_extents": CABINET, "slave_extents": DRAWER, "demo_master_extents": CABINET,
        "demo_slave_extents": DRAWER}, master="cabinet", slave="drawer"))
    assert answer.discrepancy_m == pytest.approx(0.15 - travel_m, abs=1e-4)
    assert answer.converged is (travel_m == 0.15)
    updated = answer.parameters if not answer.converged else parameters
    assert updated["distance_ratio"] * 0.3 == pytest.approx(travel_m, abs=1e-3)


def test_a_replayed_path_that_drifts_is_corrected_point_by_point(reasoner):
    demonstrated = straight_keypoints([0.0, 0.0, 0.0], [0.1, 0.0, 0.05], 5)
    parameters = fit_family("keypoint_replay", [{"keypoints": demonstrated, "slave_extents": CUBE,
                                                 "master_extents": PLATE}])
    adapted = straight_keypoints([0.2, 0.2, 0.0], [0.3, 0.22, 0.05], 9)               # its end drifts 2 cm in y
    answer = reasoner.answer(manipulation_query("keypoint_replay", parameters, demonstrated, adapted))
    assert answer.discrepancy_m == pytest.approx(0.02, abs=1e-3)
    offsets = np.asarray(answer.parameters["offsets"])
    assert offsets[-1] == pytest.approx([0.1, -0.02, 0.05], abs=1e-3)
    assert offsets[0] == pytest.approx([0.0, 0.0, 0.0], abs=1e-4)


def test_an_unknown_family_is_refused(reasoner):
    with pytest.raises(ValueError, match="cannot adapt trajectory family 'spiral'"):
        reasoner.answer(manipulation_query("spiral", {}, DEMONSTRATED_CARRY, DEMONSTRATED_CARRY))


# ---- failure reasoning -------------------------------------------------------------------------
@pytest.mark.parametrize("reason, family, change, parameters", [
    ("put the block on the plate: grasp closed on nothing", "lift_carry_place", "shrink_grasp_region",
     {"scale": 0.5}),
    ("put the knife on the board: the object slipped out of the grasp during the carry", "lift_carry_place",
     "shrink_grasp_region", {"scale": 0.5}),
    ("no feasible candidate (best fraction 0.10)", "lift_carry_place", "widen_grasp_region",
     {"scale": 1.5, "cone_deg": 10.0}),
    ("no feasible candidate (best fraction 0.42)", "lift_carry_place", "raise_lift", {"delta_m": 0.03}),
    ("no feasible candidate (best fraction 0.42)", "prismatic", "resample_grasp", {"samples_factor": 2.0}),
    ("trajectory only 80% feasible from the actual grasp", "lift_carry_place", "raise_lift", {"delta_m": 0.03}),
    ("trajectory only 80% feasible from the actual grasp", "keypoint_replay", "resample_grasp",
     {"samples_factor": 2.0}),
    ("no path to the pre-grasp: start invalid: panda_link7 touches table", None, "replan",
     {"planning_timeout_factor": 2.0}),
    ("did not reach the pre-grasp", None, "replan", {"planning_timeout_factor": 2.0}),
    ("approach to the grasp failed", None, "resample_grasp", {"samples_factor": 2.0}),
    ("lost track of the trajectory", None, "replan", {"planning_timeout_factor": 2.0}),
    ("trajectory code refused: refused", None, "regenerate_code", {}),
    ("open the drawer: ['drawer'] not visible", "prismatic", "give_up", {}),
    ("executed, but the task's success condition is not met", "lift_carry_place", "lower_place_height",
     {"delta_m": 0.01}),
    ("executed, but the task's success condition is not met", "prismatic", "extend_motion", {"factor": 1.2}),
    ("the robot sneezed", None, "resample_grasp", {"samples_factor": 1.0}),
])
def test_failure_patterns_map_to_their_change(reasoner, reason, family, change, parameters):
    answer = reasoner.answer(q.FailureReasoning(numbers={
        "failure_reason": reason, "family": family, "failed_step": "put the block on the plate",
        "gripper_width_m": 0.0, "object_properties": {"slave": {"extents": CUBE}}}))
    assert (answer.change, answer.parameters) == (change, parameters)
    assert answer.diagnosis.startswith("put the block on the plate: ")


def test_a_change_tried_twice_already_gives_up(reasoner):
    numbers = {"failure_reason": "grasp closed on nothing", "history": ["shrink_grasp_region"]}
    assert reasoner.answer(q.FailureReasoning(numbers=numbers)).change == "shrink_grasp_region"
    numbers["history"] = ["shrink_grasp_region", "replan", "shrink_grasp_region"]
    answer = reasoner.answer(q.FailureReasoning(numbers=numbers))
    assert answer.change == "give_up" and "already tried 2 times" in answer.diagnosis


def test_a_put_down_beside_the_master_is_compared_at_the_support_level(reasoner):
    # demonstrated: the lid taken off a pan and put on the table beside it; the adapted one ends on the
    # table too, 2 cm higher: the clearance (above the support, not the pan's top) comes down by 2 cm
    pan, lid = [0.2, 0.2, 0.08], [0.19, 0.19, 0.04]
    table = -pan[2] / 2 + lid[2] / 2
    demonstrated = carry_keypoints([0.0, 0.0, 0.06], [0.0, 0.22, table], 0.18)
    parameters = fit_family("lift_carry_place", [{"keypoints": demonstrated, "slave_extents": lid, "master_extents": pan}])
    adapted = carry_keypoints([0.0, 0.0, 0.06], [0.0, 0.22, table + 0.02], 0.18)
    query = q.ManipulationAdaptation(numbers={
        "family": "lift_carry_place", "parameters": {**parameters, "place_clearance_m": 0.02},
        "demonstrated": demonstrated, "adapted": adapted, "master_extents": pan, "slave_extents": lid,
        "demo_master_extents": pan, "demo_slave_extents": lid}, master="saucepan", slave="lid")
    answer = reasoner.answer(query)
    assert answer.discrepancy_m == pytest.approx(0.02, abs=1e-4)
    assert answer.parameters["place_on"] == "support"
    assert answer.parameters["place_clearance_m"] == pytest.approx(0.0, abs=1e-4)
