"""Knowledge bank building: which videos become high-level task entries."""

from __future__ import annotations

from vlmimic_pipeline.reasoning.protocol import make_reasoner
from vlmimic_pipeline.skills.bank import VideoKnowledge, build_knowledge_bank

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
