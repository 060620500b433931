"""The knowledge bank B: high-level task knowledge and low-level constraints, retrievable by text."""

from __future__ import annotations

import re
from collections import Counter, defaultdict
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from vlmimic_pipeline.skills.constraints import (
    GraspConstraint, GraspDemo, LearningConfig, ManipulationConstraintRecord, ManipulationDemo,
    learn_grasp_constraints, learn_manipulation_constraints)
from vlmimic_pipeline.perception.pixel_segmentation import same_colour_class
from vlmimic_pipeline.perception.segmentation import HAND_LABELS
from vlmimic_pipeline.skills.retrieval import DEFAULT_ENCODER, BankIndex


@dataclass
class VideoKnowledge:
    """What one grounded video contributes."""

    video: str
    instruction: str
    steps: list[dict]                                   # description, phase, master, slave (in order)
    grasps: list[tuple[str, str, GraspDemo]]            # (object, description, demo)
    manipulations: list[tuple[str, str, str, ManipulationDemo]]   # (slave, master, description, demo)
    object_descriptors: dict[str, list[float]] = field(default_factory=dict)   # label -> image descriptor

    def as_dict(self) -> dict:
        return {"video": self.video, "instruction": self.instruction, "steps": self.steps,
                "grasps": [[o, d, asdict(g)] for o, d, g in self.grasps],
                "manipulations": [[s, m, d, asdict(x)] for s, m, d, x in self.manipulations],
                "object_descriptors": self.object_descriptors}

    @classmethod
    def from_dict(cls, doc: dict) -> "VideoKnowledge":
        return cls(doc["video"], doc["instruction"], doc["steps"],
                   [(o, d, GraspDemo.from_dict(g)) for o, d, g in doc["grasps"]],
                   [(s, m, d, ManipulationDemo.from_dict(x)) for s, m, d, x in doc["manipulations"]],
                   doc.get("object_descriptors", {}))


@dataclass
class KnowledgeBank:
    high_level: list[dict] = field(default_factory=list)
    grasp: dict[str, GraspConstraint] = field(default_factory=dict)
    manipulation: dict[str, ManipulationConstraintRecord] = field(default_factory=dict)
    pictures: dict[str, bytes] = field(default_factory=dict)
    index: BankIndex | None = None           # text embeddings of every entry, for retrieval
    object_descriptors: dict[str, list[float]] = field(default_factory=dict)   # label -> mean image descriptor

    def build_index(self, encoder: str = DEFAULT_ENCODER) -> BankIndex:
        rows = [{"key": e["task"], "level": "high", "kind": "task", "text": text}
                for e in self.high_level for text in dict.fromkeys([e["task"], *e.get("instructions", [])])]
        rows += [{"key": k, "level": "low", "kind": "grasp", "text": k} for k in self.grasp]
        rows += [{"key": k, "level": "low", "kind": m.family, "text": k} for k, m in self.manipulation.items()]
        self.index = BankIndex.build(rows, encoder)
        return self.index

    def retrieve_tasks(self, instruction: str) -> list[dict]:
        """High-level entries ranked by similarity to ``instruction`` of their task text or of any
        instruction their videos were recognised with (the best of them)."""
        index = self.index or self.build_index()
        by_task = {e["task"]: e for e in self.high_level}
        best: dict[str, float] = {}
        for hit in index.search(instruction, k=len(index), level="high"):
            best.setdefault(hit.key, float(hit.score))
        return [{**by_task[key], "similarity": score} for key, score in best.items()]

    def entry_object(self, key: str) -> str | None:
        """The object a low-level entry is about: the grasped object, or the manipulated slave."""
        if key in self.grasp:
            return self.grasp[key].object
        return self.manipulation[key].slave if key in self.manipulation else None

    def retrieve_low_level(self, description: str, descriptor=None, k: int = 3,
                           image_weight: float = 0.5) -> list[tuple[str, str, float]]:
        """(key, kind, score) of the low-level entries best matching a subtask description and, when
        given, the image descriptor of the object in view (object image + description, as in the paper)."""
        index = self.index or self.build_index()
        hits = index.search(description, k=len(index), level="low")
        scored = []
        for hit in hits:
            score = float(hit.score)
            stored = self.object_descriptors.get(self.entry_object(hit.key) or "")
            if descriptor is not None and stored is not None:
                score = (1 - image_weight) * score + image_weight * float(np.dot(descriptor, stored))
            scored.append((hit.key, hit.kind, score))
        return sorted(scored, key=lambda item: -item[2])[:k]

    def to_doc(self) -> dict:
        return {"high_level": self.high_level, "object_descriptors": self.object_descriptors,
                "grasp": {k: v.as_dict() for k, v in self.grasp.items()},
                "manipulation": {k: v.as_dict() for k, v in self.manipulation.items()},
                "encoder": self.index.encoder if self.index else None}

    @classmethod
    def from_doc(cls, doc: dict, index: BankIndex | None = None) -> "KnowledgeBank":
        return cls(doc["high_level"], {k: GraspConstraint.from_dict(v) for k, v in doc["grasp"].items()},
                   {k: ManipulationConstraintRecord.from_dict(v) for k, v in doc["manipulation"].items()},
                   index=index, object_descriptors=doc.get("object_descriptors", {}))


