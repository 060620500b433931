import numpy as np
import pytest

from vlmimic_pipeline.io.mcap_video import DemoVideo, read_ground_truth
from vlmimic_pipeline.sim.demos import demo_seed, generate_demos
from vlmimic_pipeline.sim.recorder import record_demonstration


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    path = tmp_path_factory.mktemp("demo") / "block.mcap"
    return record_demonstration("put_block_on_plate", "seen", 5, path, fps=5, width=160, height=120)


def test_recorded_demo_decodes(recorded):
    video = DemoVideo(recorded)
    truth = read_ground_truth(recorded)
    assert video.info.width == 160 and video.info.fps == 5
    assert video.info.frames == len(truth["objects"][0]["poses"]) > 20
    assert video.instance_labels == {1: "block", 2: "plate", 3: "gripper"}
    frame = video.frame(3)
    assert frame.stamp_ns == 3 * 200_000_000
    assert frame.hand_pose is not None and frame.hand_aperture_m == pytest.approx(0.075, abs=0.002)
    assert {1, 3} <= set(np.unique(frame.instances))
    assert 0.5 < np.median(frame.depth_m[frame.depth_m > 0]) < 2.5


def test_ground_truth_document(recorded):
    truth = read_ground_truth(recorded)
    assert (truth["task"], truth["env"], truth["seed"]) == ("put_block_on_plate", "seen", 5)
    assert truth["instruction"] == "put the red block on the plate"
    assert [s["phase"] for s in truth["segments"]] == ["grasp", "manipulation"]
    assert truth["segments"][1]["master"] == "plate"
    block = next(o for o in truth["objects"] if o["name"] == "block")
    assert block["urdf"].endswith("block.urdf")
    assert np.linalg.norm(np.subtract(block["poses"][-1][:3], block["poses"][0][:3])) > 0.1


def test_demo_seeds_are_deterministic_and_distinct():
    assert demo_seed(0, "open_drawer", 1) == demo_seed(0, "open_drawer", 1)
    assert len({demo_seed(0, t, i) for t in ("open_drawer", "put_block_on_plate") for i in range(3)}) == 6


def test_generate_demos_names_files_and_reports_progress(tmp_path):
    lines = []
    paths = generate_demos(["open_drawer"], 1, "seen", 4, tmp_path, progress=lines.append)
    assert paths == [tmp_path / "open_drawer" / "open_drawer_seen_4_0.mcap"]
    assert paths[0].exists() and lines[0].startswith("[1/1] open_drawer demo 0 -> ")


def test_hand_pose_projects_onto_the_gripper_pixels(recorded):
    from vlmimic_pipeline.sim.camera import Camera

    video = DemoVideo(recorded)
    camera = Camera(width=160, height=120)
    assert video.K == pytest.approx(camera.K)
    for index in (0, video.info.frames // 2):
        frame = video.frame(index)
        u, v, _ = camera.project(frame.hand_pose[:3])[0]
        rows, cols = np.nonzero(frame.instances == 3)
        assert np.hypot(cols - u, rows - v).min() < 3.0


def test_failed_demonstration_leaves_no_file_and_is_replaced(tmp_path, monkeypatch):
    from vlmimic_pipeline.sim import demos as demos_module
    from vlmimic_pipeline.sim.recorder import DemoFailed
    from vlmimic_pipeline.sim.tasks import get_task

    task_cls = type(get_task("put_block_on_plate"))
    calls = []

    def fail_first(self, world, scene):
        calls.append(scene.seed)
        return len(calls) > 1

    monkeypatch.setattr(task_cls, "success", fail_first)
    lines = []
    paths = demos_module.generate_demos(["put_block_on_plate"], 1, "seen", 0, tmp_path, progress=lines.append)
    assert len(paths) == 1 and paths[0].name.endswith("_1.mcap")
    assert not (tmp_path / "put_block_on_plate" / "put_block_on_plate_seen_0_0.mcap").exists()
    assert any("attempt 0 discarded" in line and "success condition" in line for line in lines)
    assert [p.name for p in (tmp_path / "put_block_on_plate").iterdir()] == [paths[0].name]   # no temp left
    with pytest.raises(DemoFailed, match="seed"):
        monkeypatch.setattr(task_cls, "success", lambda self, world, scene: False)
        demos_module.record("put_block_on_plate", "seen", 5, tmp_path / "x.mcap")
    assert not (tmp_path / "x.mcap").exists()


@pytest.mark.parametrize("task_id", ["put_block_on_plate", "open_drawer"])
def test_simulated_demo_without_camera_succeeds_and_describes_its_scene(task_id):
    from vlmimic_pipeline.sim.demos import simulate_demo

    outcome = simulate_demo(task_id, "seen", 4)
    assert outcome.success, outcome.reason
    assert outcome.scene["seed"] == 4 and outcome.scene["build_log"]
    assert len(outcome.frames) > 20
