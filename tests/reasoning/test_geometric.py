"""The offline geometric reasoner, the reasoner registry and the typed queries, on hand-written numbers."""

from __future__ import annotations

import re
from typing import ClassVar

import numpy as np
import pytest
from pydantic import BaseModel
from scipy.spatial.transform import Rotation

from vlmimic_pipeline.geometry import make_matrix
from vlmimic_pipeline.reasoning import queries as q
from vlmimic_pipeline.reasoning.geometric import GeometricReasoner, actions_of, shown_actions
from vlmimic_pipeline.reasoning.protocol import REASONERS, Reasoner, make_reasoner
from vlmimic_pipeline.skills.families import motion_features
from vlmimic_pipeline.skills.grasp import grasp_features

IDENTITY_Q = [0.0, 0.0, 0.0, 1.0]


@pytest.fixture(scope="module")
def reasoner() -> GeometricReasoner:
    return make_reasoner("geometric")


# ---- registry ----------------------------------------------------------------------------------
def test_make_reasoner_builds_the_geometric_backend():
    backend = make_reasoner("geometric", grasp_eps=0.3)
    assert isinstance(backend, GeometricReasoner)
    assert isinstance(backend, Reasoner)
    assert backend.name == "geometric"
    assert backend.is_vlm is False
    assert backend.grasp_eps == 0.3
    assert "geometric" in REASONERS


def test_make_reasoner_rejects_unknown_names_listing_the_known_ones():
    with pytest.raises(ValueError, match=r"unknown reasoner 'nope'; known: .*geometric"):
        make_reasoner("nope")


class UnansweredQuery(q.Query):
    template: ClassVar[str] = "task_recognition.v1"
    Answer: ClassVar[type[BaseModel]] = q.TaskRecognitionAnswer


def test_an_unknown_query_type_is_not_implemented(reasoner):
    with pytest.raises(NotImplementedError, match="UnansweredQuery"):
        reasoner.answer(UnansweredQuery())


# ---- prompts -----------------------------------------------------------------------------------
@pytest.mark.parametrize("query, expected", [
    (q.TaskRecognition(numbers={"objects": [{"label": "block"}]}), ['"label": "block"']),
    (q.SubtaskRecognition(numbers={"hand": "gripper"}, start_frame=12, end_frame=40, slave="block"),
     ["frames 12 to 40", '"block"', '"hand": "gripper"']),
    (q.GraspGrouping(numbers={"features": [[1.0]]}, object="mug"), ['"mug"']),
    (q.ManipulationConstraint(numbers={}, description="put the block on the plate", master="plate",
                              slave="block"), ['"block"', '"plate"', "put the block on the plate"]),
    (q.HighLevelPlan(numbers={}, instruction="open the drawer", scene_objects=["drawer", "cabinet"]),
     ['"open the drawer"', "drawer, cabinet"]),
])
def test_prompts_render_their_fields(query, expected):
    prompt = query.prompt()
    for text in expected:
        assert text in prompt
    assert not re.search(r"\{[a-z_]+\}", prompt)          # every placeholder was filled


# ---- task recognition --------------------------------------------------------------------------
def scene_object(label: str, first_min, first_max, last_min=None, last_max=None) -> dict:
    """One object of TaskRecognition numbers, as grounding/task.py builds it."""
    last_min = first_min if last_min is None else last_min
    last_max = first_max if last_max is None else last_max
    first_centre = ((np.asarray(first_min) + np.asarray(first_max)) / 2).tolist()
    last_centre = ((np.asarray(last_min) + np.asarray(last_max)) / 2).tolist()
    return {"label": label, "first_min": list(first_min), "first_max": list(first_max), "first_centre": first_centre,
            "last_min": list(last_min), "last_max": list(last_max), "last_centre": last_centre,
            "moved_m": float(np.linalg.norm(np.subtract(last_centre, first_centre)))}


PLATE = scene_object("plate", [0.50, -0.10, 0.0], [0.70, 0.10, 0.02])
BLOCK_ONTO_PLATE = scene_object("block", [0.375, 0.075, 0.0], [0.425, 0.125, 0.05],
                                [0.575, -0.025, 0.02], [0.625, 0.025, 0.07])
BLOCK_BESIDE_PLATE = scene_object("block", [0.375, 0.075, 0.0], [0.425, 0.125, 0.05],
                                  [0.375, -0.2, 0.0], [0.425, -0.15, 0.05])
