"""Knowledge bank building: which videos become high-level task entries."""

from __future__ import annotations

import pytest

from vlmimic_pipeline.reasoning.protocol import make_reasoner
from vlmimic_pipeline.skills.bank import VideoKnowledge, build_knowledge_bank, consensus_steps, unify_object_names

STEPS = [{"description": "grasp the block", "phase": "grasp", "master": "block", "slave": "gripper"},
         {"description": "put the block on the plate", "phase": "manipulation", "master": "plate", "slave": "block"}]


def test_a_video_without_steps_gives_no_task_entry():
    videos = [VideoKnowledge("a", "put the block on the plate", STEPS, [], []),
              VideoKnowledge("b", "no object was moved", [], [], [])]
    bank = build_knowledge_bank(videos, make_reasoner("geometric"))
    assert [entry["task"] for entry in bank.high_level] == ["put the block on the plate"]
    assert [c["task"] for c in bank.retrieve_tasks("press the button")] == ["put the block on the plate"]


def _door_video(key: str, master: str) -> VideoKnowledge:
    return VideoKnowledge(key, "open the door", [
        {"description": "grasp the door", "phase": "grasp", "master": "door", "slave": "gripper"},
        {"description": f"pull the door out of the {master}", "phase": "manipulation", "master": master,
         "slave": "door"}], [], [])


def test_the_same_words_for_tasks_on_different_objects_keep_an_entry_each():
    videos = [_door_video("a", "microwave"), _door_video("b", "frame"), _door_video("c", "frame")]
    bank = build_knowledge_bank(videos, make_reasoner("geometric"))
    entries = {entry["task"]: entry for entry in bank.high_level}
    assert sorted(entries) == ["open the door (door, frame)", "open the door (door, microwave)"]
    assert entries["open the door (door, frame)"]["videos"] == ["b", "c"]
    assert entries["open the door (door, microwave)"]["steps"][1]["master"] == "microwave"


def test_an_instruction_of_one_task_is_kept_as_it_is():
    videos = [_door_video("a", "frame"), VideoKnowledge("b", "put the block on the plate", STEPS, [], [])]
    bank = build_knowledge_bank(videos, make_reasoner("geometric"))
    assert sorted(entry["task"] for entry in bank.high_level) == ["open the door", "put the block on the plate"]