def _grasp_contexts(video: VideoKnowledge) -> dict[str, str]:
    """{grasp step description: master of the manipulation that follows it} in one video."""
    out = {}
    for grasp, after in zip(video.steps, video.steps[1:]):
        if grasp["phase"] == "grasp" and after["phase"] == "manipulation":
            out.setdefault(grasp["description"], after["master"])
    return out


def distinct_grasps(videos: list[VideoKnowledge]) -> list[VideoKnowledge]:
    """The videos with each grasp description that comes before manipulations of different masters
    ("grasp the lid" of a saucepan's knob and of a box's hinged lid) named after its master ("grasp the
    lid of the saucepan"), in the steps and the grasp demos alike: one constraint per grasp description
    would otherwise pool grasps of different objects (a knob from above, a tab from the front)."""
    masters: dict[str, set[str]] = defaultdict(set)
    for video in videos:
        for description, master in _grasp_contexts(video).items():
            masters[description].add(master)
    shared = {description for description, found in masters.items() if len(found) > 1}
    if not shared:
        return list(videos)
    out = []
    for video in videos:
        rename = {d: f"{d} of the {m}" for d, m in _grasp_contexts(video).items() if d in shared}
        steps = [{**step, "description": rename.get(step["description"], step["description"])}
                 if step["phase"] == "grasp" else step for step in video.steps]
        grasps = [(obj, rename.get(description, description), demo) for obj, description, demo in video.grasps]
        out.append(replace(video, steps=steps, grasps=grasps))
    return out


def build_knowledge_bank(videos: list[VideoKnowledge], reasoner, config: LearningConfig = LearningConfig(),
                         encoder: str = DEFAULT_ENCODER) -> KnowledgeBank:
    bank = KnowledgeBank()
    videos = distinct_grasps(unify_object_names(videos))
    for instruction, group in task_groups(videos):
        sequences = Counter(_steps(v) for v in group)
        steps = consensus_steps(list(sequences.elements()))
        support = sequences[steps]
        objects = sorted({name for step in steps for name in step[2:]})
        bank.high_level.append({
            "task": instruction,
            "steps": [{"description": d, "phase": p, "master": m, "slave": s, "knowledge_key": d}
                      for d, p, m, s in steps],
            "objects": objects, "videos": sorted(v.video for v in group), "support": support,
            # every instruction its videos were recognised with, most common first: each is retrieved
            "instructions": [text for text, _ in Counter(v.instruction for v in group).most_common()]})
    grasps = [item for video in videos for item in video.grasps]
    for constraint, picture in learn_grasp_constraints(grasps, reasoner, config):
        bank.grasp[constraint.description] = constraint
        bank.pictures[f"grasp/{constraint.description}.png"] = picture
    manipulations = [item for video in videos for item in video.manipulations]
    for record, picture in learn_manipulation_constraints(manipulations, reasoner, config):
        bank.manipulation[record.description] = record
        bank.pictures[f"manipulation/{record.description}.png"] = picture
    bank.build_index(encoder)
    bank.object_descriptors = mean_descriptors(videos)
    return bank


def consensus_steps(sequences: list[tuple]) -> tuple:
    """The step sequence (of one task's videos) that agrees with the others at the most steps, each step
    compared with the one at its place in every sequence: where a step was misread in some videos (the
    master taken for a neighbour), no two videos need agree throughout, and the sequence most like the
    rest is the one misread least. Ties go to the most common, then the first."""
    def agreement(candidate: tuple) -> int:
        return sum(a == b for other in sequences for a, b in zip(candidate, other))

    counts = Counter(sequences)
    return max(dict.fromkeys(sequences), key=lambda candidate: (agreement(candidate), counts[candidate]))


def _roles(video: VideoKnowledge) -> list[str]:
    """The objects a video's steps involve, in order of first appearance (the hand is no role)."""
    roles = []
    for step in video.steps:
        for name in (step["slave"], step["master"]):
            if name not in HAND_LABELS and name not in roles:
                roles.append(name)
    return roles


