"""High-level planning in a new scene: retrieve task knowledge, map object roles, attach constraints."""

from __future__ import annotations

from collections import Counter, defaultdict
from collections.abc import Mapping
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from vlmimic_pipeline.grounding.support import SUPPORT_LABEL
from vlmimic_pipeline.geometry import yaw_matrix
from vlmimic_pipeline.perception.objects import MIN_POINTS, ObjectProperties, estimate_properties
from vlmimic_pipeline.perception.pixel_segmentation import COLOURS, look_name_parts, same_colour_class
from vlmimic_pipeline.perception.segmentation import HAND_LABELS
from vlmimic_pipeline.reasoning.geometric import PART_SUFFIX, match_roles, size_match, size_profile
from vlmimic_pipeline.reasoning.mentions import COLOUR_SYNONYMS, Mention, asked_roles, mentions
from vlmimic_pipeline.reasoning.protocol import describe_reasoner
from vlmimic_pipeline.reasoning.queries import HighLevelPlan
from vlmimic_pipeline.skills.bank import KnowledgeBank
from vlmimic_pipeline.skills.constraints import GraspConstraint, ManipulationConstraintRecord


@dataclass
class SkillStep:
    """A grasp step followed by the manipulation it enables."""

    grasp_description: str
    description: str
    slave: str                    # scene object grasped and moved
    master: str                   # scene object it moves relative to
    grasp: GraspConstraint
    manipulation: ManipulationConstraintRecord

    def as_dict(self) -> dict:
        return {"grasp_description": self.grasp_description, "description": self.description,
                "slave": self.slave, "master": self.master, "grasp": self.grasp.as_dict(),
                "manipulation": self.manipulation.as_dict()}

    @classmethod
    def from_dict(cls, doc: dict) -> "SkillStep":
        return cls(doc["grasp_description"], doc["description"], doc["slave"], doc["master"],
                   GraspConstraint.from_dict(doc["grasp"]), ManipulationConstraintRecord.from_dict(doc["manipulation"]))


@dataclass
class AdaptedSkill:
    instruction: str
    retrieved_task: str
    similarity: float
    object_mapping: dict[str, str]
    steps: list[SkillStep]
    reasoner: str
    # size_profile of each object the steps name, as planned: what finds the object again in another
    # view of a scene, where perception may name it otherwise (pixel names follow the look)
    object_sizes: dict[str, list[float]] = field(default_factory=dict)
    # {step object: the index, into mentions(instruction), of the object the instruction says plays it}:
    # another scene's instruction (same words, other colours) says what to look for there (`asked_in`)
    mention_of: dict[str, int] = field(default_factory=dict)
    # size_profile of the demonstrated object each step object plays (where one role maps to it): what
    # such an object measures where another scene's instruction names another kind of object for it
    demonstrated_sizes: dict[str, list[float]] = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {"instruction": self.instruction, "retrieved_task": self.retrieved_task,
                "similarity": self.similarity, "object_mapping": self.object_mapping,
                "steps": [s.as_dict() for s in self.steps], "reasoner": self.reasoner,
                "object_sizes": self.object_sizes, "mention_of": self.mention_of,
                "demonstrated_sizes": self.demonstrated_sizes}

    @classmethod
    def from_dict(cls, doc: dict) -> "AdaptedSkill":
        return cls(doc["instruction"], doc["retrieved_task"], doc["similarity"], doc["object_mapping"],
                   [SkillStep.from_dict(s) for s in doc["steps"]], doc["reasoner"], doc.get("object_sizes", {}),
                   doc.get("mention_of", {}), doc.get("demonstrated_sizes", {}))

    def asked_in(self, instruction: str | None) -> dict[str, Mention]:
        """{step object: what ``instruction`` (this scene's; default the planned one) says of it}, where it
        mentions as many objects as the planned instruction did; else {}."""
        said, planned = mentions(instruction or self.instruction), mentions(self.instruction)
        if len(said) != len(planned):
            return {}
        return {name: said[i] for name, i in self.mention_of.items() if i < len(said)}

    def reference_sizes(self, instruction: str | None) -> dict[str, list[float]]:
        """The size each step object is looked for by in a scene ``instruction`` is about (default: the
        planned one): as planned, unless ``instruction`` names another kind of object for it than the
        planned instruction did ("the red tomato soup can" where the plan was made on "the red gelatin
        box": the planned size is the other object's). Then it is the demonstrated object's, or none."""
        asked, planned = self.asked_in(instruction), self.asked_in(None)
        sizes = dict(self.object_sizes)
        for name, mention in asked.items():
            if name in planned and kind_of(mention) != kind_of(planned[name]):
                sizes.pop(name, None)
                if name in self.demonstrated_sizes:
                    sizes[name] = self.demonstrated_sizes[name]
        return sizes

    def step_objects(self) -> list[str]:
        """The scene objects the steps name, in order of first use (the support excepted)."""
        names = [name for step in self.steps for name in (step.slave, step.master) if name != SUPPORT_LABEL]
        return list(dict.fromkeys(names))