BLOCK_STILL = scene_object("block", [0.375, 0.075, 0.0], [0.425, 0.125, 0.05])
CABINET = scene_object("cabinet", [0.50, -0.20, 0.0], [0.80, 0.20, 0.40])
SAUCEPAN = scene_object("saucepan", [0.42, -0.08, 0.0], [0.58, 0.08, 0.10])
DRAWER_IN = ([0.52, -0.15, 0.20], [0.78, 0.15, 0.30])
DRAWER_OUT = ([0.37, -0.15, 0.20], [0.63, 0.15, 0.30])


@pytest.mark.parametrize("objects, instruction", [
    ([BLOCK_ONTO_PLATE, PLATE], "put the block on the plate"),
    ([PLATE, BLOCK_ONTO_PLATE], "put the block on the plate"),
    ([BLOCK_BESIDE_PLATE, PLATE], "move the block"),
    ([BLOCK_STILL, PLATE], "no object was moved"),
    ([scene_object("drawer", *DRAWER_IN, *DRAWER_OUT), CABINET], "open the drawer"),
    ([CABINET, scene_object("drawer", *DRAWER_OUT, *DRAWER_IN)], "close the drawer"),
    # a lid set down apart from its saucepan is taken off; one still touching its box (hinged) is opened
    ([scene_object("lid", [0.45, -0.05, 0.10], [0.55, 0.05, 0.12], [0.45, 0.20, 0.0], [0.55, 0.30, 0.02]), SAUCEPAN],
     "take the lid off the saucepan"),
    ([scene_object("lid", [0.45, -0.05, 0.10], [0.55, 0.05, 0.12], [0.58, -0.05, 0.08], [0.60, 0.05, 0.18]), SAUCEPAN],
     "open the lid of the saucepan"),
    ([scene_object("cup", [0.45, -0.03, 0.0], [0.51, 0.03, 0.08], [0.45, -0.03, 0.12], [0.51, 0.03, 0.20])],
     "pick up the cup"),
    ([{**BLOCK_STILL, "peak_moved_m": 0.25, "peak_centre": [0.60, 0.0, 0.15]}, PLATE],
     "bring the block to the plate and back"),
])
def test_task_recognition_instruction(reasoner, objects, instruction):
    answer = reasoner.answer(q.TaskRecognition(numbers={"objects": objects}))
    assert isinstance(answer, q.TaskRecognitionAnswer)
    assert answer.instruction == instruction
    assert [o.name for o in answer.objects] == [o["label"] for o in objects]


def test_task_recognition_reports_first_frame_relations(reasoner):
    resting_on_plate = scene_object("block", [0.575, -0.025, 0.02], [0.625, 0.025, 0.07])
    aside = np.array([0.0, 1.0, 0.0])          # drawer and cabinet 1 m to the side of the plate
    drawer = scene_object("drawer", *(np.add(corner, aside).tolist() for corner in DRAWER_IN + DRAWER_OUT))
    cabinet = scene_object("cabinet", *(np.add(corner, aside).tolist() for corner in
                                        (CABINET["first_min"], CABINET["first_max"])))
    answer = reasoner.answer(q.TaskRecognition(numbers={"objects": [resting_on_plate, PLATE, drawer, cabinet]}))
    relations = {o.name: o.relations for o in answer.objects}
    assert relations == {"block": ["on plate"], "plate": [], "drawer": ["in cabinet"], "cabinet": []}
    assert answer.instruction == "open the drawer"


def test_a_block_lifted_off_the_plate_and_put_back_is_not_put_on_it(reasoner):
    # it starts on the plate and ends on it: not "put ... on", just a move
    on_plate = scene_object("block", [0.515, -0.025, 0.02], [0.565, 0.025, 0.07],
                            [0.615, -0.025, 0.02], [0.665, 0.025, 0.07])
    answer = reasoner.answer(q.TaskRecognition(numbers={"objects": [on_plate, PLATE]}))
    assert answer.instruction == "move the block"


# ---- subtask recognition -----------------------------------------------------------------------
def lift_carry_place_keypoints(start, goal, carry_z) -> list[list[float]]:
    points = [start, [start[0], start[1], carry_z], [goal[0], goal[1], carry_z], goal]
    return [list(map(float, p)) + IDENTITY_Q for p in points]


def straight_keypoints(start, end, count: int = 10) -> list[list[float]]:
    return [list(p) + IDENTITY_Q for p in np.linspace(start, end, count)]


