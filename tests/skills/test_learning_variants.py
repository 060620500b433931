"""The paper's Table 4 (a), (b) learning variants: each exists, is selectable, and changes what is learned."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tests.skills.test_constraints import CARRY_DEMOS
from vlmimic_pipeline.geometry import make_matrix
from vlmimic_pipeline.reasoning.protocol import make_reasoner
from vlmimic_pipeline.skills.constraints import (
    SEMANTIC_DEFAULTS, GraspDemo, LearningConfig, learn_grasp_constraint, learn_manipulation_constraint)

EXTENTS = [0.05, 0.05, 0.05]


@pytest.fixture(scope="module")
def reasoner():
    return make_reasoner("geometric")


def top_grasp(x: float, tilt_deg: float = 0.0) -> list:
    """A top-down grasp (TCP +z pointing down) at height 1 cm, shifted ``x`` along the object's x."""
    rotation = Rotation.from_euler("y", tilt_deg, degrees=True).as_matrix() @ np.diag([1.0, -1.0, -1.0])
    return make_matrix(rotation, [x, 0.0, 0.01]).tolist()


# four consistent grasps near the centre and one from the side: an outlier a grouping should drop
GRASPS = [GraspDemo(top_grasp(x), EXTENTS, 0.045, f"v{i}") for i, x in enumerate((-0.003, 0.0, 0.002, 0.004))]
OUTLIER = GraspDemo(make_matrix(np.array([[0, 0, -1], [0, 1, 0], [1, 0, 0]], float), [0.03, 0.0, 0.0]).tolist(),
                    EXTENTS, 0.045, "v_side")


@pytest.mark.parametrize("grouping, outlier_inside", [("reasoner", False), ("dbscan", False), ("value", True)])
def test_grasp_grouping_variants(reasoner, grouping, outlier_inside):
    constraint, _ = learn_grasp_constraint("block", "grasp the block", GRASPS + [OUTLIER], reasoner, grouping)
    assert constraint.region.contains(np.asarray(OUTLIER.T_object_tcp), EXTENTS) is outlier_inside
    assert all(constraint.region.contains(np.asarray(d.T_object_tcp), EXTENTS) for d in GRASPS) or outlier_inside
    assert constraint.region.support == (5 if outlier_inside else 4)


def test_unknown_grouping_is_refused(reasoner):
    with pytest.raises(ValueError, match="dbscan"):
        learn_grasp_constraint("block", "grasp the block", GRASPS, reasoner, "vibes")


def test_geometric_only_keeps_the_code_and_drops_the_semantic_constraint(reasoner):
    full, _ = learn_manipulation_constraint("block", "plate", "put the block on the plate", CARRY_DEMOS, reasoner)
    geometric, _ = learn_manipulation_constraint("block", "plate", "put the block on the plate", CARRY_DEMOS,
                                                 reasoner, "geometric_only")
    assert full.semantic and geometric.semantic == ""
    assert geometric.code == full.code


def test_semantic_only_ignores_the_demonstrated_geometry(reasoner):
    full, _ = learn_manipulation_constraint("block", "plate", "put the block on the plate", CARRY_DEMOS, reasoner)
    semantic, _ = learn_manipulation_constraint("block", "plate", "put the block on the plate", CARRY_DEMOS,
                                                reasoner, "semantic_only")
    assert semantic.semantic == full.semantic and semantic.family == full.family
    assert semantic.parameters == SEMANTIC_DEFAULTS["lift_carry_place"]
    # the demos placed the block off centre; default parameters put it in the middle instead
    assert semantic.reproduction_error_m > full.reproduction_error_m + 0.01


def test_learning_config_refuses_unknown_variants():
    with pytest.raises(ValueError):
        LearningConfig(representation="telepathic")