def kind_of(mention: Mention) -> str:
    """A mention's words without its colour words: the kind of object it names ("tomato soup can")."""
    return " ".join(word for word in mention.words.split() if COLOUR_SYNONYMS.get(word, word) not in COLOURS)


def role_sizes(bank: KnowledgeBank, steps: list[dict]) -> dict[str, list[float]]:
    """Mean size_profile of each object a retrieved plan's steps name, from the demonstrations behind its
    bank entries: as grasped and moved (the grasped object's extents at each grasp, the slave's of each
    motion) where the plan moves it, else as the master of a motion. A moved object is seen on its own;
    one something is put on is seen with it at times (a tower's block with the next one coming down)."""
    moved: dict[str, list] = defaultdict(list)
    still: dict[str, list] = defaultdict(list)
    for step in steps:
        key = step["knowledge_key"]
        if step["phase"] == "grasp" and key in bank.grasp:
            moved[step["master"]] += [size_profile(d.extents) for d in bank.grasp[key].demos]
        elif key in bank.manipulation:
            for demo in bank.manipulation[key].demos:
                moved[step["slave"]].append(size_profile(demo.slave_extents))
                still[step["master"]].append(size_profile(demo.master_extents))
    return {name: np.mean(moved.get(name) or still[name], axis=0).round(4).tolist() for name in dict.fromkeys([*moved, *still])
            if (moved.get(name) or still.get(name)) and name not in (*HAND_LABELS, SUPPORT_LABEL)}


def role_pairs(bank: KnowledgeBank, steps: list[dict]) -> list[list]:
    """[slave, master, size_profile of the box around both as demonstrated] for each manipulation step
    of a retrieved plan that moves one object relative to another: the size one object has where
    perception sees the two as one (see DemonstratedPair)."""
    out = []
    for step in steps:
        key, roles = step["knowledge_key"], (step["slave"], step["master"])
        if (step["phase"] != "manipulation" or key not in bank.manipulation
                or set(roles) & {*HAND_LABELS, SUPPORT_LABEL}):
            continue
        pair = DemonstratedPair.of_constraint(bank.manipulation[key])
        if pair is not None:
            out.append([*roles, size_profile(pair.union_extents)])
    return out