def subtask_numbers(keypoints, end_distances: dict, moved_away: bool = True) -> dict:
    return {"hand": "gripper", "motion": motion_features(keypoints).as_dict(), "end_distances": end_distances,
            "moved_away_from_master": moved_away}


@pytest.mark.parametrize("slave, keypoints, end_distances, moved_away, master, description", [
    ("block", lift_carry_place_keypoints([0.15, 0.1, 0.015], [0.0, 0.0, 0.035], 0.135),
     {"plate": 0.001, "cabinet": 0.3}, True, "plate", "put the block on the plate"),
    ("drawer", straight_keypoints([0.0, 0.0, 0.0], [-0.15, 0.0, 0.0]),
     {"plate": 0.4, "cabinet": 0.0}, True, "cabinet", "pull the drawer out of the cabinet"),
    ("drawer", straight_keypoints([-0.15, 0.0, 0.0], [0.0, 0.0, 0.0]),
     {"cabinet": 0.002}, False, "cabinet", "push the drawer into the cabinet"),
    # a lid carried off its pan and left on the table 4 cm beside it is taken off, not put on it
    ("lid", lift_carry_place_keypoints([0.0, 0.0, 0.06], [0.0, 0.23, -0.02], 0.18),
     {"saucepan": 0.04, "cabinet": 0.5}, True, "saucepan", "take the lid off the saucepan and put it down beside it"),
])
def test_subtask_recognition_picks_the_nearest_object_as_master(reasoner, slave, keypoints, end_distances,
                                                                moved_away, master, description):
    query = q.SubtaskRecognition(numbers=subtask_numbers(keypoints, end_distances, moved_away),
                                 start_frame=3, end_frame=30, slave=slave)
    grasp, manipulation = reasoner.answer(query).subtasks
    assert (grasp.phase, grasp.description, grasp.master, grasp.slave) == \
        ("grasp", f"grasp the {slave}", slave, "gripper")
    assert (manipulation.phase, manipulation.description, manipulation.master, manipulation.slave) == \
        ("manipulation", description, master, slave)


# ---- grasp grouping ----------------------------------------------------------------------------
EXTENTS = [0.05, 0.05, 0.05]


def tcp(position, approach_rotation: Rotation) -> np.ndarray:
    return make_matrix(approach_rotation.as_matrix(), position)


FROM_ABOVE = Rotation.from_euler("x", 180, degrees=True)          # TCP +z points down
FROM_FRONT = Rotation.from_euler("y", -90, degrees=True)          # TCP +z points along -x


def two_grasp_clusters() -> list[np.ndarray]:
    """Two side grasps first, then three top grasps (the larger group)."""
    def turned(axis: str, degrees: float, base: Rotation) -> Rotation:
        return Rotation.from_euler(axis, degrees, degrees=True) * base

    side = [tcp([0.03, 0.0, 0.0], FROM_FRONT), tcp([0.03, 0.003, 0.002], turned("z", 4, FROM_FRONT))]
    top = [tcp([0.0, 0.0, 0.02], FROM_ABOVE), tcp([0.003, -0.002, 0.021], turned("x", 5, FROM_ABOVE)),
           tcp([-0.002, 0.001, 0.019], turned("y", -3, FROM_ABOVE))]
    return side + top


def test_grasp_grouping_groups_two_clusters_largest_first(reasoner):
    features = [grasp_features(T, EXTENTS).round(5).tolist() for T in two_grasp_clusters()]
    answer = reasoner.answer(q.GraspGrouping(numbers={"features": features}, object="block"))
    assert answer.groups == [[2, 3, 4], [0, 1]]
    assert answer.semantic.startswith("grasp the block from above")
    assert "(3 of 5 grasps agree)" in answer.semantic


def test_grasp_grouping_eps_controls_the_split():
    features = [grasp_features(T, EXTENTS).tolist() for T in two_grasp_clusters()]
    answer = make_reasoner("geometric", grasp_eps=5.0).answer(q.GraspGrouping(numbers={"features": features},
                                                                             object="block"))
    assert answer.groups == [[0, 1, 2, 3, 4]]


