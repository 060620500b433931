"""Stage `constraint_learning`: grasp regions and manipulation constraints of one video's demos."""

import dagster as dg
import pandas as pd

from vlmimic_pipeline.defs.common import ConstraintLearningConfig
from vlmimic_pipeline.defs.partitions import videos
from vlmimic_pipeline.defs.resources import ReasonerResource
from vlmimic_pipeline.io.artifacts import ArtifactBundle
from vlmimic_pipeline.reasoning.queries import GraspGrouping, ManipulationConstraint
from vlmimic_pipeline.skills.constraints import (
    grasp_demos, learn_grasp_constraints, learn_manipulation_constraints, manipulation_demos)

REPRODUCTION_LIMIT_M = 0.02


@dg.asset(partitions_def=videos, group_name="constraint_learning", kinds={"parquet", "png"},
          code_version=f"grasp-constraints-2+{GraspGrouping.template_version()}")
def grasp_constraints(context: dg.AssetExecutionContext, interactions, subtasks, reasoner: ReasonerResource,
                      config: ConstraintLearningConfig) -> dg.Output:
    """Bounded grasp regions (normalised object coordinates) with the indexed grasp picture."""
    items = grasp_demos(interactions.tables["interactions"], subtasks.tables["subtasks"], context.partition_key)
    learned = learn_grasp_constraints(items, reasoner.get(), config.learning())
    summary = pd.DataFrame([{"object": c.object, "description": c.description, "semantic": c.semantic,
                             "demos": len(c.demos), "groups": len(c.groups), "cone_deg": c.region.cone_deg}
                            for c, _ in learned])
    bundle = ArtifactBundle(tables={"grasp_constraints": summary},
                            files={f"grasp_{i}.png": png for i, (_, png) in enumerate(learned)},
                            doc={"constraints": [c.as_dict() for c, _ in learned]})
    return dg.Output(bundle, metadata={"constraints": len(learned), "grasp_grouping": config.grasp_grouping,
                                       "semantic": dg.MetadataValue.json([c.semantic for c, _ in learned])})


@dg.asset(partitions_def=videos, group_name="constraint_learning", kinds={"parquet", "python"},
          code_version=f"manipulation-constraints-3+{ManipulationConstraint.template_version()}")
def manipulation_constraints(context: dg.AssetExecutionContext, interactions, reasoner: ReasonerResource,
                             config: ConstraintLearningConfig) -> dg.Output:
    """Semantic constraint and sandbox-checked trajectory code per manipulation subtask."""
    items = manipulation_demos(interactions.tables["interactions"], context.partition_key)
    learned = learn_manipulation_constraints(items, reasoner.get(), config.learning())
    summary = pd.DataFrame([{"slave": r.slave, "master": r.master, "description": r.description,
                             "semantic": r.semantic, "family": r.family, "demos": len(r.demos),
                             "reproduction_error_m": r.reproduction_error_m, "path_deviation_m": r.path_deviation_m}
                            for r, _ in learned])
    files = {}
    for i, (record, png) in enumerate(learned):
        files[f"trajectory_{i}.py"] = record.code.encode()
        files[f"trajectory_{i}.png"] = png
    bundle = ArtifactBundle(tables={"manipulation_constraints": summary}, files=files,
                            doc={"constraints": [r.as_dict() for r, _ in learned]})
    worst = float(summary["reproduction_error_m"].max()) if len(summary) else 0.0
    return dg.Output(bundle, metadata={"constraints": len(learned), "worst_reproduction_error_m": worst,
                                       "families": ", ".join(summary["family"]) if len(summary) else "",
                                       "representation": config.representation})


@dg.asset_check(asset=manipulation_constraints)
def trajectory_code_reproduces_demo(manipulation_constraints) -> dg.AssetCheckResult:
    """The sandboxed trajectory code, given the demo's own objects, ends where the demonstration ended."""
    table = manipulation_constraints.tables["manipulation_constraints"]
    worst = float(table["reproduction_error_m"].max()) if len(table) else float("nan")
    deviation = float(table["path_deviation_m"].max()) if len(table) else float("nan")
    return dg.AssetCheckResult(passed=len(table) > 0 and worst <= REPRODUCTION_LIMIT_M,
                               metadata={"worst_end_error_m": worst, "limit_m": REPRODUCTION_LIMIT_M,
                                         "worst_path_deviation_m": deviation})
