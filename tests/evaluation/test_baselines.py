"""Baselines: episode tables with reasons, BC training that learns and is cached, replay and CaP succeed."""

from __future__ import annotations

import numpy as np
import pytest

from vlmimic_pipeline.grounding.pipeline import ground, video_knowledge_of
from vlmimic_pipeline.evaluation import baselines as bl
from vlmimic_pipeline.evaluation.baselines import BASELINES, BCConfig, load_or_train_bc, run_baseline_trials
from vlmimic_pipeline.evaluation.episodes import EPISODE_COLUMNS, evaluation_seeds
from vlmimic_pipeline.geometry import make_matrix
from vlmimic_pipeline.skills.sandbox import run_trajectory_code

TINY_BC = {"demos": 4, "epochs": 30, "hidden": 64, "budget_factor": 0.2}   # seconds, not minutes
TRIALS = {"open_loop_replay": 4, "code_as_policies": 2, "behaviour_cloning": 2}   # replay: 2 of 4 measured
PERCEPTION = {"open_loop_replay": "privileged", "code_as_policies": "privileged", "behaviour_cloning": "state"}


@pytest.fixture(scope="module")
def bank(tmp_path_factory):
    """The knowledge bank of one put_block_on_plate demo (the first of `vlmimic demos --seed 0`), learned
    with the pipeline's grounding and learning functions.

    Recorded at the default frame rate: the tiny 8 fps fixture's keypoints hold a tracking glitch (an
    80 deg tilt mid-carry) that a verbatim replay reproduces, so it never succeeds from that video.
    """
    from vlmimic_pipeline.grounding.observation import PerceptionConfig
    from vlmimic_pipeline.io.mcap_video import DemoVideo
    from vlmimic_pipeline.reasoning.protocol import make_reasoner
    from vlmimic_pipeline.sim.demos import demo_seed
    from vlmimic_pipeline.sim.recorder import record
    from vlmimic_pipeline.skills.bank import build_knowledge_bank

    path = record("put_block_on_plate", "seen", demo_seed(0, "put_block_on_plate", 0),
                  tmp_path_factory.mktemp("demo") / "put_block_on_plate_seen_0_0.mcap").path
    reasoner = make_reasoner("geometric")
    knowledge = video_knowledge_of(ground(DemoVideo(path), PerceptionConfig(), reasoner), path.stem)
    return build_knowledge_bank([knowledge], reasoner)


@pytest.fixture(scope="module")
def work_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("baselines")


@pytest.fixture(scope="module")
def tables(bank, work_dir):
    return {name: run_baseline_trials(name, "put_block_on_plate", "seen", trials=TRIALS[name], bank=bank,
                                      work_dir=work_dir,
                                      options=TINY_BC if name == "behaviour_cloning" else None)
            for name in BASELINES}


def test_the_three_baselines_are_registered():
    assert set(BASELINES) == {"open_loop_replay", "behaviour_cloning", "code_as_policies"}


@pytest.mark.parametrize("name", sorted(PERCEPTION))
def test_every_baseline_returns_the_episode_table(tables, name):
    table = tables[name]
    assert list(table.columns) == EPISODE_COLUMNS
    assert table["seed"].tolist() == evaluation_seeds("put_block_on_plate", "seen", TRIALS[name])
    assert set(table["variant"]) == {name} and set(table["reasoner"]) == {"none"}
    assert set(table["perception"]) == {PERCEPTION[name]}
    assert (table.loc[~table["success"], "failure_reason"].str.len() > 0).all()
    assert (table["steps"] > 0).all()          # every episode really ran the simulator


def test_open_loop_replay_succeeds_sometimes(tables):
    assert tables["open_loop_replay"]["success"].any(), tables["open_loop_replay"]["failure_reason"].tolist()


def test_code_as_policies_puts_the_block_on_the_plate(tables):
    assert tables["code_as_policies"]["success"].all(), tables["code_as_policies"]["failure_reason"].tolist()


@pytest.mark.parametrize("name, task, bank_given, reason", [
    ("code_as_policies", "press_button", False, "no hand-written program for press_button"),
    ("open_loop_replay", "put_block_on_plate", False, "needs a knowledge bank"),
])
def test_a_baseline_that_cannot_run_fails_every_row_with_its_reason(name, task, bank_given, reason, tmp_path):
    table = run_baseline_trials(name, task, "seen", trials=2, bank=None, work_dir=tmp_path)
    assert list(table.columns) == EPISODE_COLUMNS and len(table) == 2
    assert not table["success"].any() and table["failure_reason"].str.contains(reason).all()


def test_behaviour_cloning_reduces_the_loss_and_is_cached(work_dir, tables, monkeypatch):
    config = BCConfig(**{k: v for k, v in TINY_BC.items() if k != "budget_factor"})
    monkeypatch.setattr(bl, "train_bc_policy", lambda *a, **k: pytest.fail("retrained a cached policy"))
    policy, trained = load_or_train_bc("put_block_on_plate", config, work_dir)   # `tables` trained it
    assert not trained
    assert policy.losses[-1] < 0.5 * policy.losses[0]
    assert policy.labels == ["block", "plate"] and 0.04 < policy.opening_threshold < 0.08
    # a different training config is a different cache entry
    assert BCConfig(**{**TINY_BC, "epochs": 31}).key("put_block_on_plate") != config.key("put_block_on_plate")
    assert BCConfig(**{**TINY_BC, "budget_factor": 3.0}).key("put_block_on_plate") == config.key("put_block_on_plate")


def test_behaviour_cloning_predicts_the_demonstrated_motion(work_dir, tables):
    from vlmimic_pipeline.sim.demos import state_only_trajectories

    policy, _ = load_or_train_bc("put_block_on_plate", BCConfig(**{k: v for k, v in TINY_BC.items()
                                                                   if k != "budget_factor"}), work_dir)
    table = state_only_trajectories("put_block_on_plate", "seen", 1, 0, progress=lambda line: None)  # a training demo
    errors, still = [], []
    for observation, action in zip(table["observation"][::10], table["action"][::10]):
        target, _ = policy.act(observation)
        errors.append(np.linalg.norm(target[:3] - np.asarray(action[:3])))
        still.append(np.linalg.norm(np.asarray(observation[:3]) - np.asarray(action[:3])))
    assert np.mean(errors) < np.mean(still)    # better than standing still


def test_exact_region_and_literal_code_replay_the_demo_verbatim():
    T = make_matrix(np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1.0]]), [0.004, -0.003, 0.002])
    sample = bl.exact_region(T.tolist(), [0.05, 0.06, 0.04], 0.045).sample([0.05, 0.06, 0.04],
                                                                          np.random.default_rng(0), 3)
    assert all(np.allclose(s, T, atol=1e-9) for s in sample)
    poses = [[0.1, 0.0, 0.05, 0, 0, 0, 1], [0.0, 0.02, 0.03, 0, 0, 0.7071068, 0.7071068]]
    out = run_trajectory_code(bl.literal_trajectory_code(poses), {"slave": {}, "master": {}})
    assert np.allclose(out, poses, atol=1e-6)
