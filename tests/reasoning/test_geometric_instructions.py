"""The geometric reasoner's task instruction (not a VLM): stacking, pouring and a lid opened or taken off,
told apart by the objects' boxes (grounding/task.py's numbers, written by hand here)."""

from __future__ import annotations

import numpy as np
import pytest

from vlmimic_pipeline.reasoning import queries as q
from vlmimic_pipeline.reasoning.protocol import make_reasoner


def boxed(label: str, first, last=None, peak=None) -> dict:
    """TaskRecognition numbers of one object from (min, max) boxes on the first, last and peak keyframe."""
    last = first if last is None else last
    peak = last if peak is None else peak
    centre = {name: ((np.asarray(box[0]) + np.asarray(box[1])) / 2).tolist()
              for name, box in (("first", first), ("last", last), ("peak", peak))}
    offset = np.subtract(centre["peak"], centre["first"])
    return {"label": label, "first_min": list(first[0]), "first_max": list(first[1]), "first_centre": centre["first"],
            "last_min": list(last[0]), "last_max": list(last[1]), "last_centre": centre["last"],
            "moved_m": float(np.linalg.norm(np.subtract(centre["last"], centre["first"]))),
            "peak_moved_m": float(np.linalg.norm(offset)), "peak_dz_m": float(offset[2]),
            "peak_centre": centre["peak"], "peak_min": list(peak[0]), "peak_max": list(peak[1])}


def instruction(objects: list[dict]) -> str:
    return make_reasoner("geometric").answer(q.TaskRecognition(numbers={"objects": objects})).instruction


BLOCK_START = ([0.40, 0.10, 0.0], [0.45, 0.15, 0.05])
ON_TARGET_BLOCK = ([0.55, -0.02, 0.06], [0.60, 0.03, 0.11])       # on a 6 cm block at (0.575, 0.005)
ON_PLATE = ([0.55, -0.02, 0.012], [0.60, 0.03, 0.062])            # on a 1 cm thin plate there
TARGET_BLOCK = ([0.545, -0.025, 0.0], [0.605, 0.035, 0.06])
PLATE = ([0.50, -0.08, 0.0], [0.66, 0.08, 0.011])


@pytest.mark.parametrize("support, last, expected", [
    (("target_block", TARGET_BLOCK), ON_TARGET_BLOCK, "stack the block on the target_block"),
    (("plate", PLATE), ON_PLATE, "put the block on the plate"),          # a plate is no block: put, not stack
])
def test_putting_a_block_on_a_block_is_stacking(support, last, expected):
    assert instruction([boxed("block", BLOCK_START, last), boxed(support[0], support[1])]) == expected


CUP = ([0.40, -0.03, 0.0], [0.46, 0.03, 0.085])
TARGET_CUP = ([0.54, -0.04, 0.0], [0.62, 0.04, 0.115])


@pytest.mark.parametrize("peak, expected", [
    # held over the target cup's rim (tilted: a wider box), then put back where it stood
    (([0.50, -0.04, 0.13], [0.60, 0.04, 0.22]), "pour from the cup into the target_cup"),
    # taken beside the target cup, not over it, and back
    (([0.40, 0.12, 0.0], [0.46, 0.18, 0.085]), "bring the cup to the target_cup and back"),
])
def test_a_cup_held_over_another_and_put_back_is_a_pour(peak, expected):
    assert instruction([boxed("cup", CUP, CUP, peak), boxed("target_cup", TARGET_CUP)]) == expected


BOX = ([0.45, -0.10, 0.0], [0.65, 0.10, 0.09])
LID = ([0.45, -0.10, 0.10], [0.65, 0.10, 0.11])


@pytest.mark.parametrize("lid_last, expected", [
    # swung up about a hinge at the box's far edge: it still stands at the rim, a little apart in the box
    (([0.655, -0.10, 0.10], [0.67, 0.10, 0.30]), "open the lid of the box"),
    # lifted off and set down on the table, touching the box's side
    (([0.65, -0.10, 0.0], [0.85, 0.10, 0.01]), "take the lid off the box"),
])
def test_a_lid_that_stays_up_at_the_rim_was_opened_one_set_down_was_taken_off(lid_last, expected):
    assert instruction([boxed("lid", LID, lid_last), boxed("box", BOX)]) == expected


CAP = ([0.527, 0.155, 0.030], [0.589, 0.225, 0.045])     # a button's cap on its base
BASE = ([0.477, 0.103, 0.0], [0.614, 0.240, 0.033])


@pytest.mark.parametrize("peak, expected", [
    # pressed 15 mm: the box follows the cap down
    (([0.527, 0.155, 0.015], [0.589, 0.225, 0.030]), "press the cap"),
    # pressed under the fingers: only a corner stays in view, its top 10 mm lower; the box's centre
    # shifts 18 mm, mostly sideways, yet stays within the cap's first footprint (a pixel demo's numbers)
    (([0.527, 0.155, 0.033], [0.575, 0.193, 0.035]), "press the cap"),
    # pushed 2 cm sideways: it leaves its footprint
    (([0.547, 0.155, 0.030], [0.609, 0.225, 0.045]), "nudge the cap"),
])
def test_a_cap_whose_top_came_down_within_its_footprint_was_pressed(peak, expected):
    assert instruction([boxed("cap", CAP, CAP, peak), boxed("base", BASE)]) == expected
