"""Hierarchical constraints from demonstrations: grasp regions and manipulation trajectory code.

The same two functions serve one video (the per-video constraint assets) and all videos of a
subtask (the knowledge bank); the inputs are plain demonstration records.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Literal

import numpy as np
from pydantic import BaseModel

from vlmimic_pipeline.reasoning.queries import GraspGrouping, ManipulationConstraint
from vlmimic_pipeline.reasoning.render import render_grasps, render_trajectory
from vlmimic_pipeline.skills import families
from vlmimic_pipeline.skills.families import props_for
from vlmimic_pipeline.skills.grasp import GraspRegion, dbscan, fit_region, grasp_features
from vlmimic_pipeline.skills.sandbox import run_trajectory_code


GRASP_GROUPINGS = ("reasoner", "dbscan", "value")
REPRESENTATIONS = ("hierarchical", "geometric_only", "semantic_only")
DBSCAN_EPS = 0.6


class LearningConfig(BaseModel):
    """The paper's Table 4 (a), (b) choices.

    grasp_grouping: `reasoner` groups the rendered indexed grasps (the default), `dbscan` clusters their
    features without asking, `value` fits one region over every demonstrated grasp (direct value
    prediction, no grouping). representation: `hierarchical` keeps the semantic constraint and the
    trajectory code, `geometric_only` the code alone, `semantic_only` the semantic constraint alone,
    executed with the family's default parameters (the demonstrated geometry unused).
    """

    grasp_grouping: Literal["reasoner", "dbscan", "value"] = "reasoner"
    representation: Literal["hierarchical", "geometric_only", "semantic_only"] = "hierarchical"


@dataclass
class GraspDemo:
    """One demonstrated grasp: the TCP in the object frame, the object's extents, the finger opening."""

    T_object_tcp: list            # 4x4 nested list
    extents: list
    width_m: float
    source: str                   # video partition key
    touch: bool = False           # the fingers touched the object at this pose without closing on it

    @classmethod
    def from_dict(cls, doc: dict) -> "GraspDemo":
        return cls(**doc)


@dataclass
class ManipulationDemo:
    keypoints: list               # (K, 7) slave poses in the master frame
    slave_extents: list
    master_extents: list
    source: str

    @classmethod
    def from_dict(cls, doc: dict) -> "ManipulationDemo":
        return cls(**doc)


@dataclass
class GraspConstraint:
    object: str
    description: str
    semantic: str                 # Φ_s
    region: GraspRegion           # the bounded region in normalised object coordinates
    groups: list[list[int]]
    demos: list[GraspDemo]

    @property
    def touch(self) -> bool:
        """Most of the region's demonstrations touched the object without closing the fingers on it."""
        members = self.groups[0] if self.groups and self.groups[0] else range(len(self.demos))
        touches = [self.demos[i].touch for i in members]
        return bool(touches) and 2 * sum(touches) > len(touches)

    def as_dict(self) -> dict:
        return {"object": self.object, "description": self.description, "semantic": self.semantic,
                "region": self.region.as_dict(), "groups": self.groups, "demos": [asdict(d) for d in self.demos]}

    @classmethod
    def from_dict(cls, doc: dict) -> "GraspConstraint":
        return cls(doc["object"], doc["description"], doc["semantic"], GraspRegion.from_dict(doc["region"]),
                   doc["groups"], [GraspDemo.from_dict(d) for d in doc["demos"]])


@dataclass
class ManipulationConstraintRecord:
    slave: str
    master: str
    description: str
    semantic: str                 # Φ_s
    family: str
    parameters: dict
    code: str                     # Φ_g: trajectory code (DESIGN §6)
    reproduction_error_m: float   # mean distance between the code's and each demo's end pose
    path_deviation_m: float       # mean distance of the demos' keypoints to the code's path
    demos: list[ManipulationDemo]

    def as_dict(self) -> dict:
        doc = asdict(self)
        doc["demos"] = [asdict(d) for d in self.demos]
        return doc

    @classmethod
    def from_dict(cls, doc: dict) -> "ManipulationConstraintRecord":
        return cls(**{**doc, "demos": [ManipulationDemo.from_dict(d) for d in doc["demos"]]})


