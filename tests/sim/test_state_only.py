"""State-only obs-action demonstrations (for the learned baselines): no rendering, consistent rows."""

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from vlmimic_pipeline.sim.demos import state_only_trajectories, write_state_only_demos


@pytest.mark.parametrize("task_id", ["put_block_on_plate", "open_drawer"])
def test_actions_are_the_next_observed_tcp_state(task_id):
    table = state_only_trajectories(task_id, "seen", 3, 0, progress=lambda line: None)
    assert sorted(table.episode.unique()) == [0, 1, 2]
    for _, episode in table.groupby("episode"):
        obs, act = np.stack(episode.observation), np.stack(episode.action)
        assert obs.shape[1] == 8 + 7 * len(table.attrs["objects"]) and act.shape[1] == 8
        np.testing.assert_allclose(act[:-1, :8], obs[1:, :8])       # action t == tcp state t+1
        assert episode.step.is_monotonic_increasing


def test_written_dataset_names_its_layout(tmp_path):
    lines = []
    (path,) = write_state_only_demos(["put_block_on_plate"], 2, "seen", 1, tmp_path, progress=lines.append)
    table = pq.read_table(path)
    meta = json.loads(table.schema.metadata[b"vlmimic"])
    assert meta["task"] == "put_block_on_plate" and meta["objects"] == ["block", "plate"]
    assert set(table.column("episode").to_pylist()) == {0, 1}
    assert any("2 state-only demos" in line for line in lines)
