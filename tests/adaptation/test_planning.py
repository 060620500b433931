"""High-level planning and finding a plan's objects again: roles matched by size and shape, not colour."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tests.adaptation.test_iterative import PLATE, SMALL_BLOCK, block_step, observed
from vlmimic_pipeline.adaptation.planning import (
    CARVE_MIN_QUALITY,
    AdaptedSkill,
    DemonstratedPair,
    bind_objects,
    carve_demonstrated_parts,
    carve_pair,
    covered_where_left,
    oriented_as_demonstrated,
    pair_sized_end,
    role_binding,
    role_sizes,
    step_objects_oriented,
)
from vlmimic_pipeline.geometry import yaw_matrix
from vlmimic_pipeline.perception.objects import ObjectProperties, estimate_properties
from vlmimic_pipeline.reasoning import queries as q
from vlmimic_pipeline.reasoning.geometric import match_roles_or_pairs, role_quality, size_profile
from vlmimic_pipeline.reasoning.protocol import make_reasoner
from vlmimic_pipeline.skills.bank import KnowledgeBank

BIG_CUBE = [0.07, 0.07, 0.07]
CABINET = [0.3, 0.36, 0.3]


def pixel_skill() -> AdaptedSkill:
    """A block-on-plate skill planned on a scene whose pixels named the block red_box, the plate blue_disc."""
    step = dataclasses.replace(block_step(), slave="red_box", master="blue_disc")
    return AdaptedSkill("put the block on the plate", "put the red_box on the blue_disc", 0.9,
                        {"red_box": "red_box", "blue_disc": "blue_disc"}, [step], "geometric",
                        {"red_box": size_profile(SMALL_BLOCK), "blue_disc": size_profile(PLATE)})


@pytest.mark.parametrize("seen, expected", [
    # an unseen scene: other colours, and a bigger cube beside the block
    ({"purple_box": SMALL_BLOCK, "cyan_disc": PLATE, "red_box": BIG_CUBE},
     {"red_box": "purple_box", "blue_disc": "cyan_disc"}),
    # the shape word may change with the view; the size still finds the block
    ({"green_cylinder": SMALL_BLOCK, "white_slab": PLATE, "brown_box": CABINET},
     {"red_box": "green_cylinder", "blue_disc": "white_slab"}),
    # nothing of the plate's size in view: it stays unbound (the step reports it not visible)
    ({"yellow_box": SMALL_BLOCK, "brown_box": CABINET}, {"red_box": "yellow_box"}),
])
def test_a_plans_objects_are_found_by_size_and_shape_not_colour(seen, expected):
    objects = {name: observed(name, [0.5, 0.0, 0.05], extents) for name, extents in seen.items()}
    assert role_binding(pixel_skill(), objects) == expected


def test_a_step_object_stays_with_what_stands_where_it_was_left_over_a_better_sized_one():
    """The block was set on the plate; the next look sees it half hidden (another size), and a cube of
    its colour and its planned size stands elsewhere: the block is still the one where it was left."""
    put_down = {"red_box": observed("red_box", [0.5, 0.0, 0.035], SMALL_BLOCK)}
    objects = {"red_panel": observed("red_panel", [0.5, 0.005, 0.03], [0.05, 0.05, 0.02]),
               "red_box": observed("red_box", [0.7, 0.2, 0.025], SMALL_BLOCK),
               "blue_disc": observed("blue_disc", [0.5, 0.0, 0.007], PLATE)}
    assert role_binding(pixel_skill(), objects) == {"red_box": "red_box", "blue_disc": "blue_disc"}
    assert role_binding(pixel_skill(), objects, put_down) == {"red_box": "red_panel", "blue_disc": "blue_disc"}


DRAWER_FRONT, DRAWER_OUT = [0.066, 0.32, 0.128], [0.28, 0.32, 0.126]


def drawer_skill() -> AdaptedSkill:
    """A pull of a drawer planned on a scene whose pixels showed only the closed drawer's front."""
    step = dataclasses.replace(block_step(), slave="tan_panel", master="brown_box")
    return AdaptedSkill("open the drawer", "open the tan_panel", 0.9, {"tan_panel": "tan_panel", "brown_box": "brown_box"},
                        [step], "geometric", {"tan_panel": size_profile(DRAWER_FRONT), "brown_box": size_profile(CABINET)})


@pytest.mark.parametrize("seen, expected", [
    # pulled open, the drawer shows its whole tray where its front stood: the same object
    ({"tan_cylinder": ([0.56, 0.03, 0.23], DRAWER_OUT)}, "tan_cylinder"),
    # an object of the colour elsewhere, or one of another colour where it stood, is not it
    ({"tan_cylinder": ([0.2, -0.3, 0.23], DRAWER_OUT)}, None),
    ({"red_cylinder": ([0.56, 0.03, 0.23], DRAWER_OUT)}, None),
])
def test_a_step_object_seen_otherwise_after_a_step_is_found_where_it_stood(seen, expected):
    before = {"tan_panel": observed("tan_panel", [0.6, 0.03, 0.23], DRAWER_FRONT),
              "brown_box": observed("brown_box", [0.77, 0.01, 0.17], CABINET)}
    objects = {"brown_box": before["brown_box"], **{name: observed(name, xyz, extents)
                                                    for name, (xyz, extents) in seen.items()}}
    assert role_binding(drawer_skill(), objects).get("tan_panel") is None      # by size alone: nothing
    assert role_binding(drawer_skill(), objects, before).get("tan_panel") == expected


def test_bound_objects_carry_the_plans_names_and_the_rest_keep_theirs():
    objects = {name: observed(name, [0.5, 0.0, 0.05], extents)
               for name, extents in {"purple_box": SMALL_BLOCK, "cyan_disc": PLATE, "red_box": BIG_CUBE}.items()}
    bound = bind_objects(pixel_skill(), objects)
    assert sorted(bound) == ["blue_disc", "red_box", "red_box (unbound)"]
    assert bound["red_box"].extents.tolist() == SMALL_BLOCK and bound["red_box"].label == "red_box"
    assert bound["red_box (unbound)"].extents.tolist() == BIG_CUBE


