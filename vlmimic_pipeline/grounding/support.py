"""The support surface as a master object, for a subtask with no second object in view (pick up a cup).

The paper lets such a subtask's master be the support or the world frame. A world frame would tie
the learned motion to where the demonstration happened; the support *under the slave* keeps it
object-centric: a patch of the horizontal surface the slave stands on, centred below the slave's
footprint, so "lift 10 cm" is learned and replayed relative to wherever the slave is. The patch is
derived from the slave's own observed points (its lowest points rest on the support; +z is up, as
for every object frame), in grounding and at evaluation alike, so both see the same frame.
"""

from __future__ import annotations

import numpy as np

from vlmimic_pipeline.perception.objects import ObjectProperties, estimate_properties

SUPPORT_LABEL = "table"
SUPPORT_HALF_SIZE_M = 0.15        # the patch reaches this far around the slave's footprint centre
SUPPORT_GRID = 16                 # points per side of the patch's cloud


def support_cloud(slave: ObjectProperties) -> np.ndarray:
    """Points of the support patch under ``slave``: a flat square at the slave's bottom."""
    centre = slave.T_world_object[:3, 3]
    bottom = centre[2] - slave.extents[2] / 2
    ticks = np.linspace(-SUPPORT_HALF_SIZE_M, SUPPORT_HALF_SIZE_M, SUPPORT_GRID)
    xs, ys = np.meshgrid(centre[0] + ticks, centre[1] + ticks)
    return np.column_stack([xs.ravel(), ys.ravel(), np.full(xs.size, bottom)])


def support_properties(slave: ObjectProperties) -> ObjectProperties:
    """The support patch under ``slave`` as an object (label `SUPPORT_LABEL`)."""
    return estimate_properties(SUPPORT_LABEL, support_cloud(slave))


def with_support(objects: dict[str, ObjectProperties], slave: str) -> dict[str, ObjectProperties]:
    """``objects`` plus the support under ``slave`` (when the slave is seen and no object is so named)."""
    if slave not in objects or SUPPORT_LABEL in objects:
        return objects
    return {**objects, SUPPORT_LABEL: support_properties(objects[slave])}