# ---- manipulation constraint -------------------------------------------------------------------
@pytest.mark.parametrize("keypoints, family, semantic_start", [
    (lift_carry_place_keypoints([0.15, 0.1, 0.015], [0.0, 0.0, 0.035], 0.135), "lift_carry_place",
     "lift the block about 10 cm clear"),
    (straight_keypoints([0.0, 0.0, 0.0], [-0.15, 0.0, 0.0]), "prismatic", "move the block straight along"),
])
def test_manipulation_constraint_fits_the_demonstrated_family(reasoner, keypoints, family, semantic_start):
    demo = {"keypoints": keypoints, "slave_extents": [0.05, 0.05, 0.05], "master_extents": [0.3, 0.2, 0.02]}
    answer = reasoner.answer(q.ManipulationConstraint(numbers={"demos": [demo, demo]}, description="d",
                                                      master="plate", slave="block"))
    assert answer.family == family
    assert answer.semantic.startswith(semantic_start)
    assert "def generate_trajectory" in answer.code and "def estimate_parameters" in answer.code


def test_manipulation_constraint_takes_the_majority_family(reasoner):
    carry = {"keypoints": lift_carry_place_keypoints([0.15, 0.1, 0.015], [0.0, 0.0, 0.035], 0.135),
             "slave_extents": [0.05] * 3, "master_extents": [0.2, 0.2, 0.02]}
    pull = {"keypoints": straight_keypoints([0.0, 0.0, 0.0], [-0.15, 0.0, 0.0]),
            "slave_extents": [0.05] * 3, "master_extents": [0.2, 0.2, 0.02]}
    answer = reasoner.answer(q.ManipulationConstraint(numbers={"demos": [carry, pull, carry]}, description="d",
                                                      master="plate", slave="block"))
    assert answer.family == "lift_carry_place"


# ---- high-level plan ---------------------------------------------------------------------------
def test_high_level_plan_takes_the_most_similar_task_and_maps_roles_by_name(reasoner):
    step = {"description": "put the block on the plate", "phase": "manipulation", "master": "plate",
            "slave": "block", "knowledge_key": "block/plate"}
    candidates = [{"similarity": 0.2, "objects": ["drawer", "cabinet"], "steps": []},
                  {"similarity": 0.9, "objects": ["block", "plate"], "steps": [step]}]
    answer = reasoner.answer(q.HighLevelPlan(numbers={"candidates": candidates}, instruction="put the red block",
                                             scene_objects=["plate", "red_block"]))
    assert answer.object_mapping == {"block": "red_block", "plate": "plate"}
    assert [(s.master, s.slave, s.knowledge_key) for s in answer.steps] == [("plate", "red_block", "block/plate")]


def test_high_level_plan_keeps_the_hand_role_for_the_robot_gripper(reasoner):
    grasp = {"description": "grasp the block", "phase": "grasp", "master": "block", "slave": "gripper",
             "knowledge_key": "grasp the block"}
    place = {"description": "put the block on the plate", "phase": "manipulation", "master": "plate",
             "slave": "block", "knowledge_key": "put the block on the plate"}
    candidates = [{"similarity": 0.9, "objects": ["block", "gripper", "plate"], "steps": [grasp, place]}]
    answer = reasoner.answer(q.HighLevelPlan(numbers={"candidates": candidates}, instruction="put the block",
                                             scene_objects=["plate", "block"]))
    assert answer.object_mapping["gripper"] == "gripper"
    assert [(s.master, s.slave) for s in answer.steps] == [("block", "gripper"), ("plate", "block")]


def test_high_level_plan_prefers_a_task_whose_objects_are_in_view(reasoner):
    door = {"description": "pull the door open", "phase": "manipulation", "master": "frame", "slave": "door",
            "knowledge_key": "pull the door open"}
    lid = {"description": "lift the lid open", "phase": "manipulation", "master": "box", "slave": "lid",
           "knowledge_key": "lift the lid open"}
    candidates = [{"similarity": 0.8, "objects": ["door", "frame", "gripper"], "steps": [door]},
                  {"similarity": 0.6, "objects": ["box", "lid", "gripper"], "steps": [lid]}]
    answer = reasoner.answer(q.HighLevelPlan(numbers={"candidates": candidates}, instruction="open the box",
                                             scene_objects=["box", "lid"]))
    assert [s.knowledge_key for s in answer.steps] == ["lift the lid open"]
    # with neither task's objects in view, text similarity decides
    answer = reasoner.answer(q.HighLevelPlan(numbers={"candidates": candidates}, instruction="open it",
                                             scene_objects=["cup"]))
    assert [s.knowledge_key for s in answer.steps] == ["pull the door open"]


