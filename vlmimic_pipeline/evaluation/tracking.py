"""MLflow tracking of evaluation runs: one run per (scenario, variant), plus the report.

Uses ``MlflowClient`` against an explicit tracking URI (no global ``mlflow.set_tracking_uri``
state) and a SQLite store. MLflow is imported lazily so that loading the Dagster definitions
stays fast, and with telemetry switched off before the first import.
"""

from __future__ import annotations

import contextlib
import fcntl
import logging
import os
import re
import shutil
import tempfile
import threading
import time
import warnings
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any
from urllib.parse import unquote, urlparse

import pandas as pd

if TYPE_CHECKING:
    from mlflow import MlflowClient

EPISODES_ARTIFACT = "episodes.parquet"
# MLflow's log_batch limits (mlflow.utils.validation).
_MAX_PARAMS_PER_BATCH = 100
_MAX_TAGS_PER_BATCH = 100
_MAX_PARAM_VALUE_CHARS = 6000
_NOISY_LOGGERS = ("mlflow.store.db.utils", "alembic", "alembic.runtime.migration")


@dataclass(frozen=True)
class TrackingConfig:
    """Where runs and artifacts go.

    tracking_uri: e.g. ``sqlite:////abs/dagster_home/mlflow.db``.
    artifact_root: absolute path or ``file:`` URI; experiments get ``<artifact_root>/<experiment>``.
    """

    tracking_uri: str
    artifact_root: str


# ---------------------------------------------------------------------------------------------
# client set-up


_clients: dict[str, "MlflowClient"] = {}
_clients_lock = threading.Lock()


def _import_mlflow():
    """Import mlflow with telemetry off, whoever imported it first."""
    # mlflow reads these when it is imported; a user's explicit setting wins.
    os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
    os.environ.setdefault("DO_NOT_TRACK", "true")
    os.environ.setdefault("MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR", "false")  # read per call
    import mlflow
    from mlflow.telemetry.client import get_telemetry_client, set_telemetry_client
    from mlflow.telemetry.utils import is_telemetry_disabled

    if get_telemetry_client() is not None and is_telemetry_disabled():
        set_telemetry_client()  # mlflow was imported before us: drop the client it made
    return mlflow


@contextlib.contextmanager
def _quiet_set_up() -> Iterator[None]:
    """Hide MLflow's INFO lines about creating its tables and its own SQLAlchemy deprecations."""
    saved = {name: logging.getLogger(name).level for name in _NOISY_LOGGERS}
    for name in _NOISY_LOGGERS:
        logging.getLogger(name).setLevel(logging.WARNING)
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", category=DeprecationWarning, module=r"mlflow(\.|$)")
            yield
    finally:
        for name, level in saved.items():
            logging.getLogger(name).setLevel(level)


def _sqlite_path(tracking_uri: str) -> Path | None:
    if not tracking_uri.startswith("sqlite:///"):
        return None
    path = tracking_uri[len("sqlite:///"):]
    return None if path in ("", ":memory:") else Path(path)


@contextlib.contextmanager
def _creation_lock(tracking_uri: str) -> Iterator[None]:
    """Serialise database creation across processes (parallel Dagster steps share one file)."""
    db_path = _sqlite_path(tracking_uri)
    if db_path is None:
        yield
        return
    db_path.parent.mkdir(parents=True, exist_ok=True)
    with open(db_path.with_name(db_path.name + ".lock"), "a+") as lock_file:
        fcntl.flock(lock_file, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock_file, fcntl.LOCK_UN)


def get_client(config: TrackingConfig) -> "MlflowClient":
    """One client per tracking URI and process; the first call creates/migrates the database."""
    with _clients_lock:
        client = _clients.get(config.tracking_uri)
        if client is None:
            with _quiet_set_up():
                mlflow = _import_mlflow()
                with _creation_lock(config.tracking_uri):
                    client = mlflow.MlflowClient(tracking_uri=config.tracking_uri)
                    client.search_experiments(max_results=1)  # builds the store (tables) now
            _clients[config.tracking_uri] = client
        return client


def _artifact_root_uri(artifact_root: str) -> str:
    if re.match(r"^[a-zA-Z][a-zA-Z0-9+.-]*://", artifact_root) or artifact_root.startswith("file:"):
        return artifact_root.rstrip("/")
    path = Path(artifact_root)
    if not path.is_absolute():
        raise ValueError(f"artifact_root must be absolute or a URI, got {artifact_root!r}")
    return path.as_uri()