def learn_grasp_constraint(object_label: str, description: str, demos: list[GraspDemo], reasoner,
                           grouping: str = "reasoner") -> tuple[GraspConstraint, bytes]:
    """Group the demonstrated grasps (by ``grouping``), fit the largest group's region; with its picture."""
    transforms = [np.asarray(d.T_object_tcp, float) for d in demos]
    mean_extents = np.mean([d.extents for d in demos], axis=0)
    picture = render_grasps(mean_extents, [_scaled(T, d.extents, mean_extents) for T, d in zip(transforms, demos)],
                            object_label)
    features = [grasp_features(T, d.extents).round(5).tolist() for T, d in zip(transforms, demos)]
    if grouping == "reasoner":
        answer = reasoner.answer(GraspGrouping(numbers={"features": features}, images=[picture], object=object_label))
        groups, semantic = answer.groups, answer.semantic
    elif grouping == "dbscan":
        labels = dbscan(np.asarray(features), DBSCAN_EPS)
        groups = sorted((np.nonzero(labels == k)[0].tolist() for k in range(labels.max() + 1)), key=len, reverse=True)
        semantic = f"grasp the {object_label} as the largest DBSCAN cluster of demonstrated grasps does"
    elif grouping == "value":
        groups = [list(range(len(demos)))]
        semantic = f"grasp the {object_label} within the span of all demonstrated grasps"
    else:
        raise ValueError(f"unknown grasp grouping {grouping!r}; known: {', '.join(GRASP_GROUPINGS)}")
    main = groups[0]
    region = fit_region([transforms[i] for i in main], [demos[i].extents for i in main],
                        [demos[i].width_m for i in main])
    return GraspConstraint(object_label, description, semantic, region, groups, demos), picture


def _scaled(T: np.ndarray, extents, target_extents) -> np.ndarray:
    out = T.copy()
    out[:3, 3] = T[:3, 3] / np.asarray(extents) * np.asarray(target_extents)
    return out


def reproduction_errors(code: str, demos: list[ManipulationDemo], timeout_s: float = 5.0) -> tuple[float, float]:
    """(end error, path deviation) of the trajectory code against its demos, run sandboxed.

    The end error is the mean distance between where the generated and the demonstrated slave end
    up (what the task needs); the path deviation the mean distance of each demonstrated keypoint
    to the generated path (detours a parametric family leaves out).
    """
    ends, paths = [], []
    for demo in demos:
        keypoints = np.asarray(demo.keypoints, float)
        generated = np.asarray(run_trajectory_code(
            code, props_for(keypoints[0], demo.slave_extents, demo.master_extents), timeout_s), float)
        ends.append(float(np.linalg.norm(generated[-1, :3] - keypoints[-1, :3])))
        gaps = np.linalg.norm(keypoints[:, None, :3] - generated[None, :, :3], axis=2).min(axis=1)
        paths.append(float(gaps.mean()))
    return float(np.mean(ends)), float(np.mean(paths))


# What a subtask's words alone imply, without the demonstrated numbers: "put X on Y" lands X on Y's
# centre after a 10 cm lift; "pull X out of Y" moves X half of Y's depth toward the robot (+x of the
# object frame faces the robot base); families the words cannot parameterise keep their fitted values.
SEMANTIC_DEFAULTS = {
    "lift_carry_place": {"goal_xy_normalised": [0.0, 0.0], "place_clearance_m": 0.0, "lift_m": 0.10},
    "prismatic": {"direction": [1.0, 0.0, 0.0], "distance_ratio": 0.5},
}


def semantic_only_parameters(family: str, fitted: dict) -> dict:
    return dict(SEMANTIC_DEFAULTS.get(family, fitted))


SAME_OBJECTS_SIZE = 0.1   # slaves and masters this alike in size (size_match: within about 2x) are the same pair