def adapt_skill(bank: KnowledgeBank, instruction: str, scene_objects: list[str] | Mapping[str, ObjectProperties],
                reasoner) -> AdaptedSkill:
    """Plan with the most similar demonstrated task; pair each grasp with its manipulation.

    ``scene_objects`` are the names perception gave the scene's objects, or better its objects by name
    (ObjectProperties): then roles are matched by size too, which transfers to a scene perception names
    otherwise (pixel names follow colours, which unseen scenes change)."""
    candidates = bank.retrieve_tasks(instruction)
    if not candidates:
        raise ValueError("the knowledge bank is empty: ground some demonstrations first")
    observed = dict(scene_objects) if isinstance(scene_objects, Mapping) else {}
    sizes_of = [role_sizes(bank, c["steps"]) for c in candidates]
    numbers = {"candidates": [{**{k: c[k] for k in ("task", "steps", "objects", "similarity", "instructions")
                                  if k in c},
                               "role_sizes": sizes, "role_pairs": role_pairs(bank, c["steps"])}
                              for c, sizes in zip(candidates, sizes_of)]}
    if observed:
        numbers["scene_sizes"] = {name: size_profile(props.extents) for name, props in observed.items()
                                  if name != SUPPORT_LABEL}
    # the support under an object is in view wherever the object is (grounding/support.py)
    scene_objects = list(scene_objects)
    scene_objects = [*scene_objects, SUPPORT_LABEL] if SUPPORT_LABEL not in scene_objects else scene_objects
    plan = reasoner.answer(HighLevelPlan(numbers=numbers, instruction=instruction, scene_objects=scene_objects))
    if not plan.steps:
        raise ValueError(f"the plan for {instruction!r} has no steps")
    # the candidate the plan came from: the one with the same steps (entries may share a first step)
    keys = [step.knowledge_key for step in plan.steps]
    best = next((c for c in candidates if [s["knowledge_key"] for s in c["steps"]] == keys),
                next(c for c in candidates if c["steps"] and c["steps"][0]["knowledge_key"] == keys[0]))
    steps, pending = [], None
    cut_for = {}            # a demonstrated role -> the part cut out of an object for it
    for step in plan.steps:
        if step.phase == "grasp":
            pending = step
            continue
        if pending is None or step.knowledge_key not in bank.manipulation:
            raise ValueError(f"plan step {step.description!r} has no grasp before it or no bank entry")
        missing = [name for name in (step.slave, step.master) if name not in scene_objects]
        if missing:
            raise ValueError(f"plan step {step.description!r} needs {missing}, not seen in the scene {scene_objects}")
        record = bank.manipulation[step.knowledge_key]
        # a role cut out of an object at an earlier step is that part here too (the tower's first block,
        # seen as one with the plate, is what the second block goes on, not the plate)
        skill_step = SkillStep(pending.description, step.description, cut_for.get(record.slave, step.slave),
                               cut_for.get(record.master, step.master), bank.grasp[pending.knowledge_key], record)
        if skill_step.slave == skill_step.master and skill_step.master in observed:
            # both roles mapped to one object: the pair seen as one (a door and its frame of one colour)
            skill_step = _split_roles(skill_step, observed)
            if skill_step.slave != skill_step.master:
                cut_for[record.slave] = skill_step.slave
        steps.append(skill_step)
        pending = None
    skill = AdaptedSkill(instruction, best["task"], float(best["similarity"]), plan.object_mapping, steps,
                         describe_reasoner(reasoner))
    # which object of the instruction each step object is, by the order the demonstrations name them
    mention_of = {plan.object_mapping.get(role, role): i
                  for role, i in asked_roles(instruction, best.get("instructions", ())).items()}
    skill.mention_of = {name: i for name, i in mention_of.items() if name in skill.step_objects()}
    # sizes as observed where the scene's objects were given, else as demonstrated for the role mapped there
    demonstrated = {plan.object_mapping.get(role, role): size
                    for role, size in sizes_of[candidates.index(best)].items()}
    skill.object_sizes = {name: size_profile(observed[name].extents) if name in observed else demonstrated[name]
                          for name in skill.step_objects() if name in observed or name in demonstrated}
    played = Counter(plan.object_mapping.get(role, role) for role in sizes_of[candidates.index(best)])
    skill.demonstrated_sizes = {name: demonstrated[name] for name in skill.step_objects()
                                if name in demonstrated and played[name] == 1}
    return skill


def _split_roles(step: SkillStep, observed: dict[str, ObjectProperties]) -> SkillStep:
    """A step whose slave and master were both mapped to one observed object, with the slave renamed to
    the part `carve_pair` cuts out of it (added to ``observed``), where the object is the demonstrated
    pair's size (CARVE_MIN_QUALITY); else the step as it was."""
    pair = DemonstratedPair.of_constraint(step.manipulation)
    if pair is None or pair.fit(observed[step.master]) < CARVE_MIN_QUALITY:
        return step
    return replace(step, slave=cut_pair(pair, observed, step.master))


