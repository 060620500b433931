"""The skill adapter's iterative comparison and failure reasoning, on hand-built steps and one scene."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vlmimic_pipeline.adaptation.failure import (
    apply_correction,
    failure_query,
    step_outcome,
)
from vlmimic_pipeline.adaptation.iterative import (
    adapt_manipulation_once,
    adapt_step,
    clear_place_spot,
    adapted_keypoints,
    keypoints_as_drawn,
)
from vlmimic_pipeline.adaptation.planning import AdaptedSkill, SkillStep
from vlmimic_pipeline.execution.skill_executor import ExecutionConfig, slave_trajectory
from vlmimic_pipeline.geometry import make_matrix
from vlmimic_pipeline.perception.objects import ObjectProperties
from vlmimic_pipeline.reasoning import queries as q
from vlmimic_pipeline.reasoning.protocol import make_reasoner
from vlmimic_pipeline.skills.constraints import (
    GraspConstraint,
    GraspDemo,
    ManipulationConstraintRecord,
    ManipulationDemo,
)
from vlmimic_pipeline.skills.families import fit_family, trajectory_code
from vlmimic_pipeline.skills.grasp import fit_region

IDENTITY_Q = [0.0, 0.0, 0.0, 1.0]
SMALL_BLOCK = [0.05, 0.05, 0.05]
LARGE_BLOCK = [0.08, 0.08, 0.08]
PLATE = [0.18, 0.18, 0.014]
FROM_ABOVE = Rotation.from_euler("x", 180, degrees=True).as_matrix()     # TCP +z down, fingers along y
# a demonstrated carry: from the plate's -x/-y side up 9 cm, over, and down onto its centre
DEMO_CARRY = [[-0.18, -0.25, 0.032], [-0.18, -0.25, 0.122], [0.0, 0.0, 0.122], [0.0, 0.0, 0.0345]]


@pytest.fixture(scope="module")
def reasoner():
    return make_reasoner("geometric")


def top_grasps() -> list[np.ndarray]:
    return [make_matrix(FROM_ABOVE, p) for p in ([0.0, 0.0, 0.017], [0.003, -0.002, 0.014], [-0.002, 0.002, 0.015])]


def block_step(goal_shift=(0.0, 0.0), family="lift_carry_place", code=None) -> SkillStep:
    grasps = top_grasps()
    demos = [GraspDemo(T.tolist(), SMALL_BLOCK, 0.05, f"video-{i}") for i, T in enumerate(grasps)]
    grasp = GraspConstraint("block", "grasp the block", "grasp the block from above",
                            fit_region(grasps, [SMALL_BLOCK] * 3, [0.049, 0.05, 0.05]), [[0, 1, 2]], demos)
    keypoints = [p + IDENTITY_Q for p in DEMO_CARRY]
    demo = ManipulationDemo(keypoints, SMALL_BLOCK, PLATE, "video-0")
    parameters = fit_family("lift_carry_place", [{"keypoints": keypoints, "slave_extents": SMALL_BLOCK,
                                                  "master_extents": PLATE}])
    goal = np.add(parameters["goal_xy_normalised"], goal_shift).round(4).tolist()
    parameters = {**parameters, "goal_xy_normalised": goal}
    record = ManipulationConstraintRecord("block", "plate", "put the block on the plate", "lift and place", family,
                                          parameters, code or trajectory_code("lift_carry_place", parameters),
                                          0.0, 0.0, [demo])
    return SkillStep("grasp the block", "put the block on the plate", "block", "plate", grasp, record)


def observed(label: str, xyz, extents) -> ObjectProperties:
    return ObjectProperties(label, make_matrix(np.eye(3), xyz), np.asarray(extents, float), 500)


@pytest.fixture(scope="module")
def resized_scene() -> tuple[ObjectProperties, ObjectProperties]:
    """A larger block than demonstrated beside the plate (both seen by perception)."""
    return observed("block", [0.45, -0.2, 0.04], LARGE_BLOCK), observed("plate", [0.6, 0.05, 0.007], PLATE)


# ---- iterative comparison ---------------------------------------------------------------------
def test_the_loop_converges_on_a_resized_block(reasoner, resized_scene):
    slave, master = resized_scene
    step = block_step(goal_shift=(0.3, 0.0))                  # the code ends 2.7 cm off the demonstrated place
    adapted, trace = adapt_step(step, slave, master, reasoner, iterations=4)
    assert trace.converged and 2 <= trace.iterations < 4
    # the discrepancy falls from the shifted goal to within tolerance
    assert trace.discrepancies_m[0] == pytest.approx(0.3 * PLATE[0] / 2, abs=1e-3)
    assert trace.discrepancies_m[-1] < 0.01 < trace.discrepancies_m[0]
    end = adapted_keypoints(adapted.manipulation.code, slave, master)[-1]
    assert np.linalg.norm(np.subtract(end[:2], DEMO_CARRY[-1][:2])) < 2e-3
    # the region scales: finger opening with the block, depth below the top kept in metres
    region, before = adapted.grasp.region, step.grasp.region
    assert (region.width_low, region.width_high) == pytest.approx(
        (before.width_low * 1.6, before.width_high * 1.6), abs=1e-4)
    assert (1 - region.position_low[2]) * 0.04 == pytest.approx((1 - before.position_low[2]) * 0.025, abs=2e-4)
    assert trace.selected_cells == {"top": ["B2"], "side": ["A2"]}
    assert trace.grasp_agreement[-1] == pytest.approx(1.0)
    assert step.manipulation.parameters["goal_xy_normalised"][0] != adapted.manipulation.parameters[
        "goal_xy_normalised"][0]


def test_the_loop_stops_at_the_iteration_cap(reasoner, resized_scene):
    slave, master = resized_scene
    adapted, trace = adapt_step(block_step(goal_shift=(0.3, 0.0)), slave, master, reasoner, iterations=1)
    assert trace.iterations == 1 and not trace.converged
    assert len(trace.discrepancies_m) == 1
    assert adapted.manipulation.code != block_step(goal_shift=(0.3, 0.0)).manipulation.code


def test_zero_iterations_leave_the_skill_unchanged(reasoner, resized_scene):
    step = block_step(goal_shift=(0.3, 0.0))
    adapted, trace = adapt_step(step, *resized_scene, reasoner, iterations=0)
    assert adapted.as_dict() == step.as_dict() and trace.iterations == 0 and trace.discrepancies_m == []


def test_a_family_the_comparison_cannot_measure_runs_as_learned(reasoner, resized_scene):
    step = block_step()
    step = dataclasses.replace(step, manipulation=dataclasses.replace(step.manipulation, family="screw"))
    adapted, trace = adapt_step(step, *resized_scene, reasoner, iterations=3)
    assert trace.manipulation_converged is None and trace.discrepancies_m == []
    assert adapted.manipulation == step.manipulation and trace.grasp_converged


# ---- failure reasoning ------------------------------------------------------------------------
def answer(change: str, **parameters) -> q.FailureReasoningAnswer:
    return q.FailureReasoningAnswer(diagnosis="because", change=change, parameters=parameters)


@pytest.mark.parametrize("change, parameters, check", [
    ("shrink_grasp_region", {"scale": 0.5}, lambda s, c, b: np.allclose(
        np.subtract(s.grasp.region.position_high, s.grasp.region.position_low),
        np.subtract(b.grasp.region.position_high, b.grasp.region.position_low) / 2, atol=2e-4)),
    ("widen_grasp_region", {"scale": 1.5, "cone_deg": 10.0},
     lambda s, c, b: s.grasp.region.cone_deg == pytest.approx(b.grasp.region.cone_deg + 10)),
    ("raise_lift", {"delta_m": 0.03}, lambda s, c, b: s.manipulation.parameters["lift_m"] == pytest.approx(
        b.manipulation.parameters["lift_m"] + 0.03) and "LIFT_M = " in s.manipulation.code),
    ("lower_place_height", {"delta_m": 0.01}, lambda s, c, b: s.manipulation.parameters["place_clearance_m"]
     < b.manipulation.parameters["place_clearance_m"]),
    ("replan", {"planning_timeout_factor": 2.0}, lambda s, c, b: c.planning_timeout_s == pytest.approx(6.0)),
    ("resample_grasp", {"samples_factor": 2.0}, lambda s, c, b: c.grasp_samples == 24),
    ("extend_motion", {"factor": 1.2}, lambda s, c, b: c.grasp_samples == 24),     # not a pull: more samples
    ("regenerate_code", {}, lambda s, c, b: s.manipulation.code == trajectory_code(
        "lift_carry_place", b.manipulation.parameters)),
])
def test_each_correction_changes_the_next_attempt(change, parameters, check):
    before = block_step(code="import os\n")
    step, config, said = apply_correction(before, ExecutionConfig(), answer(change, **parameters))
    assert check(step, config, before) and said


def test_giving_up_makes_no_next_attempt():
    assert apply_correction(block_step(), ExecutionConfig(), answer("give_up")) is None


def test_the_query_carries_what_perception_saw_and_is_diagnosed(reasoner, resized_scene):
    slave, master = resized_scene
    moved = observed("block", [0.47, -0.2, 0.04], LARGE_BLOCK)
    query = failure_query(block_step(), "grasp closed on nothing", before={"block": slave, "plate": master},
                          after={"block": moved, "plate": master}, end_effector=[{"event": "move", "ok": True}],
                          gripper_width_m=0.0, history=[])
    assert query.numbers["moved_m"] == {"block": pytest.approx(0.02), "plate": 0.0}
    assert set(query.numbers["object_properties"]) == {"before", "after"}
    diagnosis = reasoner.answer(query)
    assert diagnosis.change == "shrink_grasp_region" and "missed the object" in diagnosis.diagnosis


@pytest.mark.parametrize("offset, failed", [((0.0, 0.0), False), ((0.05, 0.0), True)])
def test_a_step_reported_done_is_judged_by_where_perception_sees_the_slave(resized_scene, offset, failed):
    slave, master = resized_scene
    step = block_step()
    end = adapted_keypoints(step.manipulation.code, slave, master)[-1]
    landed = observed("block", np.add(master.T_world_object[:3, 3], end[:3]) + [*offset, 0.0], LARGE_BLOCK)
    distance, reason = step_outcome(step, {"block": slave, "plate": master}, {"block": landed, "plate": master}, 0.03)
    assert distance == pytest.approx(np.hypot(*offset), abs=1e-6)
    assert bool(reason) is failed and (not failed or "success condition is not met" in reason)


# ---- in a scene: retries with the correction ---------------------------------------------------
@pytest.fixture(scope="module")
def refused_code_skill() -> AdaptedSkill:
    """A block-on-plate skill whose trajectory code the sandbox refuses (it imports os)."""
    step = block_step()
    step = dataclasses.replace(step, manipulation=dataclasses.replace(
        step.manipulation, code="import os\n" + step.manipulation.code))
    return AdaptedSkill("put the block on the plate", "put the block on the plate", 1.0, {}, [step], "geometric")


@pytest.mark.parametrize("rounds, iterations, attempts", [(0, 0, 1), (2, 0, 2), (2, 4, 2)])
def test_failure_rounds_retry_a_failed_step_with_the_correction(refused_code_skill, rounds, iterations, attempts):
    from vlmimic_pipeline.evaluation.episodes import (
        EpisodeConfig,
        evaluation_seeds,
        run_episode,
    )

    seed = evaluation_seeds("put_block_on_plate", "seen", 1)[0]
    config = EpisodeConfig(adapt_iterations=iterations, failure_rounds=rounds)
    result = run_episode("put_block_on_plate", "seen", seed, refused_code_skill, config)
    assert result.attempts == attempts
    assert "sandbox refused" in result.diagnoses[0]
    assert result.adaptation[0]["iterations"] == (2 if iterations else 0)     # the grasp converges in two
    if rounds == 0:
        assert not result.success
        assert "trajectory code refused" in result.failure_reason and "diagnosis:" in result.failure_reason
    else:
        # regenerated from the family's parameters, the code runs and the block lands on the plate
        assert result.success and result.failure_reason == ""


# ---- variants ---------------------------------------------------------------------------------
@pytest.mark.parametrize("family, field", [("adapter iterations", "adapt_iterations"),
                                           ("failure rounds", "failure_rounds")])
def test_adapter_variants_are_registered_for_0_to_5(family, field):
    from vlmimic_pipeline.evaluation.variants import FAMILIES, VARIANTS

    variants = [v for v in VARIANTS.values() if v.family == family]
    assert family in FAMILIES
    assert sorted(getattr(v, field) for v in variants) == list(range(6))
    assert not any(v.relearns for v in variants)


def test_on_a_taller_object_the_fingers_keep_their_metric_depth_below_the_top(reasoner):
    # grasped at mid-height of a 4.4 cm block (2.2 cm below its top), then an 18 cm tall object
    grasps = [make_matrix(FROM_ABOVE, [0.0, 0.0, z]) for z in (-0.001, 0.0, 0.003)]
    region = fit_region(grasps, [[0.044] * 3] * 3, [0.044] * 3)
    demos = [GraspDemo(T.tolist(), [0.044] * 3, 0.044, "v") for T in grasps]
    step = dataclasses.replace(block_step(), grasp=GraspConstraint("block", "grasp", "", region, [[0, 1, 2]], demos))
    tall = observed("block", [0.45, -0.2, 0.09], [0.05, 0.06, 0.18])
    adapted, _ = adapt_step(step, tall, observed("plate", [0.6, 0.05, 0.007], PLATE), reasoner, iterations=2)
    depths = sorted((1 - np.array([adapted.grasp.region.position_low[2], adapted.grasp.region.position_high[2]])) * 0.09)
    demonstrated = sorted((1 - np.array([region.position_low[2], region.position_high[2]])) * 0.022)
    assert depths == pytest.approx(demonstrated, abs=2e-4)


@pytest.mark.parametrize("name, iterations, rounds, comparison", [
    ("default", 4, 2, "both"), ("adapt_iterations_0", 0, 2, "both"), ("failure_rounds_5", 4, 5, "both"),
    ("comparison_keypoint", 4, 2, "keypoint"), ("comparison_visual", 4, 2, "visual")])
def test_an_episode_config_takes_the_variant_counts(name, iterations, rounds, comparison):
    from vlmimic_pipeline.evaluation.episodes import EpisodeConfig
    from vlmimic_pipeline.evaluation.variants import get_variant

    config = EpisodeConfig(segmenter="pixels").with_variant(get_variant(name))
    assert (config.adapt_iterations, config.failure_rounds, config.comparison, config.segmenter) == \
        (iterations, rounds, comparison, "pixels")


# ---- Table 4 (d): what the manipulation comparison looks at -------------------------------------
class Recording:
    """The geometric reasoner, noting each ManipulationAdaptation it is asked; ``overrule`` answers
    "not converged, lift 5 cm" for the evidence named (to see how "both" combines the two answers)."""

    def __init__(self, overrule: str | None = None):
        self.inner, self.overrule, self.asked = make_reasoner("geometric"), overrule, []
        self.is_vlm = False

    def answer(self, query):
        if isinstance(query, q.ManipulationAdaptation):
            self.asked.append(query)
            if query.numbers["evidence"] == self.overrule:
                return q.ManipulationAdaptationAnswer(parameters={**query.numbers["parameters"], "lift_m": 0.05},
                                                      semantic="lift higher", discrepancy_m=0.02, converged=False)
        return self.inner.answer(query)


@pytest.mark.parametrize("comparison, evidence, pictures", [
    ("keypoint", ["keypoint"], [0]), ("visual", ["visual"], [1]), ("both", ["keypoint", "visual"], [0, 1])])
def test_each_comparison_asks_with_its_own_evidence(resized_scene, comparison, evidence, pictures):
    slave, master = resized_scene
    step = block_step(goal_shift=(0.3, 0.0))
    reasoner = Recording()
    adapt_manipulation_once(step.manipulation, step.manipulation.demos[0], slave, master, reasoner, comparison)
    assert [query.numbers["evidence"] for query in reasoner.asked] == evidence
    assert [len(query.images) for query in reasoner.asked] == pictures
    adapted = adapted_keypoints(step.manipulation.code, slave, master)
    for query in reasoner.asked:
        # the keypoint query carries the exact poses; the visual one only what the views show
        exact = query.numbers["adapted"] == adapted
        assert exact is (query.numbers["evidence"] == "keypoint")


@pytest.mark.parametrize("overrule, converged, lift_m", [(None, True, None), ("visual", False, 0.05),
                                                         ("keypoint", False, 0.05)])
def test_both_converges_only_when_both_comparisons_agree(resized_scene, overrule, converged, lift_m):
    slave, master = resized_scene
    step = block_step()                              # already on target: both comparisons converge
    answer, record = adapt_manipulation_once(step.manipulation, step.manipulation.demos[0], slave, master,
                                             Recording(overrule), "both")
    assert answer.converged is converged
    assert record.parameters["lift_m"] == (lift_m if lift_m is not None else step.manipulation.parameters["lift_m"])
    if not converged:
        assert answer.discrepancy_m == pytest.approx(0.02)


def test_positions_read_off_the_views_are_where_the_renderer_draws_them():
    import cv2

    from vlmimic_pipeline.reasoning.render import ADAPTED_COLOUR, GRID_PANEL, render_trajectory_comparison

    demonstrated = [p + IDENTITY_Q for p in DEMO_CARRY]
    adapted = [[x + 0.0123, y + 0.0071, z + 0.0049, *IDENTITY_Q] for x, y, z in DEMO_CARRY]
    _, read = keypoints_as_drawn(PLATE, demonstrated, adapted)
    # within a pixel of the truth: the top view's span is the demonstrated start's |y| = 0.25 m
    pixel_m = 0.25 / (GRID_PANEL / 2 - 30)
    assert np.abs(np.subtract(read, adapted)[:, :3]).max() <= pixel_m
    assert np.abs(np.subtract(read, adapted)[:, :3]).max() > 0       # but not exact: whole pixels
    image = cv2.imdecode(np.frombuffer(render_trajectory_comparison(PLATE, demonstrated, adapted), np.uint8),
                         cv2.IMREAD_COLOR)
    # the adapted end point's dot, in the top panel, at the pixel the reading came from
    scale = (GRID_PANEL / 2 - 30) / 0.25
    x, y = round(GRID_PANEL / 2 + read[-1][0] * scale), round(GRID_PANEL / 2 - 8 - read[-1][1] * scale)
    assert tuple(int(c) for c in image[y, x]) == ADAPTED_COLOUR


def test_keypoints_drawn_on_one_spot_read_as_one():
    # a slow final descent: the last four keypoints 1 mm apart fall within the renderer's 5 px
    demonstrated = [p + IDENTITY_Q for p in DEMO_CARRY]
    adapted = [p + IDENTITY_Q for p in DEMO_CARRY[:-1]] + [[0.0, 0.0, 0.038 - 0.001 * i, *IDENTITY_Q]
                                                             for i in range(4)]
    _, read = keypoints_as_drawn(PLATE, demonstrated, adapted)
    assert len({tuple(p[:3]) for p in read[-4:]}) == 1
    # so the picture shows the descent ending 3 mm higher than it does
    assert read[-1][2] == pytest.approx(0.038, abs=1e-3) and adapted[-1][2] == pytest.approx(0.035)


def test_an_unknown_comparison_is_refused(resized_scene):
    step = block_step()
    with pytest.raises(ValueError, match="unknown comparison 'smell'"):
        adapt_manipulation_once(step.manipulation, step.manipulation.demos[0], *resized_scene,
                                make_reasoner("geometric"), "smell")


def _put_down_end(step: SkillStep, slave: ObjectProperties, master: ObjectProperties) -> np.ndarray:
    """Where the step lets the slave go, in the world (x, y)."""
    return (master.T_world_object @ slave_trajectory(step.manipulation.code, slave, master)[-1])[:2, 3]


PUT_BESIDE = (2.0, 0.0)          # the goal a plate's diameter from its centre: beside it, not on it


@pytest.mark.parametrize("goal_shift, in_the_way, stays_on_plate", [
    (PUT_BESIDE, {"yellow_bar": ([0.78, 0.05, 0.016], [0.1, 0.025, 0.032])}, False),
    ((0.0, 0.0), {"purple_box": ([0.6, 0.05, 0.034], [0.04, 0.04, 0.04])}, True),
])
def test_a_put_down_spot_something_else_stands_on_is_moved_clear_of_it_keeping_its_relation_to_the_master(
        resized_scene, goal_shift, in_the_way, stays_on_plate):
    slave, master = resized_scene
    step = block_step(goal_shift=goal_shift)
    others = {name: observed(name, xyz, extents) for name, (xyz, extents) in in_the_way.items()}
    moved, note = clear_place_spot(step, slave, master, others)
    end = _put_down_end(moved, slave, master)
    radius = np.max(slave.extents[:2]) / 2
    for props in others.values():
        gap = np.abs(end - props.T_world_object[:2, 3]) - props.extents[:2] / 2
        assert np.max(gap) >= radius           # the slave's disc clear of the object's box
    on_plate = bool(np.all(np.abs(end - master.T_world_object[:2, 3]) <= master.extents[:2] / 2))
    assert on_plate is stays_on_plate
    assert note.startswith("put-down spot moved") and next(iter(others)) in note


@pytest.mark.parametrize("in_the_way", [
    {},                                                                   # nothing else seen
    {"cyan_box": ([0.3, -0.3, 0.02], [0.04, 0.04, 0.04])},                # far from the spot
    {"lamp": ([0.6, 0.05, 0.5], [0.1, 0.1, 0.1])},                        # over the spot, above the slave
])
def test_a_clear_put_down_spot_stays_where_it_was_planned(resized_scene, in_the_way):
    slave, master = resized_scene
    step = block_step()
    others = {name: observed(name, xyz, extents) for name, (xyz, extents) in in_the_way.items()}
    moved, note = clear_place_spot(step, slave, master, others)
    assert moved is step and note == ""