def _lift(slave: str, master: str) -> dict:
    return {"description": f"take the {slave} off the {master}", "phase": "manipulation", "master": master,
            "slave": slave, "knowledge_key": f"take the {slave} off the {master}"}


PAN_AND_LID = [0.28, 0.18, 0.1]
# a box's hinged lid swung off the table, and a saucepan's lid taken off it, seen apart in the demos
SWING_LID = {"similarity": 0.386, "task": "pick up the blue_box", "objects": ["blue_box", "table"],
             "instructions": ["pick up the blue_box"], "role_sizes": {"blue_box": [0.27, 0.24, 0.1]},
             "steps": [_lift("blue_box", "table")]}
LID_OFF_PAN = {"similarity": 0.38, "task": "take the gray_cylinder off the black_panel",
               "objects": ["black_panel", "gray_cylinder"], "instructions": ["take the gray_cylinder off the black_panel"],
               "role_sizes": {"gray_cylinder": [0.18, 0.17, 0.034], "black_panel": [0.29, 0.15, 0.08]},
               "role_pairs": [["gray_cylinder", "black_panel", PAN_AND_LID]],
               "steps": [_lift("gray_cylinder", "black_panel")]}


def test_high_level_plan_matches_a_pair_seen_as_one_object_by_its_size_not_a_roles_shape_word(reasoner):
    # the saucepan and its lid of one colour are one "disc" of the pair's size: the pair is that object
    # whatever the demos called its parts apart (a cylinder on a panel), and the lid-off-pan task wins
    answer = reasoner.answer(q.HighLevelPlan(numbers={"candidates": [SWING_LID, LID_OFF_PAN],
                                                      "scene_sizes": {"green_disc": PAN_AND_LID}},
                                             instruction="take the lid off the saucepan",
                                             scene_objects=["green_disc", "table"]))
    assert answer.steps[0].knowledge_key == "take the gray_cylinder off the black_panel"
    assert answer.object_mapping["gray_cylinder"] == answer.object_mapping["black_panel"] == "green_disc"


def _place(slave: str, master: str) -> dict:
    return {"description": f"put the {slave} on the {master}", "phase": "manipulation", "master": master,
            "slave": slave, "knowledge_key": f"put the {slave} on the {master}"}


TOWER = {"similarity": 0.9, "objects": ["blue_block", "green_block", "plate", "red_block"],
         "steps": [_place("red_block", "plate"), _place("green_block", "red_block"), _place("blue_block", "green_block")]}
ONE_BLOCK = {"similarity": 0.8, "objects": ["block", "plate"], "steps": [_place("block", "plate")]}


@pytest.mark.parametrize("scene, expected", [
    (["block", "plate"], "put the block on the plate"),       # one block cannot play three blocks' roles
    (["blue_block", "green_block", "plate", "red_block"], "put the red_block on the plate"),   # the tower's own
])
def test_high_level_plan_matches_roles_to_distinct_objects(reasoner, scene, expected):
    answer = reasoner.answer(q.HighLevelPlan(numbers={"candidates": [TOWER, ONE_BLOCK]}, instruction="put blocks",
                                             scene_objects=scene))
    assert answer.steps[0].knowledge_key == expected
    assert len(set(answer.object_mapping.values())) == len(answer.object_mapping)


def _move(slave: str, master: str) -> dict:
    return {"description": f"move the {slave} to the {master}", "phase": "manipulation", "master": master,
            "slave": slave, "knowledge_key": f"move the {slave} to the {master}"}


DRAWER_SIZES = {"drawer": [0.32, 0.18, 0.13], "cabinet": [0.36, 0.3, 0.31]}
BLOCK_SIZE = [0.045, 0.045, 0.044]
TIDY = {"similarity": 0.716, "objects": ["cabinet", "drawer", "green_block", "red_block"],
        "role_sizes": {**DRAWER_SIZES, "red_block": BLOCK_SIZE, "green_block": BLOCK_SIZE},
        "steps": [_move("drawer", "cabinet"), _move("red_block", "drawer"), _move("green_block", "drawer")]}
OPEN_DRAWER = {"similarity": 0.715, "objects": ["cabinet", "drawer"], "role_sizes": DRAWER_SIZES,
               "steps": [_move("drawer", "cabinet")]}