def test_a_recordings_instance_names_still_decide_over_size():
    skill = dataclasses.replace(pixel_skill(), steps=[block_step()],
                                object_sizes={"block": size_profile(SMALL_BLOCK), "plate": size_profile(PLATE)})
    objects = {"block": observed("block", [0.5, 0, 0.04], [0.06, 0.06, 0.06]),
               "cube": observed("cube", [0.4, 0, 0.03], SMALL_BLOCK),
               "plate": observed("plate", [0.6, 0, 0.01], PLATE)}
    assert role_binding(skill, objects) == {"block": "block", "plate": "plate"}


@pytest.mark.parametrize("role, name, better_than", [
    ("red_box", "purple_box", "red_cylinder"),      # the shape word counts, the colour only breaks ties
    ("red_box", "red_box_2", "blue_box"),            # ... which it does between equal shapes
    ("red_block", "red_block", "blue_block"),        # instance names (not made from a look) count whole
])
def test_role_quality_by_name(role, name, better_than):
    assert role_quality(role, name) > role_quality(role, better_than)


@pytest.mark.parametrize("across_scenes", [False, True])
def test_a_recoloured_instance_name_plays_the_role_only_across_scenes(across_scenes):
    # a demonstration's red_block in a scene that recolours it: the yellow block is the same kind and
    # may play it; within one scene's names (binding a plan's objects again) the own name decides,
    # even against a better size (the trials' blocks have other sizes than the planning scene's)
    own = role_quality("yellow_block", "yellow_block", [0.05, 0.05, 0.05], [0.04, 0.04, 0.04], across_scenes)
    other = role_quality("yellow_block", "blue_block", [0.05, 0.05, 0.05], [0.05, 0.05, 0.05], across_scenes)
    assert (other > own) == across_scenes


OPEN_BOX = {"similarity": 0.5, "objects": ["blue_box", "gripper", "yellow_box"],
            "role_sizes": {"yellow_box": size_profile([0.3, 0.36, 0.02]), "blue_box": size_profile(CABINET)},
            "steps": [{"description": "pull the yellow_box out of the blue_box", "phase": "manipulation",
                       "master": "blue_box", "slave": "yellow_box", "knowledge_key": "open box"}]}
BLOCK_ON_PLATE = {"similarity": 0.5, "objects": ["blue_disc", "gripper", "red_box"],
                  "role_sizes": {"red_box": size_profile(SMALL_BLOCK), "blue_disc": size_profile(PLATE)},
                  "steps": [{"description": "put the red_box on the blue_disc", "phase": "manipulation",
                             "master": "blue_disc", "slave": "red_box", "knowledge_key": "block on plate"}]}
# an unseen block-on-plate scene whose colours happen to spell the open-box task's names
SCENE = {"yellow_box": SMALL_BLOCK, "blue_box": BIG_CUBE, "cyan_disc": PLATE}


@pytest.mark.parametrize("with_sizes, expected", [(True, "block on plate"), (False, "open box")])
def test_sizes_in_view_choose_the_plan_that_colour_names_would_miss(with_sizes, expected):
    numbers = {"candidates": [OPEN_BOX, BLOCK_ON_PLATE]}
    if with_sizes:
        numbers["scene_sizes"] = {name: size_profile(extents) for name, extents in SCENE.items()}
    answer = make_reasoner("geometric").answer(q.HighLevelPlan(numbers=numbers, instruction="do it",
                                                               scene_objects=sorted(SCENE)))
    assert [step.knowledge_key for step in answer.steps] == [expected]
    if with_sizes:
        assert answer.object_mapping["red_box"] == "yellow_box" and answer.object_mapping["blue_disc"] == "cyan_disc"


def test_role_sizes_come_from_the_demonstrations_behind_a_plans_entries():
    step = block_step()
    bank = KnowledgeBank(grasp={step.grasp.description: step.grasp},
                         manipulation={step.manipulation.description: step.manipulation})
    steps = [{"description": "grasp the block", "phase": "grasp", "master": "block", "slave": "gripper",
              "knowledge_key": "grasp the block"},
             {"description": "put the block on the plate", "phase": "manipulation", "master": "plate",
              "slave": "block", "knowledge_key": "put the block on the plate"}]
    assert role_sizes(bank, steps) == {"block": size_profile(SMALL_BLOCK), "plate": size_profile(PLATE)}


def test_a_role_moved_in_the_plan_is_sized_as_moved_not_as_what_another_is_put_on():
    # the tower's first block, seen with the next block coming down on it, is twice its size as a master
    step = block_step()
    onto = dataclasses.replace(step.manipulation, slave="second_block", master="block",
                               description="put the second_block on the block",
                               demos=[dataclasses.replace(step.manipulation.demos[0],
                                                          master_extents=[0.1, 0.05, 0.09])])
    bank = KnowledgeBank(grasp={step.grasp.description: step.grasp},
                         manipulation={step.manipulation.description: step.manipulation, onto.description: onto})
    steps = [{"description": "grasp the block", "phase": "grasp", "master": "block", "slave": "gripper",
              "knowledge_key": "grasp the block"},
             {"description": "put the block on the plate", "phase": "manipulation", "master": "plate",
              "slave": "block", "knowledge_key": "put the block on the plate"},
             {"description": onto.description, "phase": "manipulation", "master": "block",
              "slave": "second_block", "knowledge_key": onto.description}]
    sizes = role_sizes(bank, steps)
    assert sizes["block"] == size_profile(SMALL_BLOCK)
    assert sizes["plate"] == size_profile(PLATE)           # never moved: as the master it is


# ---- frames turned as demonstrated -------------------------------------------------------------
KNIFE = [0.25, 0.028, 0.017]


def yawed(label: str, xyz, extents, yaw: float) -> ObjectProperties:
    return ObjectProperties(label, yaw_matrix(yaw, xyz), np.asarray(extents, float), 500)