def role_binding(skill: AdaptedSkill, seen: Mapping[str, ObjectProperties],
                 previous: Mapping[str, ObjectProperties] | None = None, instruction: str | None = None
                 ) -> dict[str, str]:
    """{step object: the name perception gave the object that plays it in ``seen``}. Where ``previous``
    (the object that played it at the last look, or where the robot put it down) is given, a step object
    stays with the object of its colour class standing where it stood (`stands_where`), nearest first:
    within one episode an object is where it was left, and sizes do not tell three blocks apart (the
    one set on the plate, half hidden by the next, measures otherwise). The rest are matched one to one
    by name and size (the geometric reasoner's role match), as the plan was, and by the look
    ``instruction`` (this scene's; default the planned one) asks for (`AdaptedSkill.asked_in`), with the
    sizes it makes the step objects' (`AdaptedSkill.reference_sizes`), or by their demonstrated sizes
    where those fit better (an unseen scene scales each object by itself: the scene the plan was made
    on is one draw, and a distractor a little bigger than the blocks fits a block planned big better
    than a block drawn small does). A step object matching nothing is left out. Instance names never
    take the first path."""
    candidates = [name for name in seen if name != SUPPORT_LABEL]
    sizes = {name: size_profile(props.extents) for name, props in seen.items()}
    roles = skill.step_objects()
    staying = sorted(((_centre_distance(seen[name], before), role, name)
                      for role, before in (previous or {}).items() if role in roles
                      for name in candidates
                      if same_colour_class(before.label, name) and stands_where(seen[name], before)))
    binding: dict[str, str] = {}
    for _, role, name in staying:
        if role not in binding and name not in binding.values():
            binding[role] = name
    matched = match_roles([role for role in roles if role not in binding],
                          [name for name in candidates if name not in binding.values()],
                          skill.reference_sizes(instruction), sizes, asked=skill.asked_in(instruction),
                          also_sizes=skill.demonstrated_sizes)
    binding.update({role: name for role, (name, _) in matched.items()})
    return binding


def _centre_distance(a: ObjectProperties, b: ObjectProperties) -> float:
    return float(np.linalg.norm(np.asarray(a.T_world_object)[:3, 3] - np.asarray(b.T_world_object)[:3, 3]))


def stands_where(now: ObjectProperties, before: ObjectProperties) -> bool:
    """Whether ``now`` stands where ``before`` did: their centres closer than half the larger object's
    longest side (the two boxes overlap, whatever part of the object each view showed)."""
    reach = 0.5 * max(float(np.max(now.extents)), float(np.max(before.extents)))
    return _centre_distance(now, before) < reach


COVER_MARGIN_M = 0.01     # a box this much bigger each way holds a centre it almost holds (a block on a tower)


def covered_where_left(binding: Mapping[str, str], seen: Mapping[str, ObjectProperties],
                       previous: Mapping[str, ObjectProperties]) -> dict[str, ObjectProperties]:
    """{step object: where it was left (``previous``)} for each step object not bound to an object standing
    there (`stands_where`) while another object seen now holds that spot in its box: the object is there,
    hidden in another's pixels (a block set on a tower on a plate of another colour, which the segmenter
    then shows as one object with the plate). Objects do not move by themselves; a role bound elsewhere
    would take a distractor for a block already placed."""
    out = {}
    for role, before in previous.items():
        name = binding.get(role)
        if name in seen and stands_where(seen[name], before):
            continue
        centre = np.asarray(before.T_world_object)[:3, 3]
        for other, props in seen.items():
            if other == SUPPORT_LABEL:
                continue
            local = (centre - np.asarray(props.T_world_object)[:3, 3]) @ np.asarray(props.T_world_object)[:3, :3]
            if np.all(np.abs(local) <= np.asarray(props.extents) / 2 + COVER_MARGIN_M):
                out[role] = before
                break
    return out


def bind_objects(skill: AdaptedSkill, seen: Mapping[str, ObjectProperties],
                 binding: dict[str, str] | None = None) -> dict[str, ObjectProperties]:
    """``seen`` renamed by ``binding`` (default: role_binding) so the skill's step objects name the objects
    that play them in this view, where perception may name them otherwise (pixel names follow the look).
    Other objects keep their names unless a step object is so called; an unbound step object stays
    absent, so its step reports it not visible."""
    binding = role_binding(skill, seen) if binding is None else binding
    bound = {role: replace(seen[name], label=role) for role, name in binding.items()}
    players = set(binding.values())
    for name, props in seen.items():
        if name not in players:
            label = name if name not in bound else f"{name} (unbound)"
            bound[label] = props if label == name else replace(props, label=label)
    return bound


CARVE_MIN_QUALITY = 0.6   # an object cut in two must be the demonstrated pair's size this well ...
CARVE_MARGIN = 0.3        # ... and, at a look, beat the pair's binding by this much (sum of two qualities)
PAIR_SCALE = 1.35         # the most a pair seen as one object is scaled from its demonstrated size


