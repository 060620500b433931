"""Failure reasoning: what perception saw of a failed attempt as a `FailureReasoning` query, and the
reasoner's corrective change applied to the step and the execution settings for the next attempt."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from vlmimic_pipeline.adaptation.planning import SkillStep
from vlmimic_pipeline.execution.skill_executor import ExecutionConfig
from vlmimic_pipeline.perception.objects import ObjectProperties
from vlmimic_pipeline.reasoning.queries import FailureReasoning, FailureReasoningAnswer
from vlmimic_pipeline.skills import families

MAX_GRASP_SAMPLES = 48
REGION_LIMIT = 1.5           # normalised: a widened box stays within half an extent outside the object
MAX_PLANNING_TIMEOUT_S = 20.0


def _seen(props: dict[str, ObjectProperties]) -> dict:
    out = {}
    for label, p in sorted(props.items()):
        T = np.asarray(p.T_world_object, float)
        out[label] = {"xyz": T[:3, 3].round(4).tolist(), "extents": np.asarray(p.extents).round(4).tolist(),
                      "yaw_deg": round(math.degrees(math.atan2(T[1, 0], T[0, 0])), 1)}
    return out


def _moved(before: dict[str, ObjectProperties], after: dict[str, ObjectProperties]) -> dict[str, float]:
    return {label: round(float(np.linalg.norm(after[label].T_world_object[:3, 3] - p.T_world_object[:3, 3])), 4)
            for label, p in sorted(before.items()) if label in after}


def failure_query(step: SkillStep, reason: str, *, before: dict[str, ObjectProperties],
                  after: dict[str, ObjectProperties], end_effector: list[dict], gripper_width_m: float,
                  history: list[str], best_fraction: float | None = None,
                  candidates: int | None = None) -> FailureReasoning:
    """The query after a failed attempt: the executor's reason, the objects seen before and after it
    (a fresh observation), how far each moved, the executed end-effector path and the final opening."""
    numbers = {"failure_reason": reason, "failed_step": step.description, "family": step.manipulation.family,
               "slave": step.slave, "master": step.master, "gripper_width_m": round(float(gripper_width_m), 4),
               "object_properties": {"before": _seen(before), "after": _seen(after)},
               "moved_m": _moved(before, after), "end_effector_trajectory": end_effector,
               "history": list(history)}
    if best_fraction is not None:
        numbers["best_fraction"] = round(float(best_fraction), 3)
    if candidates is not None:
        numbers["candidates"] = int(candidates)
    return FailureReasoning(numbers=numbers)


def _scaled_box(region, scale: float):
    low, high = np.asarray(region.position_low, float), np.asarray(region.position_high, float)
    centre, half = (low + high) / 2, (high - low) / 2 * scale
    return (np.clip(centre - half, -REGION_LIMIT, REGION_LIMIT).round(4).tolist(),
            np.clip(centre + half, -REGION_LIMIT, REGION_LIMIT).round(4).tolist())


def _with_parameters(step: SkillStep, parameters: dict) -> SkillStep:
    record = step.manipulation
    manipulation = dataclasses.replace(record, parameters=parameters,
                                       code=families.trajectory_code(record.family, parameters))
    return dataclasses.replace(step, manipulation=manipulation)


def apply_correction(step: SkillStep, config: ExecutionConfig,
                     answer: FailureReasoningAnswer) -> tuple[SkillStep, ExecutionConfig, str] | None:
    """(step, execution config, what was changed) for the next attempt; None when the answer gives up.

    A change that does not fit the step (e.g. raise_lift for a pull) falls back to more grasp samples,
    so every retry differs from the attempt before it.
    """
    change, p = answer.change, answer.parameters
    region, parameters = step.grasp.region, dict(step.manipulation.parameters)
    if change == "give_up":
        return None
    if change in ("widen_grasp_region", "shrink_grasp_region"):
        scale = float(p.get("scale", 1.5 if change == "widen_grasp_region" else 0.5))
        low, high = _scaled_box(region, scale)
        cone = float(np.clip(region.cone_deg + float(p.get("cone_deg", 0.0)), 0.0, 60.0))
        grasp = dataclasses.replace(step.grasp, region=dataclasses.replace(region, position_low=low,
                                                                            position_high=high, cone_deg=cone))
        return dataclasses.replace(step, grasp=grasp), config, f"grasp box x{scale:g}, cone {cone:.1f} deg"
    if change == "raise_lift" and "lift_m" in parameters:
        parameters["lift_m"] = round(parameters["lift_m"] + float(p.get("delta_m", 0.03)), 4)
        return _with_parameters(step, parameters), config, f"lift {parameters['lift_m'] * 100:.1f} cm"
    if change == "lower_place_height" and "place_clearance_m" in parameters:
        parameters["place_clearance_m"] = families.clip_place_clearance(
            parameters["place_clearance_m"] - float(p.get("delta_m", 0.01)), parameters.get("place_on", "top"))
        return _with_parameters(step, parameters), config, f"place clearance {parameters['place_clearance_m']:.3f} m"
    if change == "extend_motion" and "distance_ratio" in parameters:
        parameters["distance_ratio"] = round(parameters["distance_ratio"] * float(p.get("factor", 1.2)), 4)
        return _with_parameters(step, parameters), config, f"distance ratio {parameters['distance_ratio']:.3f}"
    if change == "regenerate_code":
        # the code is regenerated from the family and its parameters, not taken from the reasoner again
        return _with_parameters(step, parameters), config, f"code regenerated for {step.manipulation.family}"
    if change == "replan":
        timeout = min(MAX_PLANNING_TIMEOUT_S, config.planning_timeout_s * float(p.get("planning_timeout_factor", 2.0)))
        return step, config.model_copy(update={"planning_timeout_s": timeout}), f"planning timeout {timeout:.1f} s"
    factor = float(p.get("samples_factor", 2.0)) if change == "resample_grasp" else 2.0
    samples = int(min(MAX_GRASP_SAMPLES, max(config.grasp_samples + 1, math.ceil(config.grasp_samples * factor))))
    return step, config.model_copy(update={"grasp_samples": samples}), f"{samples} grasp samples"


def step_outcome(step: SkillStep, before: dict[str, ObjectProperties], after: dict[str, ObjectProperties],
                 tolerance_m: float) -> tuple[float | None, str]:
    """(distance, failure reason or "") of a step the executor reported done, judged by perception:
    is the slave, seen again, where the step's trajectory (run for the objects seen before) ends?"""
    from vlmimic_pipeline.adaptation.iterative import adapted_keypoints
    from vlmimic_pipeline.geometry import invert

    missing = [name for name in (step.slave, step.master) if name not in after]
    if missing:
        return None, f"after the step, {missing} not visible"
    planned = np.asarray(adapted_keypoints(step.manipulation.code, before[step.slave], before[step.master]))[:, :3]
    start = (invert(before[step.master].T_world_object) @ before[step.slave].T_world_object)[:3, 3]
    end = (invert(after[step.master].T_world_object) @ after[step.slave].T_world_object)[:3, 3]
    # the displacement, not the end point: a part's box as seen changes with how much of it shows
    distance = float(np.linalg.norm((end - start) - (planned[-1] - planned[0])))
    if distance <= tolerance_m:
        return distance, ""
    return distance, (f"executed, but perception sees the {step.slave} {distance * 100:.1f} cm from where the "
                      f"trajectory ends, so the step's success condition is not met")