def _label_pattern(name: str) -> re.Pattern:
    # a whole label only: "red_box" is not a part of "red_box_2"
    return re.compile(rf"(?<![\w]){re.escape(name)}(?![\w])")


def _templates(video: VideoKnowledge, roles: list[str]) -> tuple[tuple, str, tuple]:
    """A video with each role's name replaced by its place ("pour from the <0> into the <1>"): its steps'
    phases and roles, its instruction, and what its steps do."""
    place = {name: f"<{i}>" for i, name in enumerate(roles)}

    def template(text: str) -> str:
        for name in sorted(roles, key=len, reverse=True):
            text = _label_pattern(name).sub(place[name], text)
        return text

    return (tuple((s["phase"], place.get(s["slave"], s["slave"]), place.get(s["master"], s["master"]))
                  for s in video.steps),
            template(video.instruction), tuple(template(s["description"]) for s in video.steps))


def _one_task(members: list[int], roles: list[list[str]], templates: list[tuple]) -> list[list[int]]:
    """Videos of one step pattern parted into tasks. Two are one task where each role's names could be one
    object's (`_same_look`) and their instructions agree, or what their steps do does: a sort of two
    blocks is "put the red_box in the tan_panel" in one video and "pick up the red_box" in the next, as
    recognition names the object that moved most; an open and a close of one drawer agree in neither."""
    def linked(i: int, j: int) -> bool:
        return (all(_same_look(a, b) for a, b in zip(roles[i], roles[j]))
                and (templates[i][1] == templates[j][1] or templates[i][2] == templates[j][2]))

    return [sorted(task) for task in _linked_groups(members, linked)]


def _linked_groups(items: list, linked) -> list[list]:
    """``items`` parted into groups, each holding every item linked to one of its own (transitively)."""
    groups: list[list] = []
    for item in items:
        joined = [group for group in groups if any(linked(item, other) for other in group)]
        groups = [group for group in groups if group not in joined] + [[*(x for g in joined for x in g), item]]
    return groups


def _same_look(a: str, b: str) -> bool:
    """Whether two names can be one object's in different videos: the same label, or look names of one
    hue (white, gray and black are one, as shading decides between them) with any shape word (a partial
    view decides between a cylinder and a panel)."""
    return a == b or same_colour_class(a, b)


def _renamed(video: VideoKnowledge, names: dict[str, str]) -> VideoKnowledge:
    def text(value: str) -> str:
        for old in sorted(names, key=len, reverse=True):
            value = _label_pattern(old).sub(names[old], value)
        return value

    def label(value: str) -> str:
        return names.get(value, value)

    steps = [{**step, "description": text(step["description"]), "master": label(step["master"]),
              "slave": label(step["slave"])} for step in video.steps]
    return replace(video, instruction=text(video.instruction), steps=steps,
                   grasps=[(label(o), text(d), g) for o, d, g in video.grasps],
                   manipulations=[(label(s), label(m), text(d), x) for s, m, d, x in video.manipulations],
                   object_descriptors={label(k): v for k, v in video.object_descriptors.items()})


def unify_object_names(videos: list[VideoKnowledge]) -> list[VideoKnowledge]:
    """Videos of one task given one name per object.

    Pixel perception names an object by its look in each video, and the look drifts: shading turns a
    white cup gray, a partial view turns it from a cylinder to a panel. Videos whose steps agree once
    each object is replaced by its role, and whose instructions or step descriptions agree too
    (`_one_task`), are one task; each role takes the name most of them gave it, where every video's
    name for it has that name's hue (`_same_look`). A video whose names differ in hue, or that calls
    another of its objects by a name it would take, keeps its own names. Names that already agree are
    left as they are.
    """
    roles = [_roles(video) for video in videos]
    templates = [_templates(video, found) for video, found in zip(videos, roles)]
    by_pattern: dict[tuple, list[int]] = defaultdict(list)
    for i in range(len(videos)):
        if roles[i]:
            by_pattern[templates[i][0]].append(i)
    out = list(videos)
    for members in (task for group in by_pattern.values() for task in _one_task(group, roles, templates)):
        if len(members) < 2:
            continue
        count = len(roles[members[0]])
        canonical = [Counter(roles[i][r] for i in members).most_common(1)[0][0] for r in range(count)]
        for i in members:
            names = {old: new for old, new in zip(roles[i], canonical) if old != new}
            if not names or not all(_same_look(old, new) for old, new in names.items()):
                continue
            others = (set(videos[i].object_descriptors) | set(roles[i])) - set(names)
            if others & set(names.values()):
                continue
            out[i] = _renamed(videos[i], names)
    return out


