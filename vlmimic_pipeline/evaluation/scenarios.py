"""Scenario keys (task x environment), and which scenarios a folder of demonstrations calls for.

Choosing what to evaluate is evaluation's business, so `demonstrated_scenarios` may read the videos'
ground truth (the task that was demonstrated); grounding and learning never do.
"""

from __future__ import annotations

from pathlib import Path


def scenario_key(task_id: str, env: str) -> str:
    return f"{task_id}@{env}"


def parse_scenario(key: str) -> tuple[str, str]:
    task_id, _, env = key.partition("@")
    return task_id, env


def demonstrated_scenarios(video_dir) -> list[str]:
    """Every environment of each task the recordings under ``video_dir`` name in their ground truth."""
    from vlmimic_pipeline.io.convert import find_recordings
    from vlmimic_pipeline.io.mcap_video import VideoFormatError, read_ground_truth
    from vlmimic_pipeline.sim.tasks import TASKS

    tasks = set()
    for path in find_recordings([Path(video_dir)]):
        try:
            truth = read_ground_truth(path) if path.is_file() else None
        except VideoFormatError:
            truth = None        # quarantined by ingestion, with its reason
        if truth and truth.get("task") in TASKS:
            tasks.add(truth["task"])
    return [scenario_key(t, env) for t in sorted(tasks) for env in TASKS[t].environments]
