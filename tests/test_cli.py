"""The command-line contract of DESIGN §8, run as a user runs it."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from vlmimic_pipeline.io.mcap_video import copy_without_ground_truth, read_ground_truth

DESIGN_TOPICS = {"/camera/color", "/camera/depth", "/camera/calibration", "/tf"}


def vlmimic(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    result = subprocess.run([sys.executable, "-m", "vlmimic_pipeline.cli", *args], capture_output=True, text=True,
                            timeout=600)
    if check and result.returncode != 0:
        raise AssertionError(f"vlmimic {' '.join(args)} failed:\n{result.stderr}")
    return result


def test_tasks_json_lists_both_tasks_in_the_design_shape():
    document = json.loads(vlmimic("tasks", "--json").stdout)
    by_id = {task["id"]: task for task in document}
    assert {"put_block_on_plate", "open_drawer"} <= set(by_id)
    for task in document:
        assert set(task) == {"id", "description", "subtasks", "horizon"}
        assert task["horizon"] in ("single", "long") and task["subtasks"]


def test_demos_write_mcap_files_an_independent_reader_decodes(tmp_path):
    vlmimic("demos", "--tasks", "put_block_on_plate", "--per-task", "1", "--env", "seen", "--seed", "3",
            "--out", str(tmp_path))
    files = sorted(tmp_path.rglob("*.mcap"))
    assert len(files) == 1
    with open(files[0], "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        topics = {channel.topic for channel in reader.get_summary().channels.values()}
        decoded = sum(1 for _ in reader.iter_decoded_messages(topics=["/camera/depth"]))
    assert DESIGN_TOPICS <= topics
    assert decoded > 30
    assert read_ground_truth(files[0])["task"] == "put_block_on_plate"


# `vlmimic ground`'s default is pixel-only perception (colour, depth and the gripper's mesh registered to
# it); the privileged channels (recorded masks and gripper pose) only when asked for
PERCEPTION_OPTIONS = {"pixels": [], "privileged": ["--segmenter", "instances", "--hand", "recorded"]}


@pytest.fixture(scope="module", params=list(PERCEPTION_OPTIONS))
def grounded(request, tiny_demos, tmp_path_factory):
    """`vlmimic ground --json` on a demo and on the same demo with its ground_truth record deleted."""
    root = tmp_path_factory.mktemp(f"ground_{request.param}")
    original = tiny_demos["put_block_on_plate"]
    stripped = root / "no_truth.mcap"
    copy_without_ground_truth(original, stripped)
    assert read_ground_truth(stripped) is None
    outputs = {}
    for name, video in (("original", original), ("stripped", stripped)):
        result = vlmimic("ground", str(video), "--out", str(root / name), "--json", *PERCEPTION_OPTIONS[request.param])
        outputs[name] = json.loads(result.stdout)
    return outputs, root, request.param


# with pixels, objects are named by what they look like (the red block a red box, the plate a blue disc)
INSTRUCTIONS = {"pixels": "put the red_box on the blue_disc", "privileged": "put the block on the plate"}


def test_ground_json_has_the_design_shape(grounded):
    outputs, _, perception = grounded
    document = outputs["original"]
    assert set(document) == {"video", "instruction", "objects", "segments", "perception", "hand", "timings_s"}
    assert document["hand"] == "gripper"
    assert document["instruction"] == INSTRUCTIONS[perception]
    assert [s["phase"] for s in document["segments"]] == ["grasp", "manipulation"]
    assert document["perception"] == perception


def test_deleting_ground_truth_changes_no_grounding_output(grounded):
    documents, root, _ = grounded
    without_volatile = [{k: v for k, v in d.items() if k not in ("video", "timings_s")} for d in documents.values()]
    assert without_volatile[0] == without_volatile[1]
    tables = sorted((root / "original").glob("*.parquet"))
    assert len(tables) == 7          # keyframes, detections, distances, segments, subtasks, interactions, hand
    for table in tables:
        assert_same_table(pd.read_parquet(table), pd.read_parquet(root / "stripped" / table.name), table.name)


def assert_same_value(x, y, where: str) -> None:
    """Equal, numbers up to floating-point summation order (Open3D's ICP reduces in parallel threads)."""
    if isinstance(x, (np.ndarray, list, tuple)):
        assert len(x) == len(y), where
        for i, (a, b) in enumerate(zip(x, y)):
            assert_same_value(a, b, f"{where}[{i}]")
    elif isinstance(x, (float, np.floating)) and not isinstance(x, bool):
        assert np.isclose(x, y, rtol=1e-9, atol=1e-12, equal_nan=True), where
    else:
        assert x == y, where


def assert_same_table(a: pd.DataFrame, b: pd.DataFrame, name: str) -> None:
    assert list(a.columns) == list(b.columns) and len(a) == len(b), name
    for column in a.columns:
        assert_same_value(a[column].tolist(), b[column].tolist(), f"{name}.{column}")


@pytest.mark.parametrize("content, problem", [(b"", "empty"), (b"not an mcap file at all", "MCAP")])
def test_bad_video_gives_one_clear_line_naming_the_file(tmp_path, content, problem):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(content)
    result = vlmimic("ground", str(bad), "--out", str(tmp_path / "out"), check=False)
    lines = result.stderr.strip().splitlines()
    assert result.returncode != 0 and len(lines) == 1
    assert str(bad) in lines[0]
    assert result.stdout == ""


def test_unknown_task_is_refused_with_the_known_ones():
    result = vlmimic("demos", "--tasks", "fly_to_moon", "--out", "/tmp/unused", check=False)
    assert result.returncode == 2
    assert "fly_to_moon" in result.stderr and "open_drawer" in result.stderr


def test_ground_writes_a_foxglove_mcap_of_the_grounding(grounded):
    from mcap.reader import make_reader

    with open(grounded[1] / "original" / "grounding.mcap", "rb") as stream:
        topics = {channel.topic for channel in make_reader(stream).get_summary().channels.values()}
    assert {"/grounding/masks", "/grounding/cloud", "/grounding/trajectories"} <= topics
