"""Which scenarios a folder of demonstrations calls for (evaluation may read ground truth)."""

from vlmimic_pipeline.evaluation.scenarios import demonstrated_scenarios, parse_scenario, scenario_key
from vlmimic_pipeline.io.mcap_video import copy_without_ground_truth


def test_keys_round_trip():
    assert parse_scenario(scenario_key("open_drawer", "unseen")) == ("open_drawer", "unseen")


def test_demonstrated_tasks_in_every_environment(tiny_demos):
    folder = next(iter(tiny_demos.values())).parents[1]
    assert demonstrated_scenarios(folder) == ["open_drawer@seen", "open_drawer@unseen",
                                              "put_block_on_plate@seen", "put_block_on_plate@unseen"]


def test_recordings_without_ground_truth_name_no_scenario(tiny_demos, tmp_path):
    copy_without_ground_truth(tiny_demos["open_drawer"], tmp_path / "plain.mcap")
    assert demonstrated_scenarios(tmp_path) == []
