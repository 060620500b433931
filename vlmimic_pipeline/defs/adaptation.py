"""Stage `adaptation`: plan and constraints for one scenario's scene, from the knowledge bank."""

import cv2
import dagster as dg

from vlmimic_pipeline.adaptation.planning import adapt_skill
from vlmimic_pipeline.defs.common import PerceptionResource
from vlmimic_pipeline.defs.partitions import parse_scenario, scenarios
from vlmimic_pipeline.defs.resources import EvaluationSettings, ReasonerResource
from vlmimic_pipeline.evaluation.episodes import evaluation_seeds, observe_scenario
from vlmimic_pipeline.io.artifacts import ArtifactBundle
from vlmimic_pipeline.io.records import bank_from_bundle
from vlmimic_pipeline.reasoning.queries import HighLevelPlan


@dg.asset(partitions_def=scenarios, group_name="adaptation", kinds={"json", "pybullet"},
          automation_condition=dg.AutomationCondition.eager(),
          code_version=f"adapted-skills-6+{HighLevelPlan.template_version()}")
def adapted_skills(context: dg.AssetExecutionContext, knowledge_bank, reasoner: ReasonerResource,
                   perception: PerceptionResource, evaluation: EvaluationSettings) -> dg.Output:
    """The retrieved plan with its grasp and manipulation constraints, mapped onto the scenario's objects."""
    task_id, env = parse_scenario(context.partition_key)
    probe_seed = evaluation_seeds(task_id, env, 1, evaluation.seed)[0]
    frame, objects, instruction = observe_scenario(task_id, env, probe_seed, perception.segmenter,
                                                   evaluation.object_pool)
    # the observed objects, not only their names: roles are matched by size too (pixel names follow colours)
    skill = adapt_skill(bank_from_bundle(knowledge_bank), instruction, dict(sorted(objects.items())), reasoner.get())
    _, png = cv2.imencode(".png", cv2.cvtColor(frame.color, cv2.COLOR_RGB2BGR))
    doc = {**skill.as_dict(), "task": task_id, "env": env, "scene_objects": sorted(objects),
           "probe_seed": probe_seed}
    return dg.Output(ArtifactBundle(files={"scene.png": png.tobytes()}, doc=doc),
                     metadata={"instruction": skill.instruction, "retrieved_task": skill.retrieved_task,
                               "similarity": skill.similarity, "steps": len(skill.steps),
                               "object_mapping": dg.MetadataValue.json(skill.object_mapping)})


@dg.asset_check(asset=adapted_skills)
def plan_has_steps(adapted_skills) -> dg.AssetCheckResult:
    steps = adapted_skills.doc["steps"]
    return dg.AssetCheckResult(passed=len(steps) > 0, metadata={"steps": len(steps),
                                                                 "retrieved": adapted_skills.doc["retrieved_task"]})