@pytest.mark.parametrize("blocks", [("red_block", "green_block"), ("yellow_block", "blue_block")])
def test_high_level_plan_maps_blocks_of_other_colours_to_the_demonstrated_ones(reasoner, blocks):
    # an unseen scene recolours the blocks: the task that uses them still beats the one that uses only
    # the drawer (their instructions are as similar), and each block takes a block's role
    scene_sizes = {**DRAWER_SIZES, **{name: BLOCK_SIZE for name in blocks}, "distractor_0": [0.054, 0.054, 0.052]}
    answer = reasoner.answer(q.HighLevelPlan(
        numbers={"candidates": [OPEN_DRAWER, TIDY], "scene_sizes": scene_sizes},
        instruction="put the blocks in the drawer", scene_objects=["cabinet", "drawer", *blocks, "distractor_0"]))
    assert len(answer.steps) == 3
    assert {answer.object_mapping["red_block"], answer.object_mapping["green_block"]} == set(blocks)
    if blocks[0] == "red_block":        # the demonstrated colours keep their own blocks
        assert answer.object_mapping["red_block"] == "red_block"


STACK = {"similarity": 0.7, "task": "stack the red_box on the green_box", "objects": ["green_box", "red_box"],
         "role_sizes": {"red_box": [0.045, 0.045, 0.045], "green_box": [0.056, 0.056, 0.056]},
         "steps": [_place("red_box", "green_box")]}


@pytest.mark.parametrize("others, expected", [
    ({"white_cylinder": [0.064, 0.056, 0.095], "white_panel": [0.3, 0.02, 0.3]}, "white_cylinder"),
    ({"white_panel": [0.3, 0.02, 0.3], "white_cylinder": [0.064, 0.056, 0.095]}, "white_cylinder"),
    ({"white_cylinder": [0.064, 0.056, 0.095], "pink_box": [0.12, 0.1, 0.09]}, "pink_box"),   # a shared word first
    ({}, "red_box"),                       # nothing else in view: the named one, as before
])
def test_high_level_plan_gives_an_unmatched_role_an_object_left_over(reasoner, others, expected):
    # a pool object replaced the demonstrated top block: no object is its size; the base, recoloured red,
    # plays the green_box, and the red_box's role goes to the best of what is left, not to the base
    scene_sizes = {"red_box": [0.056, 0.056, 0.056], **others}
    answer = reasoner.answer(q.HighLevelPlan(numbers={"candidates": [STACK], "scene_sizes": scene_sizes},
                                             instruction="stack the red block on the green block",
                                             scene_objects=list(scene_sizes)))
    assert answer.object_mapping["green_box"] == "red_box"
    assert answer.object_mapping["red_box"] == expected


@pytest.mark.parametrize("text, expected", [
    ("put the blocks in the drawer and close it", {"put", "close"}),
    ("pull the tan_panel out of the brown_box", {"open"}),
    ("take the gray_cylinder off the black_panel and put it down beside it", {"take_off", "put"}),
    ("Pick up the cup", {"lift"}),
    ("no object was moved", set()),
])
def test_actions_of_names_what_the_verbs_ask_for(text, expected):
    assert actions_of(text) == expected


# a look names objects by colour and shape: neither task's nouns are the instruction's
OPENED = {"similarity": 0.3, "task": "open the tan_panel", "objects": ["brown_box", "tan_panel"],
          "steps": [{"description": "pull the tan_panel out of the brown_box", "phase": "manipulation",
                     "master": "brown_box", "slave": "tan_panel", "knowledge_key": "pull"}]}
PUT_IN = {"similarity": 0.3, "task": "put the red_box in the tan_panel", "objects": ["red_box", "tan_panel"],
          "steps": [{"description": "put the red_box on the tan_panel", "phase": "manipulation",
                     "master": "tan_panel", "slave": "red_box", "knowledge_key": "put"}]}


@pytest.mark.parametrize("instruction, expected", [("open the drawer", "pull"), ("put the toy in the drawer", "put")])
@pytest.mark.parametrize("candidates", [[OPENED, PUT_IN], [PUT_IN, OPENED]], ids=["opened_first", "put_first"])
def test_high_level_plan_prefers_the_task_showing_the_asked_action(reasoner, instruction, expected, candidates):
    # as similar in text and as well matched in view: the verbs decide, whichever comes first
    answer = reasoner.answer(q.HighLevelPlan(numbers={"candidates": candidates}, instruction=instruction,
                                             scene_objects=["brown_box", "tan_panel", "red_box"]))
    assert [s.knowledge_key for s in answer.steps] == [expected]