def demos_of_one_pair(demos: list[ManipulationDemo]) -> list[ManipulationDemo]:
    """The demos that moved the same slave relative to the same master, judged by size: the largest group
    agreeing in both sizes with one of them (the first such demo where groups tie). A video whose
    grounding took another object for a role (a sliver of the board the knife hid, 1 cm wide, for the
    board) would otherwise pull the fitted goal, which is normalised by the master's size, far off."""
    from vlmimic_pipeline.reasoning.geometric import size_match, size_profile

    def same_pair(a: ManipulationDemo, b: ManipulationDemo) -> bool:
        return all(size_match(size_profile(x), size_profile(y)) >= SAME_OBJECTS_SIZE
                   for x, y in ((a.slave_extents, b.slave_extents), (a.master_extents, b.master_extents)))

    groups = [[other for other in demos if same_pair(demo, other)] for demo in demos]
    return max(groups, key=len) if groups else demos


def learn_manipulation_constraint(slave: str, master: str, description: str, demos: list[ManipulationDemo],
                                  reasoner, representation: str = "hierarchical"
                                  ) -> tuple[ManipulationConstraintRecord, bytes]:
    """Semantic constraint and trajectory code from the keypoints of the demos of a subtask that moved
    one pair of objects (`demos_of_one_pair`)."""
    if representation not in REPRESENTATIONS:
        raise ValueError(f"unknown representation {representation!r}; known: {', '.join(REPRESENTATIONS)}")
    demos = demos_of_one_pair(demos)
    master_extents = np.mean([d.master_extents for d in demos], axis=0)
    picture = render_trajectory(master_extents, [np.asarray(d.keypoints) for d in demos], f"{slave} in {master}")
    numbers = {"demos": [{"keypoints": d.keypoints, "slave_extents": d.slave_extents,
                          "master_extents": d.master_extents} for d in demos]}
    answer = reasoner.answer(ManipulationConstraint(numbers=numbers, images=[picture], description=description,
                                                    master=master, slave=slave))
    semantic, parameters, code = answer.semantic, answer.parameters, answer.code
    if representation == "geometric_only":
        semantic = ""
    elif representation == "semantic_only":
        parameters = semantic_only_parameters(answer.family, answer.parameters)
        code = families.trajectory_code(answer.family, parameters)
    end_error, deviation = reproduction_errors(code, demos)
    return ManipulationConstraintRecord(slave, master, description, semantic, answer.family,
                                        parameters, code, end_error, deviation, demos), picture


def grasp_demos(interactions, subtasks, source: str) -> list[tuple[str, str, GraspDemo]]:
    """(object, grasp description, demo) per interaction row of the `interactions` table."""
    from vlmimic_pipeline.io.records import grasp_transform

    descriptions = dict(zip(subtasks["subtask"], subtasks["description"]))
    return [(row.slave, descriptions[row.grasp_subtask],
             GraspDemo(grasp_transform(row).tolist(), list(row.slave_extents), float(row.grasp_width_m), source,
                       bool(getattr(row, "touch", False))))
            for row in interactions.itertuples()]


def manipulation_demos(interactions, source: str) -> list[tuple[str, str, str, ManipulationDemo]]:
    """(slave, master, description, demo) per interaction row of the `interactions` table."""
    return [(row.slave, row.master, row.description,
             ManipulationDemo([list(k) for k in row.keypoints], list(row.slave_extents), list(row.master_extents),
                              source))
            for row in interactions.itertuples()]


def learn_grasp_constraints(items: list[tuple[str, str, GraspDemo]], reasoner,
                            config: LearningConfig = LearningConfig()) -> list[tuple[GraspConstraint, bytes]]:
    """One constraint per (object, grasp description) over all its demos."""
    groups: dict[tuple[str, str], list[GraspDemo]] = {}
    for obj, description, demo in items:
        groups.setdefault((obj, description), []).append(demo)
    return [learn_grasp_constraint(obj, description, demos, reasoner, config.grasp_grouping)
            for (obj, description), demos in sorted(groups.items())]


def learn_manipulation_constraints(items: list[tuple[str, str, str, ManipulationDemo]], reasoner,
                                   config: LearningConfig = LearningConfig()
                                   ) -> list[tuple[ManipulationConstraintRecord, bytes]]:
    """One constraint per (slave, master, description) over all its demos."""
    groups: dict[tuple[str, str, str], list[ManipulationDemo]] = {}
    for slave, master, description, demo in items:
        groups.setdefault((slave, master, description), []).append(demo)
    return [learn_manipulation_constraint(slave, master, description, demos, reasoner, config.representation)
            for (slave, master, description), demos in sorted(groups.items())]