def _safe_dir_name(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("_") or "experiment"


def _experiment_id(client: "MlflowClient", config: TrackingConfig, experiment: str) -> str:
    from mlflow.exceptions import MlflowException

    found = client.get_experiment_by_name(experiment)
    if found is not None:
        if found.lifecycle_stage == "deleted":
            client.restore_experiment(found.experiment_id)
        return found.experiment_id
    location = f"{_artifact_root_uri(config.artifact_root)}/{_safe_dir_name(experiment)}"
    try:
        return client.create_experiment(experiment, artifact_location=location)
    except MlflowException:
        # Another process created it between our lookup and create.
        found = client.get_experiment_by_name(experiment)
        if found is None:
            raise
        return found.experiment_id


# ---------------------------------------------------------------------------------------------
# logging


def episode_metrics(episodes: pd.DataFrame) -> dict[str, float]:
    """Aggregate figures of an episode table: success rate, counts, mean planning time and steps."""
    trials = int(len(episodes))
    successes = int(episodes["success"].astype(bool).sum()) if trials else 0
    metrics: dict[str, float] = {"successes": float(successes), "trials": float(trials)}
    if trials:
        metrics["success_rate"] = successes / trials
        metrics["mean_planning_time_s"] = float(episodes["planning_time_s"].astype(float).mean())
        metrics["mean_steps"] = float(episodes["steps"].astype(float).mean())
        if "attempts" in episodes:
            metrics["mean_attempts"] = float(episodes["attempts"].astype(float).mean())
        by_task = episodes.groupby("task")["success"].agg(["sum", "count"])
        if len(by_task) > 1:  # a run usually is one task; per-task figures only add when mixed
            for task, row in by_task.iterrows():
                metrics[f"success_rate.{task}"] = float(row["sum"]) / float(row["count"])
    return metrics


def _param_value(value: Any) -> str:
    text = str(value)
    return text if len(text) <= _MAX_PARAM_VALUE_CHARS else text[: _MAX_PARAM_VALUE_CHARS - 3] + "..."


def _chunks(items: list, size: int) -> Iterator[list]:
    for start in range(0, len(items), size):
        yield items[start: start + size]


def _log_files(client: "MlflowClient", run_id: str, files: Mapping[str, bytes | Path]) -> None:
    """Log named files; a name may contain folders ('plots/a.png'). Bytes are written first."""
    with tempfile.TemporaryDirectory(prefix="vlmimic-mlflow-") as staging:
        for name, content in files.items():
            relative = Path(name)
            if relative.is_absolute() or ".." in relative.parts or not relative.name:
                raise ValueError(f"artifact name must be a relative file path, got {name!r}")
            folder = None if relative.parent == Path(".") else relative.parent.as_posix()
            if isinstance(content, (bytes, bytearray)):
                staged = Path(staging, relative)
                staged.parent.mkdir(parents=True, exist_ok=True)
                staged.write_bytes(bytes(content))
            else:
                source = Path(content)
                if source.is_dir():
                    client.log_artifacts(run_id, str(source), artifact_path=relative.as_posix())
                    continue
                if not source.is_file():
                    raise FileNotFoundError(f"artifact {name!r}: no such file {source}")
                if source.name == relative.name:
                    staged = source
                else:  # MLflow names an artifact after its file; stage a copy under the wanted name
                    staged = Path(staging, relative)
                    staged.parent.mkdir(parents=True, exist_ok=True)
                    shutil.copyfile(source, staged)
            client.log_artifact(run_id, str(staged), artifact_path=folder)


@contextlib.contextmanager
def _run(client: "MlflowClient", experiment_id: str, run_name: str, tags: Mapping[str, Any]):
    run = client.create_run(experiment_id, run_name=run_name,
                            tags={str(k): str(v) for k, v in tags.items()})
    try:
        yield run.info.run_id
    except BaseException:
        client.set_terminated(run.info.run_id, status="FAILED")
        raise
    client.set_terminated(run.info.run_id, status="FINISHED")


def log_evaluation(
    config: TrackingConfig,
    *,
    experiment: str,
    run_name: str,
    episodes: pd.DataFrame,
    params: Mapping[str, Any],
    tags: Mapping[str, Any],
    artifacts: Mapping[str, bytes | Path] | None = None,
) -> str:
    """Log one (scenario, variant) evaluation as an MLflow run; return its run id.

    Params, metrics and tags go in one ``log_batch``; the episode table is logged as
    ``episodes.parquet`` and each of ``artifacts`` under its name.
    """
    from mlflow.entities import Metric, Param, RunTag

    client = get_client(config)
    experiment_id = _experiment_id(client, config, experiment)
    timestamp_ms = int(time.time() * 1000)
    metrics = [Metric(key, value, timestamp_ms, 0) for key, value in episode_metrics(episodes).items()]
    param_list = [Param(str(k), _param_value(v)) for k, v in params.items()]
    tag_list = [RunTag(str(k), str(v)) for k, v in tags.items()]
    with _run(client, experiment_id, run_name, {}) as run_id:
        param_batches = list(_chunks(param_list, _MAX_PARAMS_PER_BATCH)) or [[]]
        tag_batches = list(_chunks(tag_list, _MAX_TAGS_PER_BATCH)) or [[]]
        for index in range(max(len(param_batches), len(tag_batches))):
            client.log_batch(
                run_id,
                metrics=metrics if index == 0 else [],
                params=param_batches[index] if index < len(param_batches) else [],
                tags=tag_batches[index] if index < len(tag_batches) else [],
            )
        _log_files(client, run_id, {EPISODES_ARTIFACT: episodes.to_parquet(index=False)})
        if artifacts:
            _log_files(client, run_id, artifacts)
    return run_id


def log_report(
    config: TrackingConfig,
    *,
    experiment: str,
    run_name: str,
    files: Mapping[str, Path | Sequence[Path]],
    tags: Mapping[str, Any],
) -> str:
    """Log a report's files as one run; return its run id.

    Keys are labels; every file is logged at the artifact root under its own name, so the
    HTML's relative ``<img src="plot.png">`` links keep working in the MLflow UI. Accepts
    ``build_report``'s result directly (its ``plots`` value is a list).
    """
    by_name: dict[str, Path] = {}
    for label, value in files.items():
        paths = [value] if isinstance(value, (str, Path)) else list(value)
        for path in map(Path, paths):
            if path.name in by_name and by_name[path.name] != path:
                raise ValueError(f"two report files named {path.name!r} ({label})")
            by_name[path.name] = path
    client = get_client(config)
    experiment_id = _experiment_id(client, config, experiment)
    with _run(client, experiment_id, run_name, tags) as run_id:
        _log_files(client, run_id, by_name)
    return run_id


# ---------------------------------------------------------------------------------------------
# reading back


def read_runs(config: TrackingConfig, experiment: str) -> pd.DataFrame:
    """All runs of an experiment, newest first: run_id, run_name, status, artifact_uri,
    start_time, then ``params.*``, ``metrics.*`` and ``tags.*`` columns."""
    base = ["run_id", "run_name", "status", "artifact_uri", "start_time"]
    client = get_client(config)
    found = client.get_experiment_by_name(experiment)
    if found is None:
        return pd.DataFrame(columns=base)
    rows: list[dict[str, Any]] = []
    page_token = None
    while True:
        page = client.search_runs([found.experiment_id], max_results=1000, page_token=page_token,
                                  order_by=["attributes.start_time DESC"])
        for run in page:
            row: dict[str, Any] = {
                "run_id": run.info.run_id,
                "run_name": run.info.run_name,
                "status": run.info.status,
                "artifact_uri": run.info.artifact_uri,
                "start_time": pd.to_datetime(run.info.start_time, unit="ms", utc=True),
            }
            row.update({f"params.{k}": v for k, v in run.data.params.items()})
            row.update({f"metrics.{k}": v for k, v in run.data.metrics.items()})
            row.update({f"tags.{k}": v for k, v in run.data.tags.items()})
            rows.append(row)
        page_token = page.token
        if not page_token:
            break
    return pd.DataFrame(rows, columns=None if rows else base)


def download_episodes(config: TrackingConfig, run_id: str) -> pd.DataFrame:
    """The episode table logged with a run."""
    return pd.read_parquet(download_artifact(config, run_id, EPISODES_ARTIFACT))


def download_artifact(config: TrackingConfig, run_id: str, name: str, dst: Path | None = None) -> Path:
    """Download one artifact of a run (to a temporary folder unless ``dst`` is given)."""
    client = get_client(config)
    target = Path(dst) if dst is not None else Path(tempfile.mkdtemp(prefix="vlmimic-mlflow-"))
    target.mkdir(parents=True, exist_ok=True)
    return Path(client.download_artifacts(run_id, name, str(target)))


def artifact_dir(config: TrackingConfig, run_id: str) -> Path | None:
    """Local folder of a run's artifacts when the artifact store is a local file system."""
    uri = get_client(config).get_run(run_id).info.artifact_uri
    parsed = urlparse(uri)
    if parsed.scheme in ("", "file"):
        return Path(unquote(parsed.path))
    return None
