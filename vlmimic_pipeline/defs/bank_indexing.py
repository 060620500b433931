"""Stage `bank_indexing`: the knowledge bank over every grounded video."""

import dagster as dg
import pandas as pd

from vlmimic_pipeline.defs.common import ConstraintLearningConfig
from vlmimic_pipeline.defs.resources import ReasonerResource
from vlmimic_pipeline.io.artifacts import ArtifactBundle
from vlmimic_pipeline.io.records import bank_from_bundle, bank_index_table, object_descriptors
from vlmimic_pipeline.skills.bank import KnowledgeBank, VideoKnowledge, build_knowledge_bank
from vlmimic_pipeline.skills.constraints import GraspConstraint, ManipulationConstraintRecord

ALL_VIDEOS = dg.AllPartitionMapping()


def video_knowledge(key: str, task, steps, grasps, manipulations, frames, segments) -> VideoKnowledge:
    """What one video's artifacts contribute to the bank."""
    grasp_items = [(c.object, c.description, d) for c in map(GraspConstraint.from_dict, grasps.doc["constraints"])
                   for d in c.demos]
    manipulation_items = [(r.slave, r.master, r.description, d)
                          for r in map(ManipulationConstraintRecord.from_dict, manipulations.doc["constraints"])
                          for d in r.demos]
    step_rows = steps.tables["subtasks"][["description", "phase", "master", "slave"]].to_dict("records")
    return VideoKnowledge(key, task.doc["instruction"], step_rows, grasp_items, manipulation_items,
                          object_descriptors(frames, segments))


def bank_entries(bank: KnowledgeBank) -> pd.DataFrame:
    rows = [{"level": "high", "key": e["task"], "kind": "task",
             "semantic": " -> ".join(s["description"] for s in e["steps"]), "demos": len(e["videos"])}
            for e in bank.high_level]
    rows += [{"level": "low", "key": k, "kind": "grasp", "semantic": c.semantic, "demos": len(c.demos)}
             for k, c in bank.grasp.items()]
    rows += [{"level": "low", "key": k, "kind": m.family, "semantic": m.semantic, "demos": len(m.demos)}
             for k, m in bank.manipulation.items()]
    return pd.DataFrame(rows, columns=["level", "key", "kind", "semantic", "demos"])


@dg.asset(group_name="bank_indexing", kinds={"json", "parquet"}, code_version="knowledge-bank-9",
          ins={name: dg.AssetIn(partition_mapping=ALL_VIDEOS)
               for name in ("keyframes", "task_recognition", "video_segments", "subtasks", "grasp_constraints",
                            "manipulation_constraints")})
def knowledge_bank(keyframes, task_recognition, video_segments, subtasks, grasp_constraints, manipulation_constraints,
                   reasoner: ReasonerResource, config: ConstraintLearningConfig) -> dg.Output:
    """High-level task knowledge and low-level constraints learned over all demos, with text embeddings."""
    inputs = (task_recognition, subtasks, grasp_constraints, manipulation_constraints, keyframes, video_segments)
    keys = sorted(set.intersection(*(set(i) for i in inputs)))
    knowledge = [video_knowledge(k, *(i[k] for i in inputs)) for k in keys]
    bank = build_knowledge_bank(knowledge, reasoner.get(), config.learning())
    entries = bank_entries(bank)
    bundle = ArtifactBundle(tables={"entries": entries, "index": bank_index_table(bank)}, files=dict(bank.pictures),
                            doc={**bank.to_doc(), "videos": keys,
                                 # what each video contributed, so variants can relearn from a subset
                                 "knowledge": [k.as_dict() for k in knowledge]})
    return dg.Output(bundle, metadata={"videos": len(keys), "upstream_partitions": len(keys), "encoder": bank.index.encoder,
                                       "tasks": len(bank.high_level),
                                       "low_level_entries": len(bank.grasp) + len(bank.manipulation),
                                       "entries": dg.MetadataValue.json(
                                           entries.drop(columns="semantic").to_dict("records"))})


@dg.asset_check(asset=knowledge_bank)
def bank_covers_every_plan_step(knowledge_bank) -> dg.AssetCheckResult:
    bank = bank_from_bundle(knowledge_bank)
    missing = [s["knowledge_key"] for e in bank.high_level for s in e["steps"]
               if s["knowledge_key"] not in bank.grasp and s["knowledge_key"] not in bank.manipulation]
    return dg.AssetCheckResult(passed=bool(bank.high_level) and not missing,
                               metadata={"tasks": len(bank.high_level), "missing": ", ".join(missing)})
