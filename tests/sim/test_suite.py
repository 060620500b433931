"""The suite overview: demonstrator success table and the contact sheet a person looks at."""

import cv2
import pytest

from vlmimic_pipeline.sim.suite import contact_sheet, demonstrator_success, scene_frame, success_table


def test_success_table_has_a_row_per_task_and_a_column_per_environment():
    outcomes = demonstrator_success(["put_block_on_plate", "open_drawer"], 2, envs=("seen",))
    table = success_table(outcomes)
    assert list(table.index) == ["open_drawer", "put_block_on_plate"] and list(table.columns) == ["seen"]
    assert len(outcomes) == 4 and outcomes.success.all()


def test_failed_demo_is_counted_with_its_reason(monkeypatch):
    from vlmimic_pipeline.sim.tasks import get_task

    monkeypatch.setattr(type(get_task("open_drawer")), "success", lambda self, world, scene: False)
    outcomes = demonstrator_success(["open_drawer"], 2, envs=("seen",))
    assert success_table(outcomes).loc["open_drawer", "seen"] == 0.0
    assert (outcomes.reason != "").all()


def test_scene_frame_shows_the_gripper_mid_demo():
    first = scene_frame("put_block_on_plate", "seen", 3, at_fraction=0.0)
    middle = scene_frame("put_block_on_plate", "seen", 3, at_fraction=0.5)
    assert first.shape == (240, 320, 3) and (first != middle).any()


def test_contact_sheet_is_a_png_with_a_tile_per_task_and_environment(tmp_path):
    path = contact_sheet(["put_block_on_plate"], tmp_path / "sheet.png", envs=("seen",), tile=(160, 120))
    image = cv2.imread(str(path))
    assert image is not None and image.shape == (120 + 24, 160, 3)
    assert image[30:, :].std() > 5          # a rendered scene, not a blank tile
