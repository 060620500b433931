"""Partitions: one per video (dynamic), one per scenario (task x environment), one per variant."""

import dagster as dg

from vlmimic_pipeline.evaluation.variants import VARIANTS
from vlmimic_pipeline.sim.tasks import task_ids

# environments whose scenes the task modules build so far (DESIGN §7); "unseen" joins with issue 3
ENVIRONMENTS = ("seen",)

videos = dg.DynamicPartitionsDefinition(name="videos")


def scenario_key(task_id: str, env: str) -> str:
    return f"{task_id}@{env}"


def parse_scenario(key: str) -> tuple[str, str]:
    task_id, _, env = key.partition("@")
    return task_id, env


scenarios = dg.StaticPartitionsDefinition([scenario_key(t, e) for t in task_ids() for e in ENVIRONMENTS])
variants = dg.StaticPartitionsDefinition(sorted(VARIANTS))
evaluations = dg.MultiPartitionsDefinition({"scenario": scenarios, "variant": variants})