def _step_objects(video: VideoKnowledge) -> tuple[str, ...]:
    return tuple(sorted(_roles(video)))


def _steps(video: VideoKnowledge) -> tuple:
    return tuple((s["description"], s["phase"], s["master"], s["slave"]) for s in video.steps)


def _same_task(a: VideoKnowledge, b: VideoKnowledge) -> bool:
    """Two videos of one task: recognised with one instruction about the same objects, or showing the
    same steps on the same objects whatever their instructions (recognition names the object that moved
    most, and between similar motions noise decides which; see `_one_task`), or a long task's steps with
    one of them misread (`_one_step_apart`)."""
    return ((a.instruction == b.instruction and _step_objects(a) == _step_objects(b))
            or _steps(a) == _steps(b) or _one_step_apart(a, b))


MISREAD_MIN_MANIPULATIONS = 3   # a task this long may have one step misread and still be the same task


def _one_step_apart(a: VideoKnowledge, b: VideoKnowledge) -> bool:
    """Whether two videos of at least MISREAD_MIN_MANIPULATIONS manipulations act on objects of the same
    looks in the same order (`_same_look`) and their steps (phases, roles and what the manipulations do,
    each object by its place) differ at one step at most: a block set in a drawer read as taken off the cabinet
    beside it. Pixel names differ between such videos ("red_panel", "red_box"), so neither their
    instructions nor their steps agree as written, and the misread video would make a task of its own,
    retrieved alone."""
    roles_a, roles_b = _roles(a), _roles(b)
    if len(roles_a) != len(roles_b) or not all(_same_look(x, y) for x, y in zip(roles_a, roles_b)):
        return False
    (pattern_a, _, done_a), (pattern_b, _, done_b) = _templates(a, roles_a), _templates(b, roles_b)
    manipulations = sum(phase == "manipulation" for phase, _, _ in pattern_a)
    # a grasp's words name the master that follows where another video's differs (`distinct_grasps`)
    differing = sum(roles_of_a != roles_of_b or (roles_of_a[0] == "manipulation" and text_a != text_b)
                    for roles_of_a, roles_of_b, text_a, text_b in zip(pattern_a, pattern_b, done_a, done_b))
    return len(pattern_a) == len(pattern_b) and manipulations >= MISREAD_MIN_MANIPULATIONS and differing <= 1


def task_groups(videos: list[VideoKnowledge]) -> list[tuple[str, list[VideoKnowledge]]]:
    """Videos grouped into tasks (`_same_task`, transitively), as (task text, videos); the text is the
    instruction most of a task's videos were recognised with.

    The same words may name different tasks ("open the door" of a microwave and of a room): such
    groups get the objects appended to their text, so each keeps an entry (and plan) of its own. A video
    with no kept interaction has no plan to offer (nor to be retrieved) and is left out.
    """
    tasks = _linked_groups([v for v in videos if v.steps], _same_task)
    named = [(Counter(v.instruction for v in task).most_common(1)[0][0], task) for task in tasks]
    shared = Counter(instruction for instruction, _ in named)
    out = []
    for instruction, group in named:
        objects = sorted({name for video in group for name in _step_objects(video)})
        text = instruction if shared[instruction] == 1 else f"{instruction} ({', '.join(objects)})"
        out.append((text, sorted(group, key=lambda v: v.video)))
    return sorted(out, key=lambda item: item[0])


def first_videos_per_task(videos: list[VideoKnowledge], count: int | None) -> list[VideoKnowledge]:
    """The first ``count`` videos (by partition key) of each task; all of them when ``count`` is None."""
    if count is None:
        return list(videos)
    if count < 1:
        raise ValueError(f"videos per task must be at least 1, not {count}")
    by_task: dict[str, list[VideoKnowledge]] = defaultdict(list)
    for video in sorted(videos, key=lambda v: v.video):
        by_task[video.instruction].append(video)
    return [video for group in by_task.values() for video in group[:count]]


def mean_descriptors(videos: list[VideoKnowledge]) -> dict[str, list[float]]:
    """Per object label, the normalised mean of its image descriptors over the videos showing it."""
    by_label: dict[str, list] = defaultdict(list)
    for video in videos:
        for label, descriptor in video.object_descriptors.items():
            by_label[label].append(descriptor)
    out = {}
    for label, descriptors in sorted(by_label.items()):
        mean = np.mean(descriptors, axis=0)
        out[label] = (mean / (np.linalg.norm(mean) or 1.0)).round(6).tolist()
    return out