def test_an_elongated_object_turned_past_45_degrees_gets_the_demonstrations_long_axis_as_x():
    # perception's +x faces the robot, which for a knife lying at 54 deg is its short axis
    seen = yawed("knife", [0.47, -0.18, 0.01], [0.028, 0.25, 0.017], np.radians(144.0))
    turned = oriented_as_demonstrated(seen, KNIFE)
    np.testing.assert_allclose(turned.extents, KNIFE)
    np.testing.assert_allclose(turned.T_world_object[:3, 3], seen.T_world_object[:3, 3])
    # of the two quarter turns, the one whose +x faces the robot base (at the origin) more
    x_axis = turned.T_world_object[:3, 0]
    assert x_axis[:2] @ -seen.T_world_object[:2, 3] > 0
    assert np.degrees(np.arctan2(x_axis[1], x_axis[0])) % 360 == pytest.approx(234.0)


@pytest.mark.parametrize("extents", [KNIFE, [0.05, 0.05, 0.05], [0.30, 0.25, 0.02]])
def test_a_frame_that_matches_or_is_nearly_square_stays_as_perceived(extents):
    seen = yawed("object", [0.5, 0.1, 0.02], extents, 0.3)
    assert oriented_as_demonstrated(seen, [0.30, 0.22, 0.02] if extents[0] == 0.30 else extents) is seen


def test_a_steps_slave_and_master_are_turned_and_other_objects_left_alone():
    step = block_step()
    board = [0.32, 0.18, 0.02]
    step = dataclasses.replace(
        step, grasp=dataclasses.replace(step.grasp, demos=[dataclasses.replace(d, extents=KNIFE) for d in step.grasp.demos]),
        manipulation=dataclasses.replace(step.manipulation, demos=[
            dataclasses.replace(d, master_extents=board) for d in step.manipulation.demos]))
    seen = {"block": yawed("block", [0.45, -0.2, 0.01], [0.028, 0.25, 0.017], np.radians(144.0)),
            "plate": yawed("plate", [0.6, 0.05, 0.01], [0.18, 0.32, 0.02], np.radians(100.0)),
            "bar": yawed("bar", [0.7, -0.3, 0.01], [0.027, 0.107, 0.025], 0.6)}
    out = step_objects_oriented(step, seen)
    np.testing.assert_allclose(out["block"].extents, KNIFE)
    np.testing.assert_allclose(out["plate"].extents, board)
    assert out["bar"] is seen["bar"]


# ---- a pair seen as one object ------------------------------------------------------------------
FRAME, DOOR = [0.14, 0.44, 0.40], [0.05, 0.32, 0.33]
DOOR_IN_FRAME = [0.02, 0.0, -0.01]         # the door's centre in the frame's, as demonstrated


def door_skill() -> AdaptedSkill:
    """open the door: the door (slave) turns relative to its frame (master); the demo began closed."""
    step = block_step()
    demo = dataclasses.replace(step.manipulation.demos[0], keypoints=[[*DOOR_IN_FRAME, 0.0, 0.0, 0.0, 1.0]] * 3,
                               slave_extents=DOOR, master_extents=FRAME)
    step = dataclasses.replace(step, slave="door", master="frame",
                               manipulation=dataclasses.replace(step.manipulation, demos=[demo]))
    return AdaptedSkill("open the door", "open the door", 0.9, {}, [step], "geometric",
                        {"door": size_profile(DOOR), "frame": size_profile(FRAME)})


def test_a_pair_is_cut_out_of_one_object_as_demonstrated_and_scaled_to_it():
    pair = DemonstratedPair.of(door_skill().steps[0].manipulation.demos)
    np.testing.assert_allclose(pair.union_extents, FRAME)         # the door lies within its frame
    whole = yawed("blue_panel", [0.7, 0.0, 0.22], np.multiply(FRAME, 1.1), 0.0)
    master, slave = carve_pair(pair, whole, "blue_panel part")
    np.testing.assert_allclose(master.extents, np.multiply(FRAME, 1.1))
    np.testing.assert_allclose(slave.extents, np.multiply(DOOR, 1.1))
    np.testing.assert_allclose(slave.T_world_object[:3, 3], [0.7 + 0.022, 0.0, 0.22 - 0.011])
    assert slave.label == "blue_panel part" and master.label == "blue_panel"


POST, BALL = [0.05, 0.05, 0.046], [0.025, 0.02, 0.014]
BALL_ON_POST = [0.0, 0.0, 0.117]           # the ball's top cap over the post's foot, as a top view sees them


def ball_on_post_pair() -> DemonstratedPair:
    demo = dataclasses.replace(block_step().manipulation.demos[0], keypoints=[[*BALL_ON_POST, 0.0, 0.0, 0.0, 1.0]] * 3,
                               slave_extents=BALL, master_extents=POST)
    return DemonstratedPair.of([demo], round_slave=True)


@pytest.mark.parametrize("scale, fits", [(1.0, True), (0.8, True), (1.3, True), (2.0, False)])
def test_a_pair_rescaled_as_unseen_scenes_rescale_objects_still_fits(scale, fits):
    # an unseen scene scales the target 0.8..1.3: its ball and post, seen as one object, are still the
    # pair; an object twice the size is something else
    pair = ball_on_post_pair()
    whole = yawed("pink_cylinder", [0.5, 0.0, 0.08], pair.union_extents * scale, 0.0)
    assert (pair.fit(whole) >= CARVE_MIN_QUALITY) is fits


def test_a_pair_of_other_proportions_does_not_fit_whatever_its_scale():
    pair = ball_on_post_pair()
    block = yawed("pink_box", [0.5, 0.0, 0.03], [0.06, 0.06, 0.06], 0.0)
    assert pair.fit(block) < CARVE_MIN_QUALITY


