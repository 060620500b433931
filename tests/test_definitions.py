"""The whole graph: every asset of DESIGN §3 loads, in its stage group, with a code version."""

import dagster as dg
import pytest

from vlmimic_pipeline.definitions import defs

EXPECTED_GROUPS = {
    "raw_video": "keyframes", "keyframes": "keyframes", "task_recognition": "task_recognition",
    "video_segments": "segmentation", "subtasks": "segmentation", "interactions": "interaction_extraction",
    "grasp_constraints": "constraint_learning", "manipulation_constraints": "constraint_learning",
    "knowledge_bank": "bank_indexing", "adapted_skills": "adaptation", "sim_evaluation": "sim_evaluation",
    "evaluation_report": "sim_evaluation",
}


def test_definitions_hold_every_design_asset():
    keys = {k.to_user_string() for k in defs.resolve_all_asset_keys()}
    assert keys == set(EXPECTED_GROUPS)


@pytest.mark.parametrize("name", sorted(EXPECTED_GROUPS))
def test_asset_is_in_its_stage_group_with_a_code_version(name):
    graph = defs.resolve_asset_graph()
    node = graph.get(dg.AssetKey(name))
    assert node.group_name == EXPECTED_GROUPS[name]
    assert node.code_version


def test_every_stage_has_an_asset_check():
    checked = {key.asset_key.to_user_string() for key in defs.resolve_asset_graph().asset_check_keys}
    groups_checked = {EXPECTED_GROUPS[name] for name in checked}
    assert groups_checked == set(EXPECTED_GROUPS.values())


def test_jobs_and_resources_resolve():
    assert {"video_grounding_job", "bank_indexing_job", "adaptation_job", "sim_evaluation_job", "report_job"} <= {
        job.name for job in defs.resolve_all_job_defs()}
    assert {"io_manager", "library", "reasoner", "perception", "tracker", "evaluation"} <= set(defs.resources)
