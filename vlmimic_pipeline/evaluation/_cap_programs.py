"""Code-as-policies programs: hand-written primitives and one program per task id.

Nothing here comes from the demonstration videos: grasp regions and trajectory parameters are
written by hand from what a programmer knows about the objects (a block is grasped from above
across its narrow side; a drawer's handle bar sticks out of the middle of its front, which faces the
robot, +x of the perceived frame). The programs read only the perceived scene (`EpisodeRig.observe`:
object extents and poses from the camera), never simulator state.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from vlmimic_pipeline.skills.families import trajectory_code
from vlmimic_pipeline.skills.grasp import GraspRegion

GRASP_DEPTH_M = 0.02        # how far below an object's top the fingertips close
LIFT_M = 0.10
PLACE_CLEARANCE_M = 0.005
HANDLE_X = (0.70, 0.80)     # normalised depth of the handle bar in the drawer's perceived box (its front is +x)
HANDLE_Z = (-0.12, 0.0)
PULL_RATIO = 0.5            # of the cabinet's depth


class Primitives:
    """pick_place / pull_handle built on the method's executor; each returns a failure reason or ""."""

    def __init__(self, rig):
        self.rig = rig
        self.planning_s = 0.0

    def _run(self, description, region, code, slave, master, seen) -> str:
        report = self.rig.run_pair(description, region, code, slave, master, seen)
        self.planning_s += report.planning_time_s
        return "" if report.ok else f"{description}: {report.reason}"

    def top_grasp_region(self, extents) -> GraspRegion:
        """Straight down (within 5 deg) onto the top, fingers closing across the narrower horizontal side."""
        extents = np.asarray(extents, float)
        half = extents / 2
        depth = min(GRASP_DEPTH_M, half[2])
        z = 1.0 - depth / half[2]
        closing = [0.0, 1.0, 0.0] if extents[1] <= extents[0] else [1.0, 0.0, 0.0]
        return GraspRegion(position_low=[-0.15, -0.15, z - 0.05], position_high=[0.15, 0.15, z + 0.05],
                           approach=[0.0, 0.0, -1.0], cone_deg=5.0, closing_axis=closing,
                           width_low=0.0, width_high=0.08, support=0)

    def pick_place(self, obj: str, target: str) -> str:
        """Grasp ``obj`` from above, lift it, carry it over ``target``'s centre and set it down on its top."""
        seen = self.rig.observe()
        if obj not in seen or target not in seen:
            return f"place the {obj} on the {target}: {[n for n in (obj, target) if n not in seen]} not visible"
        code = trajectory_code("lift_carry_place", {"goal_xy_normalised": [0.0, 0.0],
                                                    "place_clearance_m": PLACE_CLEARANCE_M, "lift_m": LIFT_M})
        return self._run(f"place the {obj} on the {target}", self.top_grasp_region(seen[obj].extents), code,
                         obj, target, seen)

    def pull_handle(self, part: str, body: str) -> str:
        """Grasp the handle on ``part``'s front horizontally, fingers vertical, and pull straight out of ``body``."""
        seen = self.rig.observe()
        if part not in seen or body not in seen:
            return f"pull the {part}: {[n for n in (part, body) if n not in seen]} not visible"
        region = GraspRegion(position_low=[HANDLE_X[0], -0.1, HANDLE_Z[0]], position_high=[HANDLE_X[1], 0.1, HANDLE_Z[1]],
                             approach=[-1.0, 0.0, 0.0], cone_deg=4.0, closing_axis=[0.0, 0.0, 1.0],
                             width_low=0.0, width_high=0.08, support=0)
        code = trajectory_code("prismatic", {"direction": [1.0, 0.0, 0.0], "distance_ratio": PULL_RATIO})
        return self._run(f"pull the {part} out of the {body}", region, code, part, body, seen)


PROGRAMS: dict[str, Callable[[Primitives], str]] = {
    "put_block_on_plate": lambda do: do.pick_place("block", "plate"),
    "stack_blocks": lambda do: do.pick_place("block", "target_block"),
    "open_drawer": lambda do: do.pull_handle("drawer", "cabinet"),
    "put_toy_in_drawer": lambda do: do.pick_place("toy", "drawer"),     # released over the open drawer
    # knife_on_board is left out on purpose: a top grasp on the thin blade puts the fingertips below the
    # table plane (no feasible candidate in 3 of 3 tries); the tasks without a program get failure rows
}
