"""Stage `task_recognition`: detections on the keyframes, then the reasoner's instruction."""

import dagster as dg

from vlmimic_pipeline.defs.common import PerceptionResource
from vlmimic_pipeline.defs.partitions import videos
from vlmimic_pipeline.defs.resources import ReasonerResource
from vlmimic_pipeline.grounding.task import recognize_task
from vlmimic_pipeline.io.artifacts import ArtifactBundle
from vlmimic_pipeline.io.records import open_video
from vlmimic_pipeline.reasoning.protocol import describe_reasoner
from vlmimic_pipeline.reasoning.queries import TaskRecognition


@dg.asset(partitions_def=videos, group_name="task_recognition", kinds={"parquet"},
          code_version=f"task-recognition-5+{TaskRecognition.template_version()}")
def task_recognition(raw_video, keyframes, perception: PerceptionResource, reasoner: ReasonerResource) -> dg.Output:
    """Instruction T_t and task objects T_o with their first-frame relations."""
    backend = reasoner.get()
    result = recognize_task(open_video(raw_video), keyframes.tables["keyframes"], perception.config(), backend)
    doc = {**result.answer.model_dump(), "perception": result.perception, "reasoner": describe_reasoner(backend),
           "reasoner_is_vlm": backend.is_vlm, "numbers": result.numbers}
    return dg.Output(ArtifactBundle(tables={"detections": result.detections}, doc=doc),
                     metadata={"instruction": result.answer.instruction, "perception": result.perception,
                               "objects": ", ".join(o.name for o in result.answer.objects),
                               "reasoner": describe_reasoner(backend)})


@dg.asset_check(asset=task_recognition)
def task_has_objects(task_recognition) -> dg.AssetCheckResult:
    objects = task_recognition.doc["objects"]
    return dg.AssetCheckResult(passed=len(objects) >= 1 and task_recognition.doc["instruction"] != "no object was moved",
                               metadata={"objects": len(objects), "instruction": task_recognition.doc["instruction"]})
