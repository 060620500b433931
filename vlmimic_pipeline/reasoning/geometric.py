"""The offline `geometric` reasoner: answers every query from its structured numbers alone.

It uses classical rules and geometry (support relations, DBSCAN grouping, parametric trajectory
families). It never looks at images and is not a vision-language model; it also provides the
paper's non-VLM ablation rows.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel

from vlmimic_pipeline.reasoning import queries as q
from vlmimic_pipeline.reasoning.protocol import register_reasoner
from vlmimic_pipeline.skills import families
from vlmimic_pipeline.skills.grasp import dbscan, direction_words

ON_TOLERANCE_M = 0.025       # a supported object's bottom lies this close to its support's top
MOVED_M = 0.03


def _box(obj: dict, when: str) -> tuple[np.ndarray, np.ndarray]:
    return np.asarray(obj[f"{when}_min"], float), np.asarray(obj[f"{when}_max"], float)


def _is_on(top: dict, bottom: dict, when: str) -> bool:
    tmin, tmax = _box(top, when)
    bmin, bmax = _box(bottom, when)
    centre = (tmin[:2] + tmax[:2]) / 2
    over = np.all(centre >= bmin[:2]) and np.all(centre <= bmax[:2])
    return bool(over and abs(tmin[2] - bmax[2]) <= ON_TOLERANCE_M and tmax[2] > bmax[2])


def _box_gap(a: dict, b: dict, when: str) -> float:
    """Distance between two axis-aligned boxes (0 when they touch or overlap)."""
    amin, amax = _box(a, when)
    bmin, bmax = _box(b, when)
    return float(np.linalg.norm(np.maximum(0.0, np.maximum(amin - bmax, bmin - amax))))


def _is_inside(inner: dict, outer: dict, when: str) -> bool:
    """Inner's box touches outer's and its centre lies within outer's box grown by the tolerance."""
    imin, imax = _box(inner, when)
    omin, omax = _box(outer, when)
    centre = (imin + imax) / 2
    within = np.all(centre >= omin - ON_TOLERANCE_M) and np.all(centre <= omax + ON_TOLERANCE_M)
    smaller = np.prod(np.maximum(imax - imin, 1e-6)) < np.prod(np.maximum(omax - omin, 1e-6))
    return bool(within and smaller and _box_gap(inner, outer, when) == 0.0)


def _relations(objects: list[dict], when: str) -> dict[str, list[str]]:
    out = {o["label"]: [] for o in objects}
    for a in objects:
        for b in objects:
            if a is b:
                continue
            if _is_on(a, b, when):
                out[a["label"]].append(f"on {b['label']}")
            elif _is_inside(a, b, when):
                out[a["label"]].append(f"in {b['label']}")
    return out


@register_reasoner("geometric")
class GeometricReasoner:
    is_vlm = False

    def __init__(self, grasp_eps: float = 0.6):
        self.grasp_eps = grasp_eps

    def answer(self, query: q.Query) -> BaseModel:
        handler = getattr(self, "_" + type(query).__name__.lower(), None)
        if handler is None:
            raise NotImplementedError(f"the geometric reasoner does not answer {type(query).__name__}")
        return query.Answer.model_validate(handler(query))

    # --- TaskRecognition: which object moved, and where did it end up? ---------------------------
    def _taskrecognition(self, query: q.TaskRecognition) -> dict:
        objects = query.numbers["objects"]
        first = _relations(objects, "first")
        last = _relations(objects, "last")
        moved = sorted(objects, key=lambda o: -o["moved_m"])
        answer_objects = [{"name": o["label"], "relations": first[o["label"]]} for o in objects]
        if not moved or moved[0]["moved_m"] < MOVED_M:
            return {"instruction": "no object was moved", "objects": answer_objects}
        main = moved[0]
        on_last = [r.split(" ", 1)[1] for r in last[main["label"]] if r.startswith("on ")]
        in_first = [r.split(" ", 1)[1] for r in first[main["label"]] if r.startswith("in ")]
        if on_last and not any(r == f"on {on_last[0]}" for r in first[main["label"]]):
            instruction = f"put the {main['label']} on the {on_last[0]}"
        elif in_first:
            container = next(o for o in objects if o["label"] == in_first[0])
            c = (np.asarray(container["first_min"]) + np.asarray(container["first_max"])) / 2
            away = (np.linalg.norm(np.asarray(main["last_centre"]) - c)
                    > np.linalg.norm(np.asarray(main["first_centre"]) - c))
            instruction = f"{'open' if away else 'close'} the {main['label']}"
        else:
            instruction = f"move the {main['label']}"
        return {"instruction": instruction, "objects": answer_objects}

    # --- SubtaskRecognition: grasp phase, then manipulation phase ---------------------------------
    def _subtaskrecognition(self, query: q.SubtaskRecognition) -> dict:
        n = query.numbers
        slave = query.slave
        master = min(n["end_distances"], key=n["end_distances"].get)
        family = families.classify_motion(families.MotionFeatures(**{
            k: tuple(v) if k == "displacement" else v for k, v in n["motion"].items()}))
        verb = {"lift_carry_place": f"put the {slave} on the {master}",
                "prismatic": f"pull the {slave} out of the {master}"
                if n["moved_away_from_master"] else f"push the {slave} into the {master}",
                "keypoint_replay": f"move the {slave} relative to the {master}"}[family]
        return {"subtasks": [
            {"description": f"grasp the {slave}", "phase": "grasp", "master": slave, "slave": n["hand"]},
            {"description": verb, "phase": "manipulation", "master": master, "slave": slave}]}

    # --- GraspGrouping: DBSCAN over normalised grasp features -------------------------------------
    def _graspgrouping(self, query: q.GraspGrouping) -> dict:
        features = np.asarray(query.numbers["features"], float)
        labels = dbscan(features, self.grasp_eps)
        groups = [np.nonzero(labels == k)[0].tolist() for k in range(labels.max() + 1)]
        groups.sort(key=len, reverse=True)
        main = features[groups[0]]
        where = direction_words(main[:, 3:6].mean(axis=0))
        return {"groups": groups,
                "semantic": f"grasp the {query.object} {where}, fingers closing across it, "
                            f"near the demonstrated contact ({len(groups[0])} of {len(features)} grasps agree)"}

    # --- ManipulationConstraint: fit a trajectory family ------------------------------------------
    def _manipulationconstraint(self, query: q.ManipulationConstraint) -> dict:
        demos = query.numbers["demos"]
        votes = [families.classify_motion(families.motion_features(d["keypoints"])) for d in demos]
        family = max(set(votes), key=votes.count)
        parameters = families.fit_family(family, demos)
        return {"semantic": families.describe(family, parameters, query.slave, query.master),
                "family": family, "parameters": parameters,
                "code": families.trajectory_code(family, parameters)}

    # --- HighLevelPlan: the most similar demonstrated task, roles mapped by name ------------------
    def _highlevelplan(self, query: q.HighLevelPlan) -> dict:
        candidates = query.numbers["candidates"]
        best = max(candidates, key=lambda c: c["similarity"])
        scene = list(query.scene_objects)
        mapping = {}
        for role in best["objects"]:
            if role in scene:
                mapping[role] = role
            else:
                words = set(role.split("_"))
                ranked = sorted(scene, key=lambda s: -len(words & set(s.split("_"))))
                mapping[role] = ranked[0] if ranked else role
        steps = [{**step, "master": mapping.get(step["master"], step["master"]),
                  "slave": mapping.get(step["slave"], step["slave"])} for step in best["steps"]]
        return {"steps": steps, "object_mapping": mapping}