@dataclass(frozen=True)
class DemonstratedPair:
    """Where a step's slave stood in its master's frame when the motion began, as demonstrated (means
    over the demos): the master's box, the slave's box about ``slave_start``, and the box around both."""

    master_extents: np.ndarray
    slave_extents: np.ndarray
    slave_start: np.ndarray        # (3,) slave centre in the master frame
    slave_yaw: float               # slave yaw in the master frame
    union_lo: np.ndarray
    union_hi: np.ndarray

    @classmethod
    def of(cls, demos: list, round_slave: bool = False) -> "DemonstratedPair | None":
        """From a manipulation constraint's demos (ManipulationDemo); None without any. A round slave
        (``round_slave``) reaches as far whatever its yaw: its box turned by that yaw would reach
        past its rim at the corners, and make the pair look wider than any view of it."""
        if not demos:
            return None
        first = np.array([np.asarray(d.keypoints, float)[0] for d in demos])
        master = np.mean([d.master_extents for d in demos], axis=0)
        slave = np.mean([d.slave_extents for d in demos], axis=0)
        start = first[:, :3].mean(axis=0)
        turns = Rotation.from_quat(first[:, 3:7]).as_matrix()
        yaw = float(np.angle(np.exp(1j * np.arctan2(turns[:, 1, 0], turns[:, 0, 0])).mean()))
        half = slave / 2 if round_slave else np.abs(yaw_matrix(yaw)[:3, :3]) @ (slave / 2)
        return cls(master, slave, start, yaw, np.minimum(-master / 2, start - half),
                   np.maximum(master / 2, start + half))

    @classmethod
    def of_constraint(cls, record: ManipulationConstraintRecord) -> "DemonstratedPair | None":
        """From a manipulation constraint, its slave round where perception's name for it says so."""
        return cls.of(record.demos, round_slave=_named_round(record.slave))

    @property
    def union_extents(self) -> np.ndarray:
        return self.union_hi - self.union_lo

    def fit(self, whole: ObjectProperties) -> float:
        """How well an object is the box around both (`size_match`), once the box is scaled to the
        object's size by up to PAIR_SCALE either way: an unseen scene rescales an object (a target
        ball on its post 0.8..1.3) and `carve_pair` scales the pair to the whole anyway, so what must
        agree is the proportions, and the size only roughly."""
        demonstrated = np.log(np.maximum(size_profile(self.union_extents), 1e-3))
        seen = np.log(np.maximum(size_profile(whole.extents), 1e-3))
        scale = float(np.clip(np.mean(seen - demonstrated), -np.log(PAIR_SCALE), np.log(PAIR_SCALE)))
        return size_match(np.exp(demonstrated + scale), np.exp(seen))


ROUND_SHAPES = ("disc", "cylinder")


def _named_round(label: str) -> bool:
    """Whether the pixel segmenter named ``label`` by a round footprint ("gray_cylinder"); a recording's
    instance names ("lid") say nothing of the shape."""
    look = look_name_parts(label)
    return look is not None and look[1] in ROUND_SHAPES