def test_a_carved_slave_keeps_its_place_in_the_wholes_box_per_axis():
    # the view shows the target's foot whole (wider than the demonstration's view of it) and the target
    # 1.2 times as tall: the ball's cap stays at the top of the box, not where one scale would put it
    pair = ball_on_post_pair()
    union = pair.union_extents
    whole = yawed("pink_cylinder", [0.5, 0.1, 0.09], [union[0] * 1.4, union[1] * 1.4, union[2] * 1.2], 0.0)
    master, slave = carve_pair(pair, whole, "pink_cylinder part")
    scale = (1.4 * 1.4 * 1.2) ** (1 / 3)
    np.testing.assert_allclose(slave.extents, np.multiply(BALL, scale))      # the boxes keep their proportions
    top_of_whole = 0.09 + union[2] * 1.2 / 2
    assert BALL_ON_POST[2] + BALL[2] / 2 == pytest.approx(pair.union_hi[2])   # the cap ends the pair's box
    np.testing.assert_allclose(slave.T_world_object[:3, 3], [0.5, 0.1, top_of_whole - BALL[2] / 2 * 1.2], atol=1e-9)
    assert master.T_world_object[2, 3] == pytest.approx(0.09 - union[2] * 1.2 / 2 + POST[2] / 2 * 1.2)


LID, PAN = [0.18, 0.18, 0.035], [0.15, 0.29, 0.08]
LID_ON_PAN = [0.0, 0.055, 0.055]           # the lid's centre over the pan's, the handle along -y


@pytest.mark.parametrize("slave_label, round_slave", [("gray_cylinder", True), ("gray_disc", True),
                                                      ("gray_box", False), ("lid", False)])
def test_a_round_slave_turned_in_its_master_does_not_widen_the_pair(slave_label, round_slave):
    step = block_step()
    lid_yaw = 0.6                           # a lid lies on its pan at any yaw
    demo = dataclasses.replace(step.manipulation.demos[0],
                               keypoints=[[*LID_ON_PAN, 0.0, 0.0, np.sin(lid_yaw / 2), np.cos(lid_yaw / 2)]] * 3,
                               slave_extents=LID, master_extents=PAN)
    record = dataclasses.replace(step.manipulation, slave=slave_label, demos=[demo])
    pair = DemonstratedPair.of_constraint(record)
    # the pan and its lid, as a view sees them together: the lid's disc and the pan's handle side
    seen_as_one = [0.18, 0.29 / 2 + 0.055 + 0.09, 0.08 / 2 + 0.055 + 0.0175]
    if round_slave:
        np.testing.assert_allclose(pair.union_extents, seen_as_one, atol=1e-9)
    else:                                   # a box turned by that yaw does reach past the disc
        assert pair.union_extents[0] > 0.18 * (np.cos(lid_yaw) + np.sin(lid_yaw)) - 1e-9


@pytest.mark.parametrize("lid_side", [1.0, -1.0])
def test_a_pair_cut_out_of_one_object_puts_the_slave_at_the_end_its_points_fill(lid_side):
    step = block_step()
    demo = dataclasses.replace(step.manipulation.demos[0], keypoints=[[*LID_ON_PAN, 0.0, 0.0, 0.0, 1.0]] * 3,
                               slave_extents=LID, master_extents=PAN)
    pair = DemonstratedPair.of([demo], round_slave=True)
    centre = [0.6, 0.0, 0.06]
    whole = yawed("gray_cylinder", centre, pair.union_extents, 0.0)
    _, as_framed = carve_pair(pair, whole, "gray_cylinder part")
    lid_y = as_framed.T_world_object[1, 3]
    # the view: the lid's top where the demonstrations had it, or at the other end (the handle the other way)
    u, v = np.meshgrid(np.linspace(-0.08, 0.08, 9), np.linspace(-0.08, 0.08, 9))
    lid_top = np.stack([centre[0] + u.ravel(), lid_side * lid_y + v.ravel(),
                        np.full(u.size, as_framed.T_world_object[2, 3] + 0.01)], axis=1)
    handle = np.stack([np.full(9, centre[0]), -lid_side * np.linspace(0.06, 0.14, 9), np.full(9, 0.07)], axis=1)
    master, slave = carve_pair(pair, whole, "gray_cylinder part", cloud=np.vstack([lid_top, handle]))
    np.testing.assert_allclose(slave.T_world_object[:3, 3], [centre[0], lid_side * lid_y, as_framed.T_world_object[2, 3]],
                               atol=1e-9)
    # the master turned with it: the lid is where the demonstrations had it in the master's frame
    np.testing.assert_allclose((np.linalg.inv(master.T_world_object) @ slave.T_world_object)[:3, 3],
                               np.multiply(LID_ON_PAN, np.linalg.norm(slave.extents) / np.linalg.norm(LID)), atol=1e-9)


@pytest.mark.parametrize("seen, expected", [
    # door and frame of one colour: one object of the frame's size plays both
    ({"blue_panel": FRAME, "red_box": BIG_CUBE}, {"door": "blue_panel part", "frame": "blue_panel"}),
    # both seen apart at their sizes: bound as they are, nothing cut
    ({"white_panel": DOOR, "brown_panel": FRAME}, {"door": "white_panel", "frame": "brown_panel"}),
    # both seen apart, the door half hidden (by the arm): still the door, nothing cut
    ({"door": [0.05, 0.2, 0.2], "frame": FRAME}, {"door": "door", "frame": "frame"}),
])
def test_a_steps_pair_seen_as_one_object_is_cut_in_two_and_pairs_seen_apart_are_not(seen, expected):
    skill = door_skill()
    objects = {name: observed(name, [0.7, 0.0, 0.2], extents) for name, extents in seen.items()}
    carved_objects, binding, carved = carve_demonstrated_parts(skill, objects, role_binding(skill, objects))
    assert binding == expected
    assert set(carved) == ({"blue_panel part"} if "blue_panel" in seen else set())
    assert set(carved_objects) == set(objects) | set(carved)