def _lid_video(key: str, master: str, approach_z: float) -> VideoKnowledge:
    """A lid grasped ("grasp the lid"), then moved relative to ``master``; the TCP approaches along z
    ``approach_z`` (-1: from above, a saucepan's knob; 0: from the front, a box lid's tab)."""
    from vlmimic_pipeline.skills.constraints import GraspDemo

    T = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.02], [0.0, 0.0, 0.0, 1.0]]
    if approach_z == 0.0:
        T = [[0.0, 0.0, 1.0, -0.1], [0.0, 1.0, 0.0, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
    steps = [{"description": "grasp the lid", "phase": "grasp", "master": "lid", "slave": "gripper"},
             {"description": f"move the lid by the {master}", "phase": "manipulation", "master": master,
              "slave": "lid"}]
    grasps = [("lid", "grasp the lid", GraspDemo(T_object_tcp=T, extents=[0.2, 0.2, 0.02], width_m=0.02, source=key))]
    return VideoKnowledge(key, f"open the {master}", steps, grasps, [])


def test_one_grasp_description_before_manipulations_of_different_masters_learns_apart():
    videos = [_lid_video("a", "saucepan", -1.0), _lid_video("b", "saucepan", -1.0), _lid_video("c", "box", 0.0)]
    bank = build_knowledge_bank(videos, make_reasoner("geometric"))
    assert sorted(bank.grasp) == ["grasp the lid of the box", "grasp the lid of the saucepan"]
    assert [len(bank.grasp[k].demos) for k in sorted(bank.grasp)] == [1, 2]
    keys = {entry["task"]: entry["steps"][0]["knowledge_key"] for entry in bank.high_level}
    assert keys == {"open the box": "grasp the lid of the box", "open the saucepan": "grasp the lid of the saucepan"}


def test_a_grasp_description_before_one_master_keeps_its_words():
    videos = [_lid_video("a", "saucepan", -1.0), _lid_video("b", "saucepan", -1.0)]
    assert sorted(build_knowledge_bank(videos, make_reasoner("geometric")).grasp) == ["grasp the lid"]


def _pour_video(key: str, target: str, descriptors=()) -> VideoKnowledge:
    steps = [{"description": "grasp the cyan_cylinder", "phase": "grasp", "master": "cyan_cylinder",
              "slave": "gripper"},
             {"description": f"pour from the cyan_cylinder into the {target}", "phase": "manipulation",
              "master": target, "slave": "cyan_cylinder"}]
    return VideoKnowledge(key, f"pour from the cyan_cylinder into the {target}", steps, [], [],
                          {name: [1.0, 0.0] for name in ("cyan_cylinder", target, *descriptors)})


def test_look_names_that_drift_in_shade_and_shape_become_one_task():
    videos = [_pour_video("a", "gray_cylinder"), _pour_video("b", "white_panel"), _pour_video("c", "gray_cylinder")]
    bank = build_knowledge_bank(videos, make_reasoner("geometric"))
    assert [(e["task"], e["videos"]) for e in bank.high_level] == [
        ("pour from the cyan_cylinder into the gray_cylinder", ["a", "b", "c"])]
    renamed = unify_object_names(videos)[1]
    assert renamed.steps[1]["master"] == "gray_cylinder"
    assert renamed.steps[1]["description"] == "pour from the cyan_cylinder into the gray_cylinder"
    assert sorted(renamed.object_descriptors) == ["cyan_cylinder", "gray_cylinder"]


@pytest.mark.parametrize("other", [
    "red_cylinder",          # another hue: another object, perhaps the one an instruction names
    "target_cup",            # a recording's instance label: names that differ are different objects
])
def test_names_of_another_look_keep_their_task(other):
    videos = [_pour_video("a", "gray_cylinder"), _pour_video("b", other), _pour_video("c", "gray_cylinder")]
    assert unify_object_names(videos)[1] == videos[1]
    assert len(build_knowledge_bank(videos, make_reasoner("geometric")).high_level) == 2


def test_a_video_that_has_another_object_of_the_name_keeps_its_names():
    videos = [_pour_video("a", "gray_cylinder"), _pour_video("b", "white_panel", descriptors=["gray_cylinder"]),
              _pour_video("c", "gray_cylinder")]
    assert unify_object_names(videos)[1] == videos[1]


def test_a_label_is_renamed_whole_not_inside_a_longer_label():
    video = _pour_video("b", "white_panel", descriptors=["white_panel_2"])
    renamed = unify_object_names([_pour_video("a", "gray_cylinder"), video, _pour_video("c", "gray_cylinder")])[1]
    assert sorted(renamed.object_descriptors) == ["cyan_cylinder", "gray_cylinder", "white_panel_2"]


def _drawer_video(key: str, instruction: str, block: str = "red_box", into: bool = False) -> VideoKnowledge:
    """A drawer pulled open (pushed shut with ``into``), then ``block`` put in it: a sort's first steps."""
    drawer = "pull the tan_panel out of the brown_box" if not into else "push the tan_panel into the brown_box"
    steps = [{"description": "grasp the tan_panel", "phase": "grasp", "master": "tan_panel", "slave": "gripper"},
             {"description": drawer, "phase": "manipulation", "master": "brown_box", "slave": "tan_panel"},
             {"description": f"grasp the {block}", "phase": "grasp", "master": block, "slave": "gripper"},
             {"description": f"put the {block} on the tan_panel", "phase": "manipulation", "master": "tan_panel",
              "slave": block}]
    return VideoKnowledge(key, instruction, steps, [], [])


def test_videos_showing_the_same_steps_are_one_task_whatever_their_instructions():
    videos = [_drawer_video("a", "put the red_box in the tan_panel"), _drawer_video("b", "pick up the red_box"),
              _drawer_video("c", "put the red_box in the tan_panel")]
    bank = build_knowledge_bank(videos, make_reasoner("geometric"))
    assert [(e["task"], e["videos"], e["instructions"]) for e in bank.high_level] == [
        ("put the red_box in the tan_panel", ["a", "b", "c"],
         ["put the red_box in the tan_panel", "pick up the red_box"])]
    # each instruction the videos were recognised with is retrieved, at its own similarity
    assert bank.retrieve_tasks("pick up the red_box")[0]["similarity"] == pytest.approx(1.0, abs=1e-5)


def test_names_that_drift_are_unified_where_the_steps_agree_and_the_instructions_do_not():
    videos = [_drawer_video("a", "put the red_box in the tan_panel"),
              _drawer_video("b", "pick up the red_cylinder", block="red_cylinder"),
              _drawer_video("c", "put the red_box in the tan_panel")]
    renamed = unify_object_names(videos)[1]
    assert renamed.steps[2]["master"] == "red_box" and renamed.instruction == "pick up the red_box"
    assert len(build_knowledge_bank(videos, make_reasoner("geometric")).high_level) == 1


def test_an_open_and_a_close_of_one_drawer_stay_two_tasks():
    videos = [_drawer_video("a", "open the tan_panel"), _drawer_video("b", "open the tan_panel"),
              _drawer_video("c", "close the tan_panel", into=True)]
    bank = build_knowledge_bank(videos, make_reasoner("geometric"))
    assert sorted((e["task"], e["videos"]) for e in bank.high_level) == [
        ("close the tan_panel", ["c"]), ("open the tan_panel", ["a", "b"])]


OPEN, CLOSE = ("pull the drawer out", "cabinet", "drawer"), ("push the drawer in", "cabinet", "drawer")
RED_IN = ("put the red_block on the drawer", "drawer", "red_block")
GREEN_IN = ("put the green_block on the drawer", "drawer", "green_block")
RED_OFF = ("take the red_block off the cabinet", "cabinet", "red_block")
GREEN_OFF_RED = ("take the green_block off the red_block", "red_block", "green_block")
GREEN_OFF = ("take the green_block off the cabinet", "cabinet", "green_block")


@pytest.mark.parametrize("sequences, expected", [
    # tidy's five demos: four misread one block's master, two of them alike; the one read right agrees most
    ([(OPEN, RED_IN, GREEN_IN, CLOSE), (OPEN, RED_OFF, GREEN_IN, CLOSE), (OPEN, RED_OFF, GREEN_IN, CLOSE),
      (OPEN, RED_IN, GREEN_OFF_RED, CLOSE), (OPEN, RED_IN, GREEN_OFF, CLOSE)], (OPEN, RED_IN, GREEN_IN, CLOSE)),
    # two alike and one odd: the common one
    ([(OPEN, RED_OFF), (OPEN, RED_IN), (OPEN, RED_IN)], (OPEN, RED_IN)),
    # all different and as alike: the first
    ([(OPEN, RED_OFF), (OPEN, RED_IN)], (OPEN, RED_OFF)),
])
def test_consensus_steps_agree_most_with_the_others_step_by_step(sequences, expected):
    assert consensus_steps(sequences) == expected


def _tidy_video(key: str, instruction: str, red: str = "red_panel", misread: tuple[int, ...] = ()) -> VideoKnowledge:
    """A drawer opened, two blocks put in it and the drawer shut, pixel-named; each place in ``misread``
    (0: the red block's, 1: the green one's) read as taken off the cabinet."""
    steps = [{"description": "grasp the tan_panel", "phase": "grasp", "master": "tan_panel", "slave": "gripper"},
             {"description": "pull the tan_panel out of the brown_box", "phase": "manipulation",
              "master": "brown_box", "slave": "tan_panel"}]
    for place, block in enumerate((red, "green_box")):
        steps.append({"description": f"grasp the {block}", "phase": "grasp", "master": block, "slave": "gripper"})
        steps.append({"description": f"take the {block} off the brown_box and put it down beside it", "phase":
                      "manipulation", "master": "brown_box", "slave": block} if place in misread else
                     {"description": f"put the {block} on the tan_panel", "phase": "manipulation",
                      "master": "tan_panel", "slave": block})
    steps += [{"description": "grasp the tan_panel", "phase": "grasp", "master": "tan_panel", "slave": "gripper"},
              {"description": "push the tan_panel into the brown_box", "phase": "manipulation",
               "master": "brown_box", "slave": "tan_panel"}]
    return VideoKnowledge(key, instruction, steps, [], [])


def test_long_task_videos_one_misread_step_apart_are_one_task_planned_as_the_one_read_right():
    """Pixel tidy: the names drift between videos and each misread video's instruction is its own."""
    videos = [_tidy_video("1", "put the red_panel in the tan_panel"),
              _tidy_video("3", "put the green_box in the tan_panel", red="red_box", misread=(0,)),
              _tidy_video("5", "put the red_panel in the tan_panel", misread=(1,))]
    bank = build_knowledge_bank(videos, make_reasoner("geometric"))
    def manipulations(steps):
        return [s["description"] for s in steps if s["phase"] == "manipulation"]

    assert [(e["videos"], manipulations(e["steps"])) for e in bank.high_level] == [
        (["1", "3", "5"], manipulations(videos[0].steps))]


def test_long_task_videos_two_steps_apart_stay_two_tasks():
    videos = [_tidy_video("1", "put the red_panel in the tan_panel"),
              _tidy_video("2", "put the green_box in the tan_panel", misread=(0, 1))]
    assert len(build_knowledge_bank(videos, make_reasoner("geometric")).high_level) == 2