def carve_pair(pair: DemonstratedPair, whole: ObjectProperties, part_label: str, cloud: np.ndarray | None = None
               ) -> tuple[ObjectProperties, ObjectProperties]:
    """(master, slave) boxes inside ``whole``, an object perception saw as one where the demonstrations
    had two: the pair as demonstrated, its boxes scaled to ``whole``'s size (one scale) and placed
    where they stood in the pair's box, stretched to ``whole``'s box axis by axis (turned a quarter
    first where that fits the pair's footprint better).

    A box is the same box turned half round, and a frame that faces +x at the robot puts a pair's ends
    either way round (a pan's handle to the left or the right of its lid). With the whole's points
    (``cloud``), the slave goes to the end where more of them fill its box."""
    whole = oriented_as_demonstrated(whole, pair.union_extents)
    stretch = np.maximum(whole.extents, 1e-3) / np.maximum(pair.union_extents, 1e-3)
    scale = float(np.exp(np.mean(np.log(stretch))))
    centre = (pair.union_lo + pair.union_hi) / 2
    slave_extents = pair.slave_extents * scale

    # the boxes keep their proportions (one scale), their places keep theirs in the whole's box (per
    # axis): a view shows an object's height and width in other proportions than the demonstration's
    # did (a target's foot seen whole, its ball's top where the whole ends)
    def placed(T_whole: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        T_master = T_whole @ yaw_matrix(0.0, -centre * stretch)
        return T_master, T_master @ yaw_matrix(pair.slave_yaw, pair.slave_start * stretch)

    T_whole = np.asarray(whole.T_world_object, float)
    T_master, T_slave = placed(T_whole)
    if cloud is not None and len(cloud):
        turned = placed(T_whole @ yaw_matrix(np.pi))
        if points_in_box(cloud, turned[1], slave_extents) > points_in_box(cloud, T_slave, slave_extents):
            T_master, T_slave = turned
    master = replace(whole, T_world_object=T_master, extents=pair.master_extents * scale)
    slave = replace(whole, label=part_label, T_world_object=T_slave, extents=slave_extents)
    return master, slave


END_KEEP_FRACTIONS = np.arange(0.5, 0.96, 0.05)   # how much of a whole an end cut keeps, along one box axis
# over a whole the pair fits, an end is cut from where its slave box holds this many times the points
END_FILL_RATIO = 2.0


def pair_sized_end(pair: DemonstratedPair, whole: ObjectProperties, cloud: np.ndarray | None
                   ) -> tuple[ObjectProperties, np.ndarray, float] | None:
    """(box, points, fit) of the end of ``whole`` the pair is to be cut from, or None to cut it from the
    whole (`carve_pair`).

    A segmenter that parts by colour sees a toilet's tank, bowl and seat of one colour as one object,
    where the demonstrations saw the tank apart: the pair is then one end of the object. The end is
    cut off square along one of the object's box axes, keeping END_KEEP_FRACTIONS of its points'
    span (1st to 99th percentile) from either side; the one the pair fits best (`DemonstratedPair.fit`)
    is taken where it fits at least CARVE_MIN_QUALITY and either the whole does not, or the whole does
    (the scale the pair may take lets a toilet with its tank pass) but the slave cut from it stands
    where the view has little of it: the end's slave box holds END_FILL_RATIO times the points."""
    if cloud is None or len(cloud) < 2 * MIN_POINTS:
        return None
    cloud = np.asarray(cloud, float)
    T = np.asarray(whole.T_world_object, float)
    local = (cloud - T[:3, 3]) @ T[:3, :3]
    best = None
    for axis in (0, 1):
        low, high = np.percentile(local[:, axis], [1, 99])
        for keep in END_KEEP_FRACTIONS:
            for kept in (local[:, axis] <= low + keep * (high - low), local[:, axis] >= high - keep * (high - low)):
                if np.count_nonzero(kept) < MIN_POINTS:
                    continue
                end = estimate_properties(whole.label, cloud[kept])
                quality = pair.fit(end)
                if best is None or quality > best[2]:
                    best = (end, cloud[kept], quality)
    if best is None or best[2] < CARVE_MIN_QUALITY:
        return None
    if pair.fit(whole) < CARVE_MIN_QUALITY:
        return best

    def slave_points(box: ObjectProperties, points: np.ndarray) -> int:
        slave = carve_pair(pair, box, whole.label, points)[1]
        return points_in_box(cloud, slave.T_world_object, slave.extents)

    return best if slave_points(best[0], best[1]) >= END_FILL_RATIO * slave_points(whole, cloud) else None


def points_in_box(points: np.ndarray, T_world_box: np.ndarray, extents: np.ndarray) -> int:
    """How many of ``points`` (world, (n, 3)) lie in the box at ``T_world_box`` of ``extents``."""
    local = (np.asarray(points, float) - T_world_box[:3, 3]) @ T_world_box[:3, :3]
    return int(np.count_nonzero(np.all(np.abs(local) <= np.asarray(extents) / 2, axis=1)))


def cut_pair(pair: DemonstratedPair, objects: dict[str, ObjectProperties], whole: str,
             cloud: np.ndarray | None = None) -> str:
    """Cut the pair out of ``objects[whole]`` (in place: the master keeps the name, the slave is added
    as a part named after it; ``cloud``: the whole's points, see carve_pair); the part's name."""
    part = f"{whole}{PART_SUFFIX}"
    objects[whole], objects[part] = carve_pair(pair, objects[whole], part, cloud)
    return part


JOIN_TOUCH_M = 0.025      # pieces of one object seen apart lie this near (a pan's handle beyond a depth step)
JOIN_TOUCH_POINTS = 3


def join_pieces(start: str, names: list[str], clouds: Mapping[str, np.ndarray]) -> list[str]:
    """The ``names`` that touch ``start``'s points or, in turn, those of a name joined (at least
    JOIN_TOUCH_POINTS within JOIN_TOUCH_M), in the order joined."""
    joined, points = [], np.asarray(clouds[start], float)
    while True:
        tree = cKDTree(points)
        near = [name for name in names if name not in joined and name in clouds and len(clouds[name])
                and np.count_nonzero(tree.query(clouds[name], k=1)[0] < JOIN_TOUCH_M) >= JOIN_TOUCH_POINTS]
        if not near:
            return joined
        joined += near
        points = np.concatenate([points, *(clouds[name] for name in near)])


def _rejoined_pair(pair: DemonstratedPair, master: str, start: str, objects: Mapping[str, ObjectProperties],
                   bound: set[str], clouds: Mapping[str, np.ndarray], start_is_part: bool
                   ) -> tuple[ObjectProperties, ObjectProperties, str] | None:
    """(master, slave) cut out of ``start`` joined with the unbound objects that touch it (`carve_pair`),
    and the largest piece of the whole (``start`` among them unless it is the part), where the union
    fits ``pair`` (CARVE_MIN_QUALITY); else None."""
    free = [name for name in objects if name not in bound and name != SUPPORT_LABEL]
    joined = join_pieces(start, free, clouds)
    if not joined:
        return None
    points = np.concatenate([clouds[start], *(clouds[name] for name in joined)])
    union = estimate_properties(master, points)
    if pair.fit(union) < CARVE_MIN_QUALITY:
        return None
    pieces = joined if start_is_part else [start, *joined]
    return *carve_pair(pair, union, f"{master}{PART_SUFFIX}", points), max(pieces, key=lambda name: len(clouds[name]))


def carve_demonstrated_parts(skill: "AdaptedSkill", seen: Mapping[str, ObjectProperties], binding: dict[str, str],
                             clouds: Mapping[str, np.ndarray] | None = None
                             ) -> tuple[dict[str, ObjectProperties], dict[str, str], dict[str, str]]:
    """``seen`` and ``binding`` with a step's slave and master carved out of one object where that
    explains the view better than the binding does: (objects, binding, {part: the object it was cut from}).

    A segmenter that parts by colour sees a door and its frame of one colour, a button's cap and base,
    a ball and its post, as one object; the plan then has two roles and one candidate. The demos say
    where the slave stood in the master when the motion began, so the pair's box is known: an object
    of that box's size, while the step's roles are bound to objects of the wrong sizes (or to none), is
    cut into the two as demonstrated (`carve_pair`). Only a step the plan already cut (its slave is a
    part, `_split_roles`) or one with a role nothing in view plays is cut: a drawer seen half hidden
    by the arm still is the drawer. And the carve must beat the binding's size fit by CARVE_MARGIN,
    which parts seen apart at their demonstrated sizes leave it no room to do. ``clouds``: the seen
    objects' points, which say which end of the object the slave is at (carve_pair), and, of an
    object bigger than the pair, which end of it is the pair (`pair_sized_end`: a toilet's bowl and
    seat, its tank of their colour), the end it is then cut from.

    A pair the plan cut out of one object (a lid and its pan of one colour) may be seen apart in another
    scene, one of the two bound and the other played by nothing: the bound one is then joined with the
    unbound objects that touch it (`join_pieces`) and the union cut as demonstrated, where it fits the
    pair (CARVE_MIN_QUALITY). A part seen (the lid) stays as seen and gets the master cut from the
    union; a whole seen in pieces (a target's post, its ball above a gap) gets both cut from it.
    ``carved`` then maps each new object to the largest piece of the union.
    """
    objects, binding, carved = dict(seen), dict(binding), {}
    for step in skill.steps:
        slave, master = step.slave, step.master
        if not (slave.endswith(PART_SUFFIX) or slave not in binding or master not in binding):
            continue
        pair = DemonstratedPair.of_constraint(step.manipulation) if SUPPORT_LABEL not in (slave, master) else None
        if pair is None:
            continue
        current = sum(size_match(size_profile(extents), size_profile(objects[binding[role]].extents))
                      for role, extents in ((slave, pair.slave_extents), (master, pair.master_extents))
                      if role in binding and binding[role] in objects)
        others = {name for role, name in binding.items() if role not in (slave, master)}
        fits, ends = {}, {}
        for name, props in objects.items():
            if name == SUPPORT_LABEL or name in others or name in carved.values() or name in carved:
                continue
            end = pair_sized_end(pair, props, (clouds or {}).get(name))
            if end is not None:
                ends[name] = end[:2]
            fits[name] = pair.fit(props) if end is None else end[2]
        whole = max(fits, key=fits.get) if fits else None
        if whole is None or fits[whole] < CARVE_MIN_QUALITY or 2 * fits[whole] < current + CARVE_MARGIN:
            if slave.endswith(PART_SUFFIX) and (slave in binding) != (master in binding) and clouds:
                rejoined = _rejoined_pair(pair, master, binding.get(slave, binding.get(master)), objects,
                                          set(binding.values()), clouds, start_is_part=slave in binding)
                if rejoined is not None:
                    # the part seen is the part; a whole seen in pieces is the whole, and the part is cut from it
                    whole_master, whole_part, piece = rejoined
                    for role, props in ((master, whole_master), (slave, whole_part)):
                        if role == master or role not in binding:
                            name = f"{role} (joined)"
                            objects[name], binding[role], carved[name] = props, name, piece
            continue
        cloud = (clouds or {}).get(whole)
        if whole in ends:                       # the pair is one end of it: cut from that end
            objects[whole], cloud = ends[whole]
        part = cut_pair(pair, objects, whole, cloud)
        binding = {role: name for role, name in binding.items() if name not in (whole, part)}
        binding.update({master: whole, slave: part})
        carved[part] = whole
    return objects, binding, carved


# a quarter turn must explain the extents clearly better (log ratio sum) before a frame is turned
QUARTER_TURN_MARGIN = float(np.log(1.5))


def oriented_as_demonstrated(props: ObjectProperties, demonstrated_extents,
                             facing_point=(0.0, 0.0, 0.0)) -> ObjectProperties:
    """``props`` with its frame turned a quarter about z when that makes its horizontal extents match the
    demonstrated object's (x long where the demonstration's x was long).

    Perception's frame puts +x on the box axis facing the robot; an elongated object turned past 45 degrees
    from where it was demonstrated gets its other axis as x, and a grasp region or a trajectory learned
    in the demonstration's frame would land across the object. Of the two quarter turns, the one whose +x
    faces the robot more is taken, as perception's convention would have it."""
    have, want = np.maximum(np.asarray(props.extents, float)[:2], 1e-3), np.maximum(
        np.asarray(demonstrated_extents, float)[:2], 1e-3)
    same = float(np.abs(np.log(have / want)).sum())
    swapped = float(np.abs(np.log(have[::-1] / want)).sum())
    if swapped >= same - QUARTER_TURN_MARGIN:
        return props
    T = np.asarray(props.T_world_object, float)
    to_facing = np.asarray(facing_point, float)[:2] - T[:2, 3]
    turns = [T @ yaw_matrix(sign * np.pi / 2) for sign in (1.0, -1.0)]
    turned = max(turns, key=lambda M: float(M[:2, 0] @ to_facing))
    extents = np.asarray(props.extents, float)[[1, 0, 2]]
    return replace(props, T_world_object=turned, extents=extents)


def step_objects_oriented(step: SkillStep, seen: Mapping[str, ObjectProperties]) -> dict[str, ObjectProperties]:
    """``seen`` with the step's slave and master turned as their demonstrations were (oriented_as_demonstrated):
    the slave as the objects the grasp was learned on, the master as the motion's demonstrations."""
    from vlmimic_pipeline.adaptation.iterative import demonstrated_extents

    out = dict(seen)
    demos = step.manipulation.demos
    wanted = {step.slave: demonstrated_extents(step.grasp) if step.grasp.demos else None,
              step.master: np.mean([d.master_extents for d in demos], axis=0) if demos else None}
    for name, extents in wanted.items():
        if name in out and name != SUPPORT_LABEL and extents is not None:
            out[name] = oriented_as_demonstrated(out[name], extents)
    return out