def test_high_level_plan_reads_actions_from_every_recognised_instruction(reasoner):
    # a microwave door swung open was recognised as "move" in one video and "open" in another
    moved = {**OPENED, "task": "move the tan_panel", "instructions": ["move the tan_panel", "open the tan_panel"],
             "steps": [{**OPENED["steps"][0], "description": "lift the tan_panel off the brown_box"}]}
    answer = reasoner.answer(q.HighLevelPlan(numbers={"candidates": [PUT_IN, moved]}, instruction="open the door",
                                             scene_objects=["brown_box", "tan_panel", "red_box"]))
    assert [s.knowledge_key for s in answer.steps] == ["pull"]


@pytest.mark.parametrize("text, expected", [
    ("open the green_box of the gray_bar", {"open", "lift"}),     # a hinged lid swung up and left standing
    ("open the lid of the box", {"open", "lift"}),
    ("open the tan_panel", {"open"}),
    ("open the door of the microwave and put the cup in", {"open", "put"}),   # not recognition's words
    ("pick up the blue_box", {"lift"}),
])
def test_shown_actions_count_a_hinged_lid_opened_as_lifted(text, expected):
    assert shown_actions(text) == expected


def test_actions_asked_by_an_instruction_to_open_a_lid_are_no_lift():
    assert actions_of("open the lid of the box") == {"open"}


# lift_toilet unseen (pixels, the plan's scene of seed 4649420762): the toilet's seat and bowl of one
# colour are one blue_box; open_box's lid swing shows the verb "lift", lift_toilet's seat swing "open"
HINGED_SEAT = {"similarity": 0.117, "task": "open the green_box of the gray_bar", "objects": ["gray_bar", "green_box"],
               "instructions": ["open the green_box of the gray_bar"],
               "role_sizes": {"green_box": [0.2929, 0.2204, 0.0113], "gray_bar": [0.2658, 0.1706, 0.1569]},
               "role_pairs": [["green_box", "gray_bar", [0.3058, 0.2205, 0.168]]],
               "steps": [{"description": "pull the green_box out of the gray_bar", "phase": "manipulation",
                          "master": "gray_bar", "slave": "green_box", "knowledge_key": "swing the seat"}]}
LID_LIFTED = {"similarity": 0.167, "task": "pick up the blue_box", "objects": ["blue_box", "table"],
              "instructions": ["pick up the blue_box", "take the blue_box off the blue_panel"],
              "role_sizes": {"blue_box": [0.2697, 0.2398, 0.1011]},
              "steps": [{**_lift("blue_box", "table"), "description": "lift the blue_box off the table",
                         "knowledge_key": "lift the lid"}]}
TOILET_SCENE = {"blue_box": [0.3267, 0.2147, 0.1417], "blue_panel": [0.2438, 0.0781, 0.1777],
                "cyan_disc": [0.1, 0.0982, 0.0045], "black_bar": [0.1661, 0.0, 0.0516], "red_box": [0.0361, 0.0356, 0.0303]}


@pytest.mark.parametrize("candidates", [[HINGED_SEAT, LID_LIFTED], [LID_LIFTED, HINGED_SEAT]], ids=["seat_first", "lid_first"])
def test_high_level_plan_lifts_a_seat_with_the_task_that_swung_it_up(reasoner, candidates):
    answer = reasoner.answer(q.HighLevelPlan(numbers={"candidates": candidates, "scene_sizes": TOILET_SCENE},
                                             instruction="lift the toilet seat", scene_objects=list(TOILET_SCENE)))
    assert [s.knowledge_key for s in answer.steps] == ["swing the seat"]
    assert answer.object_mapping["green_box"] == answer.object_mapping["gray_bar"] == "blue_box"


def test_high_level_plan_keeps_the_support_role(reasoner):
    lift = {"description": "lift the cup off the table", "phase": "manipulation", "master": "table", "slave": "cup",
            "knowledge_key": "lift the cup off the table"}
    candidates = [{"similarity": 0.9, "objects": ["cup", "table"], "steps": [lift]}]
    answer = reasoner.answer(q.HighLevelPlan(numbers={"candidates": candidates}, instruction="pick up the cup",
                                             scene_objects=["cube", "cup", "table"]))
    assert answer.object_mapping == {"cup": "cup", "table": "table"}
    assert [(s.master, s.slave) for s in answer.steps] == [("table", "cup")]