def cut_pair_skill(instruction: str, whole: str, start, slave_extents, master_extents,
                   demonstrated: tuple[str, str]) -> AdaptedSkill:
    """``instruction``'s one step, planned on a scene that showed its slave and master as one object,
    ``whole``: the slave is the part cut out of it. The demos (slave and master ``demonstrated``) began
    with the slave at ``start`` in the master."""
    step = block_step()
    demo = dataclasses.replace(step.manipulation.demos[0], keypoints=[[*start, 0.0, 0.0, 0.0, 1.0]] * 3,
                               slave_extents=slave_extents, master_extents=master_extents)
    step = dataclasses.replace(step, slave=f"{whole} part", master=whole,
                               manipulation=dataclasses.replace(step.manipulation, slave=demonstrated[0],
                                                                master=demonstrated[1], demos=[demo]))
    return AdaptedSkill(instruction, instruction, 0.9, {}, [step], "geometric",
                        {f"{whole} part": size_profile(slave_extents), whole: size_profile(master_extents)})


def lid_on_pan_skill() -> AdaptedSkill:
    """take the lid off the saucepan, planned on a scene that showed the lid and its pan as one object."""
    return cut_pair_skill("take the lid off the saucepan", "green_disc", LID_ON_PAN, LID, PAN,
                          ("gray_cylinder", "black_panel"))


