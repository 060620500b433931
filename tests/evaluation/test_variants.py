"""Evaluation variants: registered ablations with the learning choices they change."""

import pytest

from vlmimic_pipeline.evaluation.variants import VARIANTS, Variant, get_variant, register_variant
from vlmimic_pipeline.skills.bank import VideoKnowledge, first_videos_per_task
from vlmimic_pipeline.skills.constraints import GraspDemo, LearningConfig, ManipulationDemo


@pytest.mark.parametrize("family, names", [
    ("constraints", {"constraints_geometric_only", "constraints_semantic_only"}),
    ("grasp grouping", {"grouping_dbscan", "grouping_value"}),
    ("videos", {f"videos_{n}" for n in (1, 3, 5, 7, 9, 11)}),
])
def test_table_4_ablations_are_registered(family, names):
    assert {v.name for v in VARIANTS.values() if v.family == family} == names
    assert all(VARIANTS[n].relearns for n in names)


def test_default_learns_nothing_new_and_ablations_change_one_choice():
    assert not get_variant("default").relearns
    assert get_variant("default").learning() == LearningConfig()
    assert get_variant("grouping_dbscan").learning() == LearningConfig(grasp_grouping="dbscan")
    assert get_variant("constraints_semantic_only").learning(LearningConfig(grasp_grouping="value")) == \
        LearningConfig(grasp_grouping="value", representation="semantic_only")


def test_unknown_and_duplicate_variants_are_refused():
    with pytest.raises(ValueError, match="unknown variant 'nope'; known: .*default"):
        get_variant("nope")
    with pytest.raises(ValueError, match="already registered"):
        register_variant(Variant(name="default", description="again"))


def _video(key: str, instruction: str) -> VideoKnowledge:
    grasp = GraspDemo(T_object_tcp=[[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0.01], [0, 0, 0, 1]],
                      extents=[0.045] * 3, width_m=0.045, source=key)
    motion = ManipulationDemo(keypoints=[[0, 0, 0.1, 0, 0, 0, 1], [0, 0, 0.02, 0, 0, 0, 1]],
                              slave_extents=[0.045] * 3, master_extents=[0.18, 0.18, 0.015], source=key)
    return VideoKnowledge(key, instruction, [{"description": "grasp the block", "phase": "grasp",
                                              "master": "block", "slave": "gripper"}],
                          [("block", "grasp the block", grasp)], [("block", "plate", "place it", motion)],
                          {"block": [1.0, 0.0]})


def test_video_knowledge_round_trips_through_json():
    import json

    video = _video("a-1", "put the block on the plate")
    again = VideoKnowledge.from_dict(json.loads(json.dumps(video.as_dict())))
    assert again == video


@pytest.mark.parametrize("count, expected", [(1, ["a-1", "b-1"]), (2, ["a-1", "a-2", "b-1", "b-2"]),
                                             (None, ["a-1", "a-2", "a-3", "b-1", "b-2"])])
def test_first_videos_per_task_takes_the_first_by_key(count, expected):
    videos = [_video(k, "task a" if k.startswith("a") else "task b") for k in ("b-2", "a-3", "a-1", "b-1", "a-2")]
    assert sorted(v.video for v in first_videos_per_task(videos, count)) == expected


def test_zero_videos_is_refused():
    with pytest.raises(ValueError, match="at least 1"):
        first_videos_per_task([_video("a-1", "t")], 0)


def test_comparison_variants_are_registered_and_labelled_for_the_report():
    from vlmimic_pipeline.evaluation.variants import report_labels

    variants = {v.name: v for v in VARIANTS.values() if v.family == "comparison"}
    assert {name: v.comparison for name, v in variants.items()} == {
        "comparison_both": "both", "comparison_keypoint": "keypoint", "comparison_visual": "visual"}
    assert not any(v.relearns for v in variants.values())
    labels = report_labels()
    assert all(labels["families"][name] == "comparison" and "Table 4 (d)" in labels["descriptions"][name]
               for name in variants)
