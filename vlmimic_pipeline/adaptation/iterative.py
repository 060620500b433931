"""Iterative comparison: adapt one planned step's grasp and manipulation constraints to the objects
perception sees in a new scene, by comparing against the demonstration until nothing changes.

Grasp: the demonstrated contacts are laid on an m x n grid in two views (top, side); the reasoner
selects the cells consistent in both views and returns the region re-expressed on the new object
(`GraspAdaptation`). K grasps sampled from each adapted region are checked against the selected
cells (the fraction inside is the round's agreement) and shown to the next round.
Manipulation: the step's trajectory code is run (sandboxed) for the new objects and compared with the
demonstration; the reasoner returns updated parameters (`ManipulationAdaptation`), from which the
family's code is regenerated. What the comparison looks at is the ``comparison`` setting (Table 4 (d)):
"keypoint" the 3-D keypoints as numbers, no picture; "visual" the two rendered views (top, side) and,
as numbers, only the positions they show: each keypoint at its drawn pixel (projected as the renderer
does, not detected in the PNG; the geometric reasoner never looks at images), keypoints drawn on one
spot merged, no orientation; "both" asks both ways and converges only when both agree.
The loop stops when both answers say converged, or after ``iterations`` rounds.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from vlmimic_pipeline.adaptation.planning import SkillStep
from vlmimic_pipeline.execution.skill_executor import slave_trajectory
from vlmimic_pipeline.geometry import invert, matrix_to_pose
from vlmimic_pipeline.perception.objects import ObjectProperties
from vlmimic_pipeline.reasoning.queries import GraspAdaptation, ManipulationAdaptation
from vlmimic_pipeline.reasoning.render import (
    GRID_PANEL,
    GRID_VIEWS,
    _coincident_runs,
    cell_of,
    grid_cell_hits,
    render_grasp_grid,
    render_grasps,
    render_trajectory_comparison,
)
from vlmimic_pipeline.skills import families
from vlmimic_pipeline.skills.constraints import (
    GraspConstraint,
    ManipulationConstraintRecord,
    ManipulationDemo,
)
from vlmimic_pipeline.skills.grasp import GraspRegion
from vlmimic_pipeline.skills.sandbox import SandboxError

DEFAULT_GRID = (3, 3)
# families the comparison can move (the geometric reasoner's measures); others run as learned
ADAPTABLE_FAMILIES = ("lift_carry_place", "prismatic", "keypoint_replay")
COMPARISONS = ("both", "keypoint", "visual")
IDENTITY_QUAT = [0.0, 0.0, 0.0, 1.0]


@dataclass
class StepAdaptation:
    """What the comparison did for one step: rounds used, the discrepancy per round, convergence."""

    description: str
    iterations: int = 0
    grasp_converged: bool = False
    manipulation_converged: bool | None = None      # None: the family is not adapted
    discrepancies_m: list[float] = field(default_factory=list)
    grasp_agreement: list[float] = field(default_factory=list)   # of the K samples, inside the selected cells
    selected_cells: dict[str, list[str]] = field(default_factory=dict)
    note: str = ""

    @property
    def converged(self) -> bool:
        return self.grasp_converged and self.manipulation_converged is not False

    @property
    def discrepancy_m(self) -> float | None:
        """The last measured discrepancy between the adapted and the demonstrated trajectory."""
        return self.discrepancies_m[-1] if self.discrepancies_m else None

    def as_dict(self) -> dict:
        return {**dataclasses.asdict(self), "converged": self.converged, "discrepancy_m": self.discrepancy_m}

    def summary(self) -> str:
        found = "n/a" if self.discrepancy_m is None else f"{self.discrepancy_m * 100:.1f} cm"
        return (f"{self.iterations} iteration(s), discrepancy {found}"
                f"{', converged' if self.converged else ''}")


def demonstrated_extents(grasp: GraspConstraint) -> np.ndarray:
    """Mean extents of the demonstrations the region was fitted on (its main group)."""
    members = grasp.groups[0] if grasp.groups and grasp.groups[0] else range(len(grasp.demos))
    return np.mean([grasp.demos[i].extents for i in members], axis=0)


def _group_grasps(grasp: GraspConstraint) -> tuple[list[np.ndarray], list]:
    members = grasp.groups[0] if grasp.groups and grasp.groups[0] else range(len(grasp.demos))
    return ([np.asarray(grasp.demos[i].T_object_tcp, float) for i in members],
            [grasp.demos[i].extents for i in members])


def sample_agreement(T_object_tcps: list[np.ndarray], extents, selected: dict[str, list[str]], grid) -> float:
    """Fraction of sampled grasps whose contact lies in the selected cells of every view that has a
    selection (two-view consistency of the adapted region); 1.0 without samples."""
    if not T_object_tcps:
        return 1.0
    half = np.asarray(extents, float) / 2
    inside = sum(all(cell_of(T[:3, 3] / half, view, grid) in cells for view, cells in selected.items() if cells)
                 for T in T_object_tcps)
    return inside / len(T_object_tcps)


def adapt_grasp_once(grasp: GraspConstraint, region: GraspRegion, region_extents, slave: ObjectProperties,
                     reasoner, grid, previous_samples: dict | None = None):
    """One GraspAdaptation round: (answer, adapted GraspRegion)."""
    transforms, extents = _group_grasps(grasp)
    numbers = GraspAdaptation.numbers_for(region.as_dict(), region_extents, slave.extents, transforms, extents, grid)
    if previous_samples:
        numbers["sample_hits"] = previous_samples          # where the last round's K samples landed
    scaled = [_normalised_on(T, e, slave.extents) for T, e in zip(transforms, extents)]
    images = [render_grasps(np.mean(extents, axis=0), scaled, grasp.object),
              render_grasp_grid(slave.extents, scaled, grid, label=slave.label)]
    answer = reasoner.answer(GraspAdaptation(numbers=numbers, images=images, object=grasp.object))
    return answer, GraspRegion.from_dict(answer.region.model_dump())


def _normalised_on(T: np.ndarray, extents, target_extents) -> np.ndarray:
    out = np.array(T, float)
    out[:3, 3] = out[:3, 3] / np.asarray(extents, float) * np.asarray(target_extents, float)
    return out


def reference_demo(record: ManipulationConstraintRecord, slave: ObjectProperties,
                   master: ObjectProperties) -> ManipulationDemo:
    """The demonstration whose start (normalised by the master's extents) is nearest the new scene's."""
    start = (invert(master.T_world_object) @ slave.T_world_object)[:3, 3] / (np.asarray(master.extents) / 2)

    def distance(demo: ManipulationDemo) -> float:
        first = np.asarray(demo.keypoints[0][:3], float) / (np.asarray(demo.master_extents, float) / 2)
        return float(np.linalg.norm(first - start))

    return min(record.demos, key=distance)


def adapted_keypoints(code: str, slave: ObjectProperties, master: ObjectProperties) -> list[list[float]]:
    """The step's trajectory code run for the observed objects: slave 7-vector poses in the master frame."""
    return [matrix_to_pose(T).tolist() for T in slave_trajectory(code, slave, master)]


def keypoints_as_drawn(master_extents, demonstrated, adapted) -> tuple[list[list[float]], list[list[float]]]:
    """The demonstrated and adapted trajectories as a reader measures them on the two views that
    `render_trajectory_comparison` draws: each point at its whole pixel, read back to metres.

    The top view shows (x, y), the side view (x, z); each loses the depth along its view ray, the
    other view supplies it (x, seen in both, is averaged). Keypoints drawn on (nearly) one spot carry
    one label in the picture, so they read as that spot. Orientation is not drawn: identity.
    """
    paths = [np.asarray(demonstrated, float)[:, :3], np.asarray(adapted, float)[:, :3]]
    half = np.asarray(master_extents, float) / 2
    read = [np.zeros_like(p) for p in paths]
    seen_x = [np.zeros(len(p)) for p in paths]
    for h, v in GRID_VIEWS.values():
        # the renderer's scale and centre for this view (render_trajectory_comparison)
        span = max(0.05, float(np.abs(np.concatenate([half[[h, v]], *(p[:, [h, v]].ravel() for p in paths)])).max()))
        scale, centre = (GRID_PANEL / 2 - 30) / span, np.array([GRID_PANEL / 2, GRID_PANEL / 2 - 8])
        for path, out, x in zip(paths, read, seen_x):
            pixels = [(round(centre[0] + p[h] * scale), round(centre[1] - p[v] * scale)) for p in path]
            for first, last in _coincident_runs(pixels):
                u, w = pixels[first]
                x[first:last + 1] += (u - centre[0]) / scale
                out[first:last + 1, v] = (centre[1] - w) / scale
    for out, x in zip(read, seen_x):
        out[:, 0] = x / len(GRID_VIEWS)
    return tuple([[*map(float, p), *IDENTITY_QUAT] for p in np.round(out, 5)] for out in read)


def _ask_manipulation(record: ManipulationConstraintRecord, demo: ManipulationDemo, adapted, slave: ObjectProperties,
                      master: ObjectProperties, reasoner, evidence: str):
    """One ManipulationAdaptation query on the ``evidence`` ("keypoint": numbers only; "visual": the
    two views and what can be measured on them)."""
    demonstrated, shown = demo.keypoints, adapted
    images = []
    if evidence == "visual":
        images = [render_trajectory_comparison(master.extents, demo.keypoints, adapted,
                                               f"{record.slave} in {record.master}")]
        demonstrated, shown = keypoints_as_drawn(master.extents, demo.keypoints, adapted)
    numbers = {"family": record.family, "parameters": record.parameters, "demonstrated": demonstrated,
               "adapted": shown, "evidence": evidence, "master_extents": [float(x) for x in master.extents],
               "slave_extents": [float(x) for x in slave.extents],
               "demo_master_extents": list(demo.master_extents), "demo_slave_extents": list(demo.slave_extents)}
    return reasoner.answer(ManipulationAdaptation(numbers=numbers, images=images, master=record.master,
                                                  slave=record.slave))


def adapt_manipulation_once(record: ManipulationConstraintRecord, demo: ManipulationDemo, slave: ObjectProperties,
                            master: ObjectProperties, reasoner, comparison: str = "both"):
    """One ManipulationAdaptation round: (answer, record with the updated parameters and regenerated code).

    With "both", the keypoint and the visual comparison are each asked; the round has converged only
    when both say so, its discrepancy is the larger, and the parameters come from the keypoint answer
    (the more precise) unless only the visual one still sees a difference.
    """
    if comparison not in COMPARISONS:
        raise ValueError(f"unknown comparison {comparison!r}; known: {', '.join(COMPARISONS)}")
    adapted = adapted_keypoints(record.code, slave, master)
    kinds = ("keypoint", "visual") if comparison == "both" else (comparison,)
    answers = [_ask_manipulation(record, demo, adapted, slave, master, reasoner, kind) for kind in kinds]
    answer = next((a for a in answers if not a.converged), answers[0])
    if len(answers) > 1:
        answer = answer.model_copy(update={"discrepancy_m": max(a.discrepancy_m for a in answers)})
    if answer.converged:
        return answer, record
    updated = dataclasses.replace(record, parameters=answer.parameters,
                                  code=families.trajectory_code(record.family, answer.parameters),
                                  # a representation without Φ_s stays without it
                                  semantic=answer.semantic if record.semantic else "")
    return answer, updated


def adapt_step(step: SkillStep, slave: ObjectProperties, master: ObjectProperties, reasoner, *,
               iterations: int = 4, grid: tuple[int, int] = DEFAULT_GRID, samples: int = 12,
               rng: np.random.Generator | None = None, comparison: str = "both",
               others: dict[str, ObjectProperties] | None = None) -> tuple[SkillStep, StepAdaptation]:
    """Adapt ``step`` to the observed ``slave`` and ``master`` by at most ``iterations`` comparison rounds,
    the manipulation compared by ``comparison`` ("both", "keypoint" or "visual"); then, with the other
    objects seen (``others``), keep its put-down spot clear of them (`clear_place_spot`).

    With 0 iterations the step is returned unchanged.
    """
    rng = rng if rng is not None else np.random.default_rng(0)
    trace = StepAdaptation(step.description)
    if iterations <= 0:
        trace.note = "no adaptation (0 iterations)"
        return step, trace
    grasp, manipulation = step.grasp, step.manipulation
    region, region_extents = grasp.region, demonstrated_extents(grasp)
    adaptable = manipulation.family in ADAPTABLE_FAMILIES and bool(manipulation.demos)
    trace.manipulation_converged = False if adaptable else None
    if not adaptable:
        trace.note = f"trajectory family {manipulation.family!r} runs as learned"
    demo = reference_demo(manipulation, slave, master) if adaptable else None
    sample_hits: dict | None = None
    for _ in range(iterations):
        trace.iterations += 1
        if not trace.grasp_converged:
            answer, region = adapt_grasp_once(grasp, region, region_extents, slave, reasoner, grid, sample_hits)
            region_extents = slave.extents        # the adapted region is expressed on the new object
            grasp = dataclasses.replace(grasp, region=region, semantic=answer.semantic)
            trace.grasp_converged = answer.converged
            trace.selected_cells = answer.selected_cells
            samples_drawn = region.sample(slave.extents, rng, samples) if samples > 0 else []
            sample_hits = grid_cell_hits(samples_drawn, slave.extents, grid) if samples_drawn else None
            trace.grasp_agreement.append(round(sample_agreement(samples_drawn, slave.extents,
                                                                answer.selected_cells, grid), 4))
        if trace.manipulation_converged is False:
            try:
                answer, manipulation = adapt_manipulation_once(manipulation, demo, slave, master, reasoner,
                                                               comparison)
            except SandboxError as error:
                # code that cannot run cannot be compared; execution reports it and failure reasoning acts
                trace.manipulation_converged, trace.note = None, f"trajectory code not compared: {error.reason}"
            else:
                trace.discrepancies_m.append(float(answer.discrepancy_m))
                trace.manipulation_converged = answer.converged
        if trace.converged:
            break
    adapted = dataclasses.replace(step, grasp=grasp, manipulation=manipulation)
    if others and trace.manipulation_converged is not None:
        adapted, moved = clear_place_spot(adapted, slave, master, others)
        trace.note = "; ".join(filter(None, (trace.note, moved)))
    return adapted, trace


PLACE_MARGIN_M = 0.01        # a put-down spot keeps this clear of every other object seen ...
PLACE_SHIFT_MAX_M = 0.15     # ... and is looked for this near the planned one (else the plan stays)
PLACE_SHIFT_STEP_M = 0.01
PLACE_SHIFT_DIRECTIONS = 24


def _footprint_gap(centre_xy: np.ndarray, radius: float, other: ObjectProperties) -> float:
    """How far a disc on the table is from an object's box in x-y (< 0: they overlap)."""
    T = np.asarray(other.T_world_object, float)
    local = T[:2, :2].T @ (np.asarray(centre_xy, float) - T[:2, 3])
    half = np.asarray(other.extents, float)[:2] / 2
    outside = np.maximum(np.abs(local) - half, 0.0)
    if np.any(outside > 0):
        return float(np.linalg.norm(outside)) - radius
    return -float(np.min(half - np.abs(local))) - radius      # inside: how deep, as a negative gap


def _heights_meet(bottom: float, top: float, other: ObjectProperties) -> bool:
    centre, half = float(np.asarray(other.T_world_object)[2, 3]), float(np.asarray(other.extents)[2]) / 2
    return bottom < centre + half and top > centre - half


def clear_place_spot(step: SkillStep, slave: ObjectProperties, master: ObjectProperties,
                     others: dict[str, ObjectProperties]) -> tuple[SkillStep, str]:
    """The step with its put-down spot moved to the nearest spot clear of ``others`` (the objects seen
    beside the step's own), and a note of the move; the step as it was where the planned spot is clear,
    or where nothing within PLACE_SHIFT_MAX_M is (then the motion runs as planned).

    A lid put down "beside the pan" where the demos put it lands on whatever the new scene has there (a
    bar left 1.7 cm of it up on the bar's edge). The spot keeps the plan's relation to the master: inside
    the master's footprint (a block on a plate, in a drawer) it stays inside, beside it it stays clear
    of it. Only the lift-carry-place family has a spot to move (its goal); other motions run as planned.
    """
    record = step.manipulation
    if record.family != "lift_carry_place" or "goal_xy_normalised" not in record.parameters:
        return step, ""
    T_master = np.asarray(master.T_world_object, float)
    try:
        end = T_master @ slave_trajectory(record.code, slave, master)[-1]
    except SandboxError:        # the executor runs the same code and reports why it cannot
        return step, ""
    radius = float(np.max(np.asarray(slave.extents, float)[:2])) / 2 + PLACE_MARGIN_M
    bottom, top = end[2, 3] - slave.extents[2] / 2, end[2, 3] + slave.extents[2] / 2
    near = {name: o for name, o in others.items() if _heights_meet(bottom, top, o)}
    inside_master = _footprint_gap(end[:2, 3], 0.0, master) < 0

    def clear(xy: np.ndarray) -> bool:
        if (_footprint_gap(xy, 0.0, master) < 0) != inside_master:
            return False
        if not inside_master and _footprint_gap(xy, radius, master) < 0:
            return False
        return all(_footprint_gap(xy, radius, o) >= 0 for o in near.values())

    planned = end[:2, 3]
    blocking = sorted(name for name, o in near.items() if _footprint_gap(planned, radius, o) < 0)
    if not blocking:
        return step, ""
    angles = np.linspace(0.0, 2 * np.pi, PLACE_SHIFT_DIRECTIONS, endpoint=False)
    for distance in np.arange(PLACE_SHIFT_STEP_M, PLACE_SHIFT_MAX_M + 1e-9, PLACE_SHIFT_STEP_M):
        shifts = [distance * np.array([np.cos(a), np.sin(a)]) for a in angles]
        free = [d for d in shifts if clear(planned + d)]
        if not free:
            continue
        # of the free spots this far, the one farthest from the objects in the way
        shift = max(free, key=lambda d: min(_footprint_gap(planned + d, radius, o) for o in near.values()))
        local = T_master[:2, :2].T @ shift / (np.asarray(master.extents, float)[:2] / 2)
        parameters = {**record.parameters,
                      "goal_xy_normalised": (np.asarray(record.parameters["goal_xy_normalised"]) + local)
                      .round(4).tolist()}
        moved = dataclasses.replace(record, parameters=parameters,
                                    code=families.trajectory_code(record.family, parameters))
        return (dataclasses.replace(step, manipulation=moved),
                f"put-down spot moved {distance * 100:.0f} cm clear of {', '.join(blocking)}")
    return step, ""