def box_cloud(low, high, step_m: float = 0.005) -> np.ndarray:
    """Points filling the axis-aligned box from ``low`` to ``high``, ``step_m`` apart."""
    axes = [np.arange(lo, hi + 1e-9, step_m) for lo, hi in zip(low, high)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def lid_and_pan_pieces(apart_m: float) -> dict[str, np.ndarray]:
    """A view of a gray lid on a red saucepan (its body under the lid along +y, its handle along -y):
    the lid, the pan's front wall below the lid's rim and the handle past a depth step, ``apart_m``
    moved off the lid along +x."""
    off = np.array([apart_m, 0.0, 0.0])
    return {"gray_cylinder": box_cloud([0.51, -0.035, 0.0775], [0.69, 0.145, 0.1125]),
            "red_cylinder": box_cloud(np.add([0.655, -0.025, 0.0], off), np.add([0.675, 0.135, 0.07], off)),
            "red_panel": box_cloud(np.add([0.585, -0.145, 0.055], off), np.add([0.615, -0.045, 0.07], off))}


@pytest.mark.parametrize("apart_m, joined", [(0.0, True), (0.06, False)])
def test_a_pair_cut_out_of_one_object_and_seen_apart_is_joined_from_the_pieces_that_touch(apart_m, joined):
    # planned where the lid and its pan were one green object; here the lid is gray and the pan red,
    # seen as a wall and a handle: the lid plays the part, and the pan is what touches the lid
    skill = lid_on_pan_skill()
    clouds = lid_and_pan_pieces(apart_m)
    objects = {name: estimate_properties(name, points) for name, points in clouds.items()}
    binding = role_binding(skill, objects)
    assert binding == {"green_disc part": "gray_cylinder"}          # nothing plays the whole
    carved_objects, binding, carved = carve_demonstrated_parts(skill, objects, binding, clouds)
    if not joined:
        assert binding == {"green_disc part": "gray_cylinder"} and not carved
        return
    assert binding == {"green_disc part": "gray_cylinder", "green_disc": "green_disc (joined)"}
    assert carved == {"green_disc (joined)": "red_cylinder"}         # the largest piece joined
    pan = carved_objects["green_disc (joined)"]
    np.testing.assert_allclose(sorted(pan.extents), sorted(PAN), atol=0.01)
    # the lid stands where the demonstrations had it on its pan
    lid_in_pan = np.linalg.inv(pan.T_world_object) @ carved_objects["gray_cylinder"].T_world_object
    np.testing.assert_allclose(np.abs(lid_in_pan[:3, 3]), np.abs(LID_ON_PAN), atol=0.012)


def test_a_whole_seen_in_pieces_is_joined_and_the_part_cut_out_of_it():
    # planned where the target's ball and post were one object; here the post is seen, and the ball
    # above a gap (its stem hidden) is an object of its own, too tall to be the ball: both are joined
    step = dataclasses.replace(block_step(), slave="pink_cylinder part", master="pink_cylinder",
                               manipulation=dataclasses.replace(block_step().manipulation,
                                                                demos=[dataclasses.replace(
                                                                    block_step().manipulation.demos[0],
                                                                    keypoints=[[*BALL_ON_POST, 0.0, 0.0, 0.0, 1.0]] * 3,
                                                                    slave_extents=BALL, master_extents=POST)]))
    skill = AdaptedSkill("reach the target", "reach the target", 0.9, {}, [step], "geometric",
                         {"pink_cylinder part": size_profile(BALL), "pink_cylinder": size_profile([0.05, 0.05, 0.07])})
    clouds = {"green_cylinder": box_cloud([0.49, -0.025, 0.0], [0.54, 0.025, 0.07]),
              "green_cylinder_2": box_cloud([0.5, -0.0125, 0.09], [0.53, 0.0125, 0.14])}
    objects = {name: estimate_properties(name, points) for name, points in clouds.items()}
    assert role_binding(skill, objects) == {"pink_cylinder": "green_cylinder"}
    carved_objects, binding, carved = carve_demonstrated_parts(skill, objects, role_binding(skill, objects), clouds)
    assert binding == {"pink_cylinder": "pink_cylinder (joined)", "pink_cylinder part": "pink_cylinder part (joined)"}
    assert carved == {"pink_cylinder (joined)": "green_cylinder", "pink_cylinder part (joined)": "green_cylinder"}
    ball = carved_objects["pink_cylinder part (joined)"]
    assert ball.T_world_object[2, 3] + ball.extents[2] / 2 == pytest.approx(0.14, abs=0.01)    # atop the union


SEAT, BOWL = [0.30, 0.22, 0.015], [0.26, 0.22, 0.16]
SEAT_ON_BOWL = [0.0, 0.0, 0.0875]          # the seat's centre over the bowl's, as demonstrated
# a toilet of one colour, its bowl centred at x 0.6 (the front, -x, faces the robot), the seat on it
BOWL_POINTS = box_cloud([0.47, -0.11, 0.0], [0.73, 0.11, 0.16])
SEAT_POINTS = box_cloud([0.45, -0.11, 0.16], [0.75, 0.11, 0.175])
TANKS = {"behind": box_cloud([0.75, -0.12, 0.0], [0.82, 0.12, 0.35]),      # where a toilet has it
         "left": box_cloud([0.47, 0.11, 0.0], [0.73, 0.18, 0.35])}          # a pair with a column at its side


def seat_skill() -> AdaptedSkill:
    """lift the toilet seat, planned on a scene that showed the seat and its bowl as one object."""
    return cut_pair_skill("lift the toilet seat", "blue_box", SEAT_ON_BOWL, SEAT, BOWL, ("green_box", "gray_bar"))


@pytest.mark.parametrize("tank", sorted(TANKS))
def test_a_pair_that_is_one_end_of_a_bigger_object_is_cut_from_that_end(tank):
    # the tank is of the bowl's colour: the object is the pair and a column standing beside it, too big
    # for the pair as a whole; the end without the column is the pair
    skill = seat_skill()
    clouds = {"red_box": np.vstack([BOWL_POINTS, SEAT_POINTS, TANKS[tank]])}
    objects = {name: estimate_properties(name, points) for name, points in clouds.items()}
    pair = DemonstratedPair.of_constraint(skill.steps[0].manipulation)
    assert pair.fit(objects["red_box"]) < CARVE_MIN_QUALITY
    binding = role_binding(skill, objects)
    assert binding == {"blue_box": "red_box"}                 # the part played by nothing
    carved_objects, binding, carved = carve_demonstrated_parts(skill, objects, binding, clouds)
    assert binding == {"blue_box": "red_box", "blue_box part": "red_box part"}
    assert carved == {"red_box part": "red_box"}
    seat, bowl = carved_objects["red_box part"], carved_objects["red_box"]
    np.testing.assert_allclose(seat.T_world_object[:3, 3], [0.6, 0.0, 0.1675], atol=0.01)
    np.testing.assert_allclose(bowl.T_world_object[:3, 3], [0.6, 0.0, 0.08], atol=0.01)
    np.testing.assert_allclose(sorted(bowl.extents), sorted(BOWL), atol=0.015)


def surface_view(low, high) -> np.ndarray:
    """What a camera facing +x from the robot sees of a box: its top and its front (-x) face."""
    return np.vstack([box_cloud([low[0], low[1], high[2]], high), box_cloud(low, [low[0], high[1], high[2]])])


def test_a_pair_that_fits_a_bigger_object_only_by_its_scale_is_cut_from_the_end_its_slave_fills():
    # a lower tank: toilet and tank fit the pair scaled up, but the seat cut from the whole would lie
    # at the tank's top, where the view has only the tank's lid; the seat is at the other end
    skill = seat_skill()
    points = np.vstack([SEAT_POINTS, surface_view([0.47, -0.11, 0.0], [0.73, 0.11, 0.16]),
                        surface_view([0.75, -0.12, 0.0], [0.83, 0.12, 0.27])])
    objects = {"red_box": estimate_properties("red_box", points)}
    pair = DemonstratedPair.of_constraint(skill.steps[0].manipulation)
    assert pair.fit(objects["red_box"]) >= CARVE_MIN_QUALITY
    assert carve_pair(pair, objects["red_box"], "red_box part", points)[1].T_world_object[2, 3] > 0.25
    carved_objects, binding, _ = carve_demonstrated_parts(skill, objects, role_binding(skill, objects),
                                                          {"red_box": points})
    assert binding == {"blue_box": "red_box", "blue_box part": "red_box part"}
    np.testing.assert_allclose(carved_objects["red_box part"].T_world_object[:3, 3], [0.6, 0.0, 0.1675], atol=0.01)


def test_an_object_the_pairs_size_is_cut_whole_not_at_an_end():
    pair = DemonstratedPair.of_constraint(seat_skill().steps[0].manipulation)
    points = np.vstack([BOWL_POINTS, SEAT_POINTS])
    whole = estimate_properties("red_box", points)
    assert pair.fit(whole) >= CARVE_MIN_QUALITY
    assert pair_sized_end(pair, whole, points) is None


def test_an_object_no_end_of_which_is_the_pairs_size_is_not_cut():
    pair = DemonstratedPair.of_constraint(seat_skill().steps[0].manipulation)
    points = box_cloud([0.4, -0.3, 0.0], [0.8, 0.3, 0.05], step_m=0.01)     # a low wide slab
    assert pair_sized_end(pair, estimate_properties("red_box", points), points) is None


@pytest.mark.parametrize("name", ["gray_cylinder", "green_cylinder", "green_disc", "red_box"])
def test_a_part_looks_like_what_it_was_cut_out_of(name):
    sizes = size_profile(LID), size_profile([0.16, 0.07, 0.065])
    assert role_quality("green_disc part", name, *sizes) == role_quality("green_disc", name, *sizes)


@pytest.mark.parametrize("scene, expected", [
    ({"blue_panel": FRAME, "red_box": BIG_CUBE}, {"door": "blue_panel", "frame": "blue_panel"}),
    ({"white_panel": DOOR, "brown_panel": FRAME}, {"door": "white_panel", "frame": "brown_panel"}),
])
def test_the_planner_maps_both_roles_of_a_pair_to_one_object_only_where_that_fits_clearly_better(scene, expected):
    sizes = {name: size_profile(extents) for name, extents in scene.items()}
    matched = match_roles_or_pairs(["door", "frame"], sorted(scene), door_skill().object_sizes, sizes,
                                   [["door", "frame", size_profile(FRAME)]], across_scenes=True)
    assert {role: name for role, (name, _) in matched.items()} == expected


# ---- a role cut out of an object stays that part ----------------------------------------------
RIM_START = [[0.08, 0.0, 0.032, 0.0, 0.0, 0.0, 1.0]] * 3     # the first block began at the plate's rim


def test_a_role_cut_out_of_an_object_is_that_part_at_the_later_steps():
    # the tower's first block stood against the plate of its colour: one object, both roles of the first
    # step mapped to it; the second block then goes on the part cut out for the first, not on the plate
    from types import SimpleNamespace

    from vlmimic_pipeline.adaptation.planning import adapt_skill

    base = block_step()
    first = dataclasses.replace(base.manipulation, slave="red_box", master="blue_disc",
                                description="put the red_box on the blue_disc",
                                demos=[dataclasses.replace(d, keypoints=RIM_START) for d in base.manipulation.demos])
    second = dataclasses.replace(base.manipulation, slave="green_box", master="red_box",
                                 description="put the green_box on the red_box")
    bank = KnowledgeBank(grasp={base.grasp.description: base.grasp},
                         manipulation={record.description: record for record in (first, second)})

    def steps(names: dict) -> list[dict]:
        out = []
        for record in (first, second):
            slave, master = names.get(record.slave, record.slave), names.get(record.master, record.master)
            out += [{"description": base.grasp.description, "phase": "grasp", "master": slave, "slave": "gripper",
                     "knowledge_key": base.grasp.description},
                    {"description": record.description, "phase": "manipulation", "master": master, "slave": slave,
                     "knowledge_key": record.description}]
        return out

    mapping = {"red_box": "blue_disc", "blue_disc": "blue_disc", "green_box": "yellow_box", "gripper": "gripper"}
    bank.retrieve_tasks = lambda instruction: [{"task": "stack the tower", "steps": steps({}), "similarity": 0.9,
                                                "objects": ["blue_disc", "green_box", "gripper", "red_box"]}]
    reasoner = SimpleNamespace(name="scripted", answer=lambda query: q.HighLevelPlanAnswer(
        steps=steps(mapping), object_mapping=mapping))
    pair = DemonstratedPair.of(first.demos)
    seen = {"blue_disc": observed("blue_disc", [0.6, 0.0, 0.03], pair.union_extents),
            "yellow_box": observed("yellow_box", [0.4, 0.2, 0.025], SMALL_BLOCK)}
    skill = adapt_skill(bank, "stack the blocks on the plate", seen, reasoner)
    assert [(s.slave, s.master) for s in skill.steps] == [("blue_disc part", "blue_disc"),
                                                          ("yellow_box", "blue_disc part")]


def colour_asked_skill() -> AdaptedSkill:
    """`pixel_skill` planned for "put the purple block on the plate": the block is the first object the
    instruction mentions, the plate the second."""
    skill = pixel_skill()
    skill.instruction = "put the purple block on the plate"
    skill.mention_of = {"red_box": 0, "blue_disc": 1}
    return skill


@pytest.mark.parametrize("instruction, expected", [
    # this scene's instruction asks for the black block: the scaled-down one, not the cube of the plan's size
    ("put the black block on the plate", "black_box"),
    ("put the cyan block on the plate", "cyan_box"),
    # an instruction of other words tells nothing by order: size alone decides
    ("put the black block on the plate next to the cup", "cyan_box"),
])
def test_a_scenes_instruction_says_which_object_plays_a_role(instruction, expected):
    objects = {"black_box": observed("black_box", [0.5, 0.1, 0.02], [0.034, 0.034, 0.034]),
               "cyan_box": observed("cyan_box", [0.4, -0.1, 0.02], SMALL_BLOCK),
               "white_disc": observed("white_disc", [0.6, 0.0, 0.005], PLATE)}
    binding = role_binding(colour_asked_skill(), objects, instruction=instruction)
    assert binding == {"red_box": expected, "blue_disc": "white_disc"}


def test_which_mention_plays_a_role_survives_the_round_trip():
    skill = colour_asked_skill()
    again = AdaptedSkill.from_dict(skill.as_dict())
    assert again.mention_of == {"red_box": 0, "blue_disc": 1}
    assert again.asked_in("put the green block on the plate")["red_box"].colour == "green"
    assert again.asked_in("pick up the green block") == {}


GELATIN_BOX, SOUP_CAN = [0.071, 0.026, 0.082], [0.066, 0.066, 0.094]


def pool_object_skill() -> AdaptedSkill:
    """`pixel_skill` planned on a scene whose block was a red gelatin box, from demonstrations of a
    cube: the plan's size is the box's, the demonstrated one the cube's."""
    skill = pixel_skill()
    skill.instruction = "put the red gelatin box on the plate"
    skill.mention_of = {"red_box": 0, "blue_disc": 1}
    skill.object_sizes = {**skill.object_sizes, "red_box": size_profile(GELATIN_BOX)}
    skill.demonstrated_sizes = {"red_box": size_profile([0.06, 0.06, 0.07]), "blue_disc": size_profile(PLATE)}
    return skill


@pytest.mark.parametrize("instruction, expected", [
    # the kind of object planned on: the planned size finds it
    ("put the red gelatin box on the plate", "red_box"),
    # another kind, of the same colour: the planned size is the other object's, so the demonstrated one counts
    ("put the red tomato soup can on the plate", "red_cylinder"),
])
def test_an_instruction_naming_another_kind_of_object_looks_for_it_by_the_demonstrated_size(instruction, expected):
    skill = pool_object_skill()
    objects = {"red_box": observed("red_box", [0.5, 0.1, 0.04], GELATIN_BOX),
               "red_cylinder": observed("red_cylinder", [0.4, -0.1, 0.05], SOUP_CAN),
               "white_disc": observed("white_disc", [0.6, 0.0, 0.005], PLATE)}
    assert role_binding(skill, objects, instruction=instruction) == {"red_box": expected, "blue_disc": "white_disc"}
    # a new colour of the same kind keeps the planned size
    assert skill.reference_sizes("put the green gelatin box on the plate") == skill.object_sizes
    again = AdaptedSkill.from_dict(skill.as_dict())
    assert again.reference_sizes(instruction) == skill.reference_sizes(instruction)


def test_the_plan_maps_the_role_to_the_object_the_instruction_names():
    """The geometric reasoner reads "the purple block" as the demonstration's red_box: the purple block
    plays it, though a red cube of the demonstrated size stands beside it."""
    from vlmimic_pipeline.adaptation.planning import adapt_skill

    base = block_step()
    record = dataclasses.replace(base.manipulation, slave="red_box", master="blue_disc",
                                 description="put the red_box on the blue_disc")
    grasp = dataclasses.replace(base.grasp, object="red_box", description="grasp the red_box")
    bank = KnowledgeBank(grasp={grasp.description: grasp}, manipulation={record.description: record})
    steps = [{"description": grasp.description, "phase": "grasp", "master": "red_box", "slave": "gripper",
              "knowledge_key": grasp.description},
             {"description": record.description, "phase": "manipulation", "master": "blue_disc",
              "slave": "red_box", "knowledge_key": record.description}]
    bank.retrieve_tasks = lambda instruction: [
        {"task": "put the red_box on the blue_disc", "steps": steps, "similarity": 0.5,
         "objects": ["blue_disc", "gripper", "red_box"], "instructions": ["put the red_box on the blue_disc"]}]
    seen = {"purple_box": observed("purple_box", [0.5, 0.1, 0.02], [0.036, 0.036, 0.036]),
            "red_box": observed("red_box", [0.4, -0.1, 0.02], SMALL_BLOCK),
            "cyan_disc": observed("cyan_disc", [0.6, 0.0, 0.005], PLATE)}
    skill = adapt_skill(bank, "put the purple block on the plate", seen, make_reasoner("geometric"))
    assert [(s.slave, s.master) for s in skill.steps] == [("purple_box", "cyan_disc")]
    assert skill.mention_of == {"purple_box": 0, "cyan_disc": 1}
    # the demonstrated sizes of the roles each object plays, for a scene that names another kind
    assert skill.demonstrated_sizes == {"purple_box": role_sizes(bank, steps)["red_box"],
                                        "cyan_disc": role_sizes(bank, steps)["blue_disc"]}


# ---- a tower's blocks among distractor cubes ----------------------------------------------------
DEMONSTRATED_BLOCK = size_profile([0.045, 0.045, 0.04])


def tower_skill(demonstrated: bool = True) -> AdaptedSkill:
    """Three blocks stacked on a plate, planned on a scene whose blocks measured 4.5 to 4.9 cm (an unseen
    scene scales each block 0.9..1.1); the demonstrations' blocks were 4.5 cm, where ``demonstrated``."""
    steps = [dataclasses.replace(block_step(), slave=slave, master=master)
             for slave, master in (("red_box", "blue_disc"), ("yellow_box", "red_box"), ("blue_box", "yellow_box"))]
    sizes = {"red_box": size_profile([0.049, 0.049, 0.042]), "yellow_box": size_profile([0.046, 0.046, 0.041]),
             "blue_box": size_profile([0.045, 0.045, 0.038]), "blue_disc": size_profile(PLATE)}
    skill = AdaptedSkill("stack the blocks on the plate", "put the red_box on the blue_disc", 0.9,
                         {name: name for name in sizes}, steps, "geometric", sizes)
    if demonstrated:
        skill.demonstrated_sizes = {**{name: DEMONSTRATED_BLOCK for name in ("red_box", "yellow_box", "blue_box")},
                                    "blue_disc": size_profile(PLATE)}
    return skill


def tower_scene() -> dict[str, ObjectProperties]:
    """The tower's three blocks drawn at 4.1 to 4.3 cm, two red 5.4 cm cubes beside them, a plate."""
    cube = [0.054, 0.054, 0.048]
    return {"blue_disc": observed("blue_disc", [0.6, 0.0, 0.005], PLATE),
            "red_box": observed("red_box", [0.76, 0.1, 0.024], cube),
            "red_box_2": observed("red_box_2", [0.76, -0.1, 0.024], cube),
            "yellow_box": observed("yellow_box", [0.4, 0.2, 0.02], [0.041, 0.04, 0.035]),
            "blue_box": observed("blue_box", [0.4, -0.2, 0.02], [0.041, 0.041, 0.036]),
            "red_box_3": observed("red_box_3", [0.5, 0.22, 0.02], [0.043, 0.043, 0.037])}


@pytest.mark.parametrize("demonstrated, red_block", [(True, "red_box_3"), (False, "red_box")])
def test_a_step_object_is_found_at_its_demonstrated_size_where_that_fits_better_than_the_planned_one(
        demonstrated, red_block):
    # the red block was planned at 4.9 cm: a 5.4 cm red cube fits that better than the 4.3 cm red block
    # does, but not the 4.5 cm the demonstrations' block measured
    binding = role_binding(tower_skill(demonstrated), tower_scene())
    assert binding["red_box"] == red_block
    assert binding["blue_disc"] == "blue_disc"
    if demonstrated:
        assert set(binding.values()) == {"blue_disc", "yellow_box", "blue_box", "red_box_3"}


BLOCK_LEFT = observed("red_box", [0.6, 0.0, 0.032], [0.045, 0.045, 0.04])     # set on the plate by the robot


@pytest.mark.parametrize("seen, binding, expected", [
    # the plate and the block on it are one object now (the tower's pixels joined the plate's): it is still there
    ({"blue_cylinder": observed("blue_cylinder", [0.6, 0.0, 0.03], [0.178, 0.17, 0.06]),
      "red_box_2": observed("red_box_2", [0.4, 0.2, 0.025], [0.054, 0.054, 0.048])},
     {"red_box": "red_box_2", "blue_disc": "blue_cylinder"}, {"red_box"}),
    # seen where it was left: the binding stands
    ({"red_box": observed("red_box", [0.6, 0.005, 0.032], [0.045, 0.045, 0.04])}, {"red_box": "red_box"}, set()),
    # nothing holds the spot any more: gone, not hidden
    ({"red_box_2": observed("red_box_2", [0.4, 0.2, 0.025], [0.054, 0.054, 0.048])}, {"red_box": "red_box_2"},
     set()),
], ids=["hidden-in-the-plate", "seen-there", "gone"])
def test_an_object_left_where_another_now_covers_it_is_still_there(seen, binding, expected):
    left = covered_where_left(binding, seen, {"red_box": BLOCK_LEFT})
    assert set(left) == expected
    assert all(left[role] is BLOCK_LEFT for role in left)
