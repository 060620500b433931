"""Partitions: one per video (dynamic), one per scenario (task x environment), one per variant."""

import dagster as dg

from vlmimic_pipeline.evaluation.scenarios import parse_scenario, scenario_key  # noqa: F401  (re-exported)
from vlmimic_pipeline.sim.tasks import get_task, task_ids

videos = dg.DynamicPartitionsDefinition(name="videos")


# every environment each task builds (DESIGN §7)
scenarios = dg.StaticPartitionsDefinition([scenario_key(t, e) for t in task_ids() for e in get_task(t).environments])
# The variants evaluated on this instance: "default", and whichever registered ablations and baselines
# a user enables (`vlmimic run --variants ...`); eager automation then covers only those.
variants = dg.DynamicPartitionsDefinition(name="variants")
DEFAULT_VARIANTS = ("default",)
evaluations = dg.MultiPartitionsDefinition({"scenario": scenarios, "variant": variants})
