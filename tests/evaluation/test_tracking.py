"""MLflow tracking into a temporary SQLite store: runs, metrics, tags and artifacts round-trip."""

from pathlib import Path

import pandas as pd
import pytest

from vlmimic_pipeline.evaluation.tracking import (
    TrackingConfig,
    artifact_dir,
    download_artifact,
    download_episodes,
    episode_metrics,
    log_evaluation,
    log_report,
    read_runs,
)


def make_episodes(task: str, outcomes: list[bool], variant: str = "default") -> pd.DataFrame:
    return pd.DataFrame({
        "task": task,
        "env": "seen",
        "variant": variant,
        "seed": range(len(outcomes)),
        "success": outcomes,
        "failure_reason": ["" if ok else "grasp_slipped" for ok in outcomes],
        "planning_time_s": [0.5 * (i + 1) for i in range(len(outcomes))],
        "steps": [100 * (i + 1) for i in range(len(outcomes))],
        "attempts": 1,
        "reasoner": "geometric",
        "perception": "pixels",
    })


@pytest.fixture(scope="module")
def store(tmp_path_factory) -> TrackingConfig:
    root = tmp_path_factory.mktemp("mlflow")
    return TrackingConfig(tracking_uri=f"sqlite:///{root}/db/mlflow.db", artifact_root=str(root / "artifacts"))


@pytest.fixture(scope="module")
def logged(store, tmp_path_factory):
    """Two evaluation runs in one experiment, the first with an extra bytes and file artifact."""
    note = tmp_path_factory.mktemp("inputs") / "note.txt"
    note.write_text("from a path")
    drawer = log_evaluation(
        store, experiment="suite-test", run_name="open_drawer/seen/default",
        episodes=make_episodes("open_drawer", [True, True, False, True]),
        params={"trials": 4, "reasoner": "geometric"},
        tags={"dagster_run_id": "run-1", "partition": "open_drawer|seen|default", "code_version": "eval-1"},
        artifacts={"plots/raw.bin": b"\x00\x01binary", "renamed_note.txt": note},
    )
    cube = log_evaluation(
        store, experiment="suite-test", run_name="pick_cube/seen/no_comparison",
        episodes=make_episodes("pick_cube", [False, True], variant="no_comparison"),
        params={"trials": 2}, tags={"dagster_run_id": "run-1", "partition": "pick_cube|seen|no_comparison"},
    )
    return {"drawer": drawer, "cube": cube}


def test_two_runs_read_back_with_metrics(store, logged):
    runs = read_runs(store, "suite-test").set_index("run_id")
    assert set(runs.index) == set(logged.values())
    drawer = runs.loc[logged["drawer"]]
    assert drawer["run_name"] == "open_drawer/seen/default"
    assert drawer["status"] == "FINISHED"
    assert drawer["metrics.success_rate"] == pytest.approx(0.75)
    assert drawer["metrics.successes"] == 3 and drawer["metrics.trials"] == 4
    assert drawer["metrics.mean_planning_time_s"] == pytest.approx(1.25)
    assert drawer["metrics.mean_steps"] == pytest.approx(250)
    assert runs.loc[logged["cube"], "metrics.success_rate"] == pytest.approx(0.5)


@pytest.mark.parametrize("column, expected", [
    ("tags.dagster_run_id", "run-1"),
    ("tags.partition", "open_drawer|seen|default"),
    ("tags.code_version", "eval-1"),
    ("params.trials", "4"),
    ("params.reasoner", "geometric"),
])
def test_tags_and_params_present(store, logged, column, expected):
    runs = read_runs(store, "suite-test").set_index("run_id")
    assert runs.loc[logged["drawer"], column] == expected


def test_episode_table_artifact_downloads(store, logged):
    episodes = download_episodes(store, logged["drawer"])
    pd.testing.assert_frame_equal(episodes, make_episodes("open_drawer", [True, True, False, True]))


@pytest.mark.parametrize("name, content", [
    ("plots/raw.bin", b"\x00\x01binary"),
    ("renamed_note.txt", b"from a path"),
])
def test_extra_artifacts_downloadable(store, logged, tmp_path, name, content):
    assert download_artifact(store, logged["drawer"], name, tmp_path).read_bytes() == content


def test_artifacts_live_under_the_experiment_folder(store, logged):
    folder = artifact_dir(store, logged["cube"])
    assert folder is not None and (folder / "episodes.parquet").is_file()
    assert folder.is_relative_to(Path(store.artifact_root) / "suite-test")


def test_log_report_keeps_files_side_by_side(store, tmp_path):
    (tmp_path / "report.html").write_text('<img src="plot.png">')
    (tmp_path / "plot.png").write_bytes(b"png")
    run_id = log_report(store, experiment="suite-test", run_name="report",
                        files={"html": tmp_path / "report.html", "plots": [tmp_path / "plot.png"]},
                        tags={"dagster_run_id": "run-2"})
    folder = artifact_dir(store, run_id)
    assert sorted(p.name for p in folder.iterdir()) == ["plot.png", "report.html"]
    assert read_runs(store, "suite-test").set_index("run_id").loc[run_id, "tags.dagster_run_id"] == "run-2"


def test_unknown_experiment_reads_empty(store):
    assert read_runs(store, "never-logged").empty


def test_failed_logging_marks_run_failed(store, tmp_path):
    with pytest.raises(FileNotFoundError):
        log_evaluation(store, experiment="suite-failing", run_name="broken",
                       episodes=make_episodes("open_drawer", [True]), params={}, tags={},
                       artifacts={"missing.txt": tmp_path / "does-not-exist.txt"})
    assert read_runs(store, "suite-failing")["status"].tolist() == ["FAILED"]


@pytest.mark.parametrize("outcomes, expected_rate", [([True, False, False, False], 0.25), ([], None)])
def test_episode_metrics(outcomes, expected_rate):
    metrics = episode_metrics(make_episodes("t", outcomes))
    assert metrics["trials"] == len(outcomes)
    assert metrics.get("success_rate") == expected_rate
