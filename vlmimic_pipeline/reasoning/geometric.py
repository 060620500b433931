"""The offline `geometric` reasoner: answers every query from its structured numbers alone.

It uses classical rules and geometry (support relations, DBSCAN grouping, parametric trajectory
families). It never looks at images and is not a vision-language model; it also provides the
paper's non-VLM ablation rows.
"""

from __future__ import annotations

import re
from dataclasses import replace

import numpy as np
from pydantic import BaseModel

from vlmimic_pipeline.grounding.support import SUPPORT_LABEL
from vlmimic_pipeline.perception.pixel_segmentation import COLOURS, look_name_parts
from vlmimic_pipeline.perception.segmentation import HAND_LABELS
from vlmimic_pipeline.reasoning import queries as q
from vlmimic_pipeline.reasoning.mentions import Mention, asked_roles, colour_likeness, mentions
from vlmimic_pipeline.reasoning.protocol import register_reasoner
from vlmimic_pipeline.reasoning.render import (
    GRID_VIEWS,
    cell_bounds,
    cell_name,
    parse_cell,
)
from vlmimic_pipeline.skills import families
from vlmimic_pipeline.skills.grasp import dbscan, direction_words

ON_TOLERANCE_M = 0.025       # a supported object's bottom lies this close to its support's top
MOVED_M = 0.03
STOOD_M = 0.01               # a bottom that rose less than this stayed on what it stood on
REACHED_M = 0.03             # the hand's tool point this near an object's box (at a keyframe it is seen on) reached it
PRESSED_M = 0.003            # below this, an object's motion is perception noise
REGION_CONVERGED = 1e-3      # normalised units (and metres for widths): the region stopped changing
ADAPTATION_TOLERANCE_M = 0.01
GRIPPER_MAX_OPENING_M = 0.08


def _box(obj: dict, when: str) -> tuple[np.ndarray, np.ndarray]:
    return np.asarray(obj[f"{when}_min"], float), np.asarray(obj[f"{when}_max"], float)


ON_OVERLAP_SHARE = 0.5       # footprints overlapping by this share of the smaller one's: one object over the other


def _is_on(top: dict, bottom: dict, when: str) -> bool:
    """``top``'s bottom at ``bottom``'s top, and its centre over ``bottom``'s footprint, or the two footprints
    overlapping by ON_OVERLAP_SHARE of the smaller: a block in a tower shows only what the blocks on it
    leave in view, so its box is a sliver of its top's footprint, off to one side."""
    tmin, tmax = _box(top, when)
    bmin, bmax = _box(bottom, when)
    centre = (tmin[:2] + tmax[:2]) / 2
    over = np.all(centre >= bmin[:2]) and np.all(centre <= bmax[:2])
    if not over:
        overlap = np.prod(np.maximum(np.minimum(tmax[:2], bmax[:2]) - np.maximum(tmin[:2], bmin[:2]), 0.0))
        smaller = min(np.prod(np.maximum(tmax[:2] - tmin[:2], 1e-6)), np.prod(np.maximum(bmax[:2] - bmin[:2], 1e-6)))
        over = overlap >= ON_OVERLAP_SHARE * smaller
    return bool(over and abs(tmin[2] - bmax[2]) <= ON_TOLERANCE_M and tmax[2] > bmax[2])


def _box_gap(a: dict, b: dict, when: str) -> float:
    """Distance between two axis-aligned boxes (0 when they touch or overlap)."""
    amin, amax = _box(a, when)
    bmin, bmax = _box(b, when)
    return float(np.linalg.norm(np.maximum(0.0, np.maximum(amin - bmax, bmin - amax))))


BLOCK_HEIGHT_SHARE = 0.5     # a block stands at least this share of its short side tall; a plate or a board does not


def _is_block(obj: dict, when: str) -> bool:
    low, high = _box(obj, when)
    extents = high - low
    return bool(extents[2] >= BLOCK_HEIGHT_SHARE * min(extents[0], extents[1]))


def _is_over(obj: dict, below: dict) -> bool:
    """At its peak, ``obj``'s box overlaps ``below``'s footprint (first seen) and is above its top."""
    omin, omax = np.asarray(obj["peak_min"], float), np.asarray(obj["peak_max"], float)
    bmin, bmax = _box(below, "first")
    overlap = np.all(omin[:2] <= bmax[:2]) and np.all(bmin[:2] <= omax[:2])
    return bool(overlap and omin[2] >= bmax[2] - ON_TOLERANCE_M)


# what is in a thing takes under this share of its box (as first seen): a block is in no block
INSIDE_VOLUME_SHARE = 0.5


def _is_inside(inner: dict, outer: dict, when: str) -> bool:
    """Inner's box touches outer's (PRESSED_M apart at most: seen boxes leave millimetres between a door and
    the body it closes), its centre lies within outer's box grown by the tolerance, and it is much the
    smaller (INSIDE_VOLUME_SHARE)."""
    imin, imax = _box(inner, when)
    omin, omax = _box(outer, when)
    centre = (imin + imax) / 2
    within = np.all(centre >= omin - ON_TOLERANCE_M) and np.all(centre <= omax + ON_TOLERANCE_M)
    # sizes as first seen, before any of it went out of view behind the other (or in it)
    smaller = _volume(inner, "first") < INSIDE_VOLUME_SHARE * _volume(outer, "first")
    return bool(within and smaller and _box_gap(inner, outer, when) <= PRESSED_M)


def _as_last_seen_by(a: dict, b: dict) -> dict:
    """``b`` with its last box where it was when ``a`` was last seen (`task_numbers`' ``others_at_last``):
    a block last seen in an open drawer is in the drawer as it was then, however it was pushed in after."""
    then = a.get("others_at_last", {}).get(b["label"])
    return b if then is None else {**b, "last_min": then["min"], "last_max": then["max"]}


CARRIER_MOTION_SHARE = 0.5  # a container that travelled this share of what it holds moved along with it


def _moved_along(inner: dict, outer: dict) -> bool:
    """Whether ``outer`` travelled (first to last centre, ``moved_m``) at least CARRIER_MOTION_SHARE as far
    as ``inner``: pixels see a toy's coloured parts as objects, and one part's box ends up holding
    another's; what a thing is put in stays where it was (a drawer opened and shut, a microwave's body
    under its door)."""
    return float(outer["moved_m"]) >= CARRIER_MOTION_SHARE * max(float(inner["moved_m"]), PRESSED_M)


def _relations(objects: list[dict], when: str) -> dict[str, list[str]]:
    """Each object's relations ("on X", "in X") on the first keyframe, or at its last sighting; "in"s by
    what holds it most closely (a block in a drawer is in the cabinet's box too), and at the last sighting
    the containers that moved along with it (`_moved_along`) after the rest, the largest of them first."""
    out = {o["label"]: [] for o in objects}
    carried: set[tuple[str, str]] = set()
    for a in objects:
        for b in objects:
            if a is b:
                continue
            if when == "last":
                b = _as_last_seen_by(a, b)
            if _is_on(a, b, when):
                out[a["label"]].append(f"on {b['label']}")
            elif _is_inside(a, b, when):
                out[a["label"]].append(f"in {b['label']}")
                if when == "last" and _moved_along(a, b):
                    carried.add((a["label"], b["label"]))
    volume = {o["label"]: _volume(o, when) for o in objects}

    def order(label: str, relation: str) -> tuple[int, float]:
        kind, other = relation.split(" ", 1)
        if kind != "in":
            return -1, 0.0
        return ((1, -volume.get(other, 0.0)) if (label, other) in carried else (0, volume.get(other, 0.0)))

    for label, relations in out.items():
        relations.sort(key=lambda r: order(label, r))
    return out


def _volume(obj: dict, when: str) -> float:
    low, high = _box(obj, when)
    return float(np.prod(np.maximum(high - low, 0.0)))


def _tower(main: dict, objects: list[dict], last: dict[str, list[str]], moved) -> tuple[list[str], str | None]:
    """The blocks that were ``moved`` and left one on another with ``main`` among them, bottom first, and
    what the bottom one stands on (None: nothing seen; ``last``: `_relations` at the last sightings)."""
    under = {label: next((r[3:] for r in relations if r.startswith("on ")), None) for label, relations in last.items()}
    movers = {o["label"] for o in objects if moved(o) and _is_block(o, "last")}
    if main["label"] not in movers:
        return [main["label"]], under.get(main["label"])
    tower = [main["label"]]
    while under.get(tower[0]) in movers and under[tower[0]] not in tower:
        tower.insert(0, under[tower[0]])
    while above := sorted(label for label in movers if under.get(label) == tower[-1] and label not in tower):
        tower.append(above[0])
    return tower, under.get(tower[0])


def _listing(labels: list[str]) -> str:
    """"the a", "the a and the b", "the a, the b and the c"."""
    named = [f"the {label}" for label in labels]
    return named[0] if len(named) == 1 else f"{', '.join(named[:-1])} and {named[-1]}"


def _pressed_in_place(o: dict) -> bool:
    """Whether an object's top came down while its footprint stayed within where it stood (PRESSED_M):
    a button under the fingers that press it. Pixels see only the part the fingers leave in view, so
    its box's centre shifts sideways with them; an object pushed aside leaves its first footprint."""
    first_min, first_max = np.asarray(o["first_min"], float), np.asarray(o["first_max"], float)

    def pressed(when: str) -> bool:
        low, high = np.asarray(o[f"{when}_min"], float), np.asarray(o[f"{when}_max"], float)
        inside = np.all(low[:2] >= first_min[:2] - PRESSED_M) and np.all(high[:2] <= first_max[:2] + PRESSED_M)
        return bool(inside and first_max[2] - high[2] >= PRESSED_M)

    # at its peak, or at the end (the peak keyframe may be one where the fingers hid a side of it)
    return any(pressed(when) for when in ("peak", "last") if f"{when}_max" in o)


PLAN_OBJECT_WEIGHT = 1.0      # how much a candidate task's objects being in view counts against text similarity
PLAN_COVERAGE_WEIGHT = 0.25   # ... and how much using the objects in view does
PLAN_ACTION_WEIGHT = 0.3      # ... and how much its demonstrated actions being the ones the instruction asks for
# What an instruction's verbs ask for, in the words this reasoner writes a demonstrated task's instruction and
# step descriptions with (a drawer pulled out is opened, one pushed in closed): pixel names follow colours,
# so "open the drawer" shares no noun with "open the tan_panel", but it shares the action (an object
# touched and barely moved is written "nudged": what reaching it does)
ACTION_WORDS = {"put": "put", "place": "put", "set": "put", "stack": "stack", "pick": "lift", "lift": "lift",
                "raise": "lift", "open": "open", "pull": "open", "swing": "open", "close": "close",
                "shut": "close", "push": "close", "press": "press", "pour": "pour", "take": "take_off",
                "remove": "take_off", "turn": "turn", "reach": "touch", "touch": "touch", "nudge": "touch"}
SIZE_SCALE = 0.35             # rms log size ratio at which two objects' sizes count as e^-1 alike
LOOK_COLOUR_WEIGHT = 0.05     # a shared colour only breaks ties between look-named objects (colours change)
INSTRUCTED_COLOUR_WEIGHT = 1.0  # ... but the colour an instruction asks for outweighs any size change (unseen scales +-25 %)
LOOK_SHAPE_FLOOR = 0.6        # the share of a look-named match its size earns with another shape word
MIN_ROLE_QUALITY = 0.2        # below this an object does not play a role at all


def actions_of(text: str) -> set[str]:
    """The actions (ACTION_WORDS) a sentence's words name."""
    return {ACTION_WORDS[word] for word in re.findall(r"[a-z]+", text.lower()) if word in ACTION_WORDS}


# task recognition's words for a part swung up about an edge of what it lay on and left standing there
HINGED_LID_OPENED = "open the {part} of the {support}"
_HINGED_LID_OPENED = re.compile(HINGED_LID_OPENED.format(part=r"\S+", support=r"\S+"))


def shown_actions(text: str) -> set[str]:
    """The actions a recognised instruction or step shows: `actions_of`, and a lift where a hinged lid
    was opened, since it swung up ("lift the toilet seat" asks for what "open the green_box of the
    gray_bar" shows). Only what was shown reads so: an instruction that says "open" asks for no lift."""
    return actions_of(text) | ({"lift"} if _HINGED_LID_OPENED.fullmatch(text.strip().lower()) else set())


def size_profile(extents) -> list[float]:
    """[long, short] horizontal extents and height: an object's size whatever its yaw."""
    x, y, z = (float(v) for v in extents)
    return [round(max(x, y), 4), round(min(x, y), 4), round(z, 4)]


def size_match(a, b) -> float:
    """1 for equal sizes, falling off with the rms log ratio of the two size profiles."""
    ratio = np.log(np.maximum(np.asarray(a, float), 1e-3) / np.maximum(np.asarray(b, float), 1e-3))
    return float(np.exp(-np.sqrt(np.mean(ratio ** 2)) / SIZE_SCALE))


PART_SUFFIX = " part"     # a slave cut out of an object is named after it: "blue_panel part"


def _look(name: str) -> tuple[str, str] | None:
    """(colour, shape) of a look-named object (`look_name_parts`); a part cut out of one looks like it."""
    return look_name_parts(name.removesuffix(PART_SUFFIX))


def _name_match(role: str, name: str, across_scenes: bool = False) -> float:
    """Names of a recording's instances count whole (1) or by a shared word (1/2). Names made from the
    pixels' look ("red_box") count by their shape word: an unseen scene changes colours, so a shared
    colour only breaks ties (LOOK_COLOUR_WEIGHT). So do instance names of one kind in two colours
    ("red_block", "yellow_block") ``across_scenes`` (roles named in a demonstration, objects in another
    scene, which may recolour them); within one scene's naming an object keeps its own name."""
    role_look, name_look = _look(role), _look(name)
    if role_look and name_look:
        return _same(role_look[1], name_look[1]) + LOOK_COLOUR_WEIGHT * _same(role_look[0], name_look[0])
    if role == name:
        return 1.0
    kind = _kind_of_coloured(role)
    if across_scenes and kind is not None and kind == _kind_of_coloured(name):
        return 1.0 - LOOK_COLOUR_WEIGHT
    return 0.5 if set(role.split("_")) & set(name.split("_")) else 0.0


def _kind_of_coloured(name: str) -> str | None:
    """What a "<colour>_<kind>" instance name names apart from its colour ("block" of "red_block")."""
    colour, _, kind = name.partition("_")
    return kind if kind and colour in COLOURS else None


def _same(a: str, b: str) -> float:
    return 1.0 if a == b else 0.0


def role_quality(role: str, name: str, role_size=None, name_size=None, across_scenes: bool = False,
                 asked: Mention | None = None) -> float:
    """How well scene object ``name`` plays ``role``: by name alone, or, with both size profiles known,
    by name and size. An instance name counts twice as much as the size (a recording's names are the
    objects' own, so the one so named plays the role whatever its size); between look-based names the
    size decides and the shape word only weighs it (looks change between scenes, sizes transfer: an
    object of another size is not the role's, whatever it looks like). ``asked``: what the instruction
    says of the object that plays the role: its colour counts (INSTRUCTED_COLOUR_WEIGHT) where the
    demonstrated colour only broke ties, and its noun's shape counts as the demonstrated one does."""
    role_look, name_look = _look(role), _look(name)
    if role_size is None or name_size is None:
        if role_look and name_look and asked is not None:
            return _look_match(role_look, name_look, asked, 1.0)
        return _name_match(role, name, across_scenes)
    size = size_match(role_size, name_size)
    if role_look and name_look:
        return _look_match(role_look, name_look, asked, size)
    return (2 * _name_match(role, name, across_scenes) + size) / 3


def _look_match(role_look: tuple[str, str], name_look: tuple[str, str], asked: Mention | None,
                size: float) -> float:
    # the demonstrated shape or the one the instruction's noun names (a drawer a cabinet's box holds is
    # "in the drawer": the noun may name another part than the role's)
    shape = max(_same(role_look[1], name_look[1]), _same(asked.shape, name_look[1]) if asked else 0.0)
    quality = size * (LOOK_SHAPE_FLOOR + (1.0 - LOOK_SHAPE_FLOOR) * shape)
    if asked is not None and asked.colour:
        return quality + INSTRUCTED_COLOUR_WEIGHT * colour_likeness(asked.colour, name_look[0])
    return quality + LOOK_COLOUR_WEIGHT * _same(role_look[0], name_look[0])


def match_roles(roles: list[str], scene: list[str], role_sizes: dict | None = None,
                scene_sizes: dict | None = None, across_scenes: bool = False,
                asked: dict[str, Mention] | None = None, also_sizes: dict | None = None
                ) -> dict[str, tuple[str, float]]:
    """Each role to a distinct scene object, best matches first (greedy): {role: (object, quality)}.
    ``role_sizes`` / ``scene_sizes`` (size_profile by name) add size to the match where known;
    ``across_scenes``: see `_name_match`; ``asked``: what the instruction says of a role's object
    (`role_quality`); ``also_sizes``: another size a sized role is known at, the better fit counting."""
    role_sizes, scene_sizes, asked, also_sizes = role_sizes or {}, scene_sizes or {}, asked or {}, also_sizes or {}
    pairs = []
    for i, role in enumerate(roles):
        for name in scene:
            sized = role in role_sizes and name in scene_sizes
            known = [role_sizes.get(role), also_sizes[role]] if sized and role in also_sizes else [role_sizes.get(role)]
            quality = max(role_quality(role, name, size, scene_sizes.get(name), across_scenes, asked.get(role))
                          for size in known)
            if quality > 0 and (not sized or quality >= MIN_ROLE_QUALITY):
                pairs.append((quality, i, role, name))
    out, taken = {}, set()
    for quality, _, role, name in sorted(pairs, key=lambda pair: (-pair[0], pair[1], pair[3])):
        if role not in out and name not in taken:
            out[role] = (name, quality)
            taken.add(name)
    return out


PAIR_MARGIN = 0.3             # seeing two roles in one object must fit this much better (sum of qualities)


def match_roles_or_pairs(roles: list[str], scene: list[str], role_sizes: dict | None, scene_sizes: dict | None,
                         pairs=(), across_scenes: bool = False, asked: dict[str, Mention] | None = None
                         ) -> dict[str, tuple[str, float]]:
    """`match_roles`, or, where it fits the scene clearly better (PAIR_MARGIN), the match in which one
    scene object plays both roles of a pair ``[slave, master, size_profile of the two together]``: a
    segmenter that parts by colour sees a door and its frame of one colour as one object, of the
    pair's size. Both roles then map to that object (the planner cuts the slave out of it). The
    colours ``asked`` for pick the objects once that is decided, not the decision: the pair's match
    drops a role, and with it the colour bonus that role would earn."""
    asked = asked or {}
    colourless = {role: replace(mention, colour=None) for role, mention in asked.items()}

    def together(pair, asked_now) -> dict[str, tuple[str, float]] | None:
        slave, master, size = pair
        matched = match_roles([r for r in roles if r != slave], scene, {**role_sizes, master: size},
                              scene_sizes, across_scenes, asked_now)
        if master not in matched:
            return None
        # the object is both roles as one, a look neither role had apart (a lid on its pan is a disc,
        # the demos saw a cylinder on a panel): between look names its size says how well it is the
        # pair, its shape word not (an instance name still counts as in role_quality)
        name, quality = matched[master]
        if name in scene_sizes and look_name_parts(master) and look_name_parts(name):
            quality = max(quality, size_match(size, scene_sizes[name]))
        matched[slave] = matched[master] = (name, quality)
        return matched

    plain = match_roles(roles, scene, role_sizes, scene_sizes, across_scenes, colourless)
    best_total = sum(q for _, q in plain.values())
    chosen = None
    for pair in pairs:
        slave, master, _ = pair
        # an instruction that mentions the two apart means two objects
        if slave not in roles or master not in roles or not role_sizes or {slave, master} <= set(asked):
            continue
        matched = together(pair, colourless)
        total = -np.inf if matched is None else sum(q for _, q in matched.values())
        if total > best_total + PAIR_MARGIN:
            chosen, best_total = pair, total
    if chosen is not None:
        # (with the colours, another role may take the master's object: then no pair after all)
        return together(chosen, asked) or match_roles(roles, scene, role_sizes, scene_sizes, across_scenes, asked)
    # no colour asked: the match made to decide is the answer (the common case, at every look)
    return plain if colourless == asked else match_roles(roles, scene, role_sizes, scene_sizes, across_scenes, asked)


@register_reasoner("geometric")
class GeometricReasoner:
    is_vlm = False

    def __init__(self, grasp_eps: float = 0.6):
        self.grasp_eps = grasp_eps

    def answer(self, query: q.Query) -> BaseModel:
        handler = getattr(self, "_" + type(query).__name__.lower(), None)
        if handler is None:
            raise NotImplementedError(f"the geometric reasoner does not answer {type(query).__name__}")
        answer = query.Answer.model_validate(handler(query))
        query.check(answer)           # its own answers must hold to the query's numbers too
        return answer

    # --- TaskRecognition: which object moved, and where did it end up? ---------------------------
    def _taskrecognition(self, query: q.TaskRecognition) -> dict:
        """The object that moved most (at its peak, so one taken away and put back counts), named with
        what it was on or in at the start and end: tasks that move the same kind of object (a lid off a
        saucepan, a box's hinged lid) then get instructions of their own, so the bank keeps them apart."""
        objects = query.numbers["objects"]
        first = _relations(objects, "first")
        last = _relations(objects, "last")
        answer_objects = [{"name": o["label"], "relations": first[o["label"]]} for o in objects]

        def peak(o: dict) -> float:
            return float(o.get("peak_moved_m", o["moved_m"]))

        moved = sorted(objects, key=lambda o: -peak(o))
        reached = min((o for o in objects if o.get("hand_nearest_m", np.inf) <= REACHED_M),
                      key=lambda o: o["hand_nearest_m"], default=None)
        if not moved or peak(moved[0]) < PRESSED_M:
            # nothing moved: where the hand went is what was done
            instruction = f"reach the {reached['label']}" if reached else "no object was moved"
            return {"instruction": instruction, "objects": answer_objects}
        main = moved[0]
        if peak(main) < MOVED_M:
            # short strokes only: one whose top came down in place (a button) is what was done; a box beside
            # it shifts as far when the hand hides a part of it (the base the button stands on)
            main = next((o for o in moved if peak(o) >= PRESSED_M and _pressed_in_place(o)), main)
        label = main["label"]
        if peak(main) < MOVED_M:
            # a short stroke, mostly downwards, is a press (a button); anything else a nudge
            down = -float(main.get("peak_dz_m", 0.0)) >= 0.5 * peak(main) or _pressed_in_place(main)
            # anything else barely moved where the hand came to an object: reaching it (the stroke's
            # object where the hand is not known)
            instruction = (f"press the {label}" if down else f"reach the {reached['label']}" if reached
                           else f"nudge the {label}")
            return {"instruction": instruction, "objects": answer_objects}

        def targets(relations: list[str], kind: str) -> list[str]:
            return [r.split(" ", 1)[1] for r in relations if r.startswith(kind + " ")]

        on_first, on_last = targets(first[label], "on"), targets(last[label], "on")
        in_first, in_last = targets(first[label], "in"), targets(last[label], "in")
        by_label = {o["label"]: o for o in objects}
        tower, base = _tower(main, objects, last, lambda o: peak(o) >= MOVED_M)
        if len(tower) > 1:
            # moved blocks left one on another: a tower, built on what its bottom block stands on
            instruction = (f"stack {_listing(tower)} on the {base}" if base
                           else f"stack {_listing(tower[1:])} on the {tower[0]}")
        elif on_last and on_last[0] not in on_first:
            # onto a thing that is itself a block (not a plate or a board) is stacking
            stacked = _is_block(main, "last") and _is_block(_as_last_seen_by(main, by_label[on_last[0]]), "last")
            instruction = f"{'stack' if stacked else 'put'} the {label} on the {on_last[0]}"
        elif in_last and in_last[0] not in in_first:
            instruction = f"put the {label} in the {in_last[0]}"
        elif in_first:
            c = (np.asarray(by_label[in_first[0]]["first_min"]) + np.asarray(by_label[in_first[0]]["first_max"])) / 2
            away = (np.linalg.norm(np.asarray(main["last_centre"]) - c)
                    > np.linalg.norm(np.asarray(main["first_centre"]) - c))
            instruction = f"{'open' if away else 'close'} the {label}"
        elif on_first and on_first[0] not in on_last:
            # a hinged lid stays up at the top of what it lay on; one taken off comes down beside it
            support_top = float(by_label[on_first[0]]["first_max"][2])
            still_up = float(main["last_min"][2]) >= support_top - ON_TOLERANCE_M
            instruction = (HINGED_LID_OPENED.format(part=label, support=on_first[0]) if still_up
                           else f"take the {label} off the {on_first[0]}")
        elif main["moved_m"] < MOVED_M and len(objects) > 1:
            centre = np.asarray(main.get("peak_centre", main["last_centre"]), float)
            nearest = min((o for o in objects if o is not main),
                          key=lambda o: float(np.linalg.norm(np.asarray(o["first_centre"], float) - centre)))
            # held over the other's top and brought back: what it held went into the other (a pour)
            poured = "peak_min" in main and _is_over(main, nearest)
            instruction = (f"pour from the {label} into the {nearest['label']}" if poured
                           else f"bring the {label} to the {nearest['label']} and back")
        elif main["last_centre"][2] - main["first_centre"][2] >= MOVED_M:
            # up with its bottom where it stood: a part of it swung up (a lid of its colour, seen as one
            # object with its box), not the whole picked up
            stayed = abs(float(main["last_min"][2]) - float(main["first_min"][2])) <= STOOD_M
            instruction = f"{'open' if stayed else 'pick up'} the {label}"
        else:
            instruction = f"move the {label}"
        return {"instruction": instruction, "objects": answer_objects}

    # --- SubtaskRecognition: grasp phase, then manipulation phase ---------------------------------
    def _subtaskrecognition(self, query: q.SubtaskRecognition) -> dict:
        n = query.numbers
        slave = query.slave
        master = min(n["end_distances"], key=n["end_distances"].get)
        family = families.classify_motion(families.MotionFeatures(**{
            k: tuple(v) if k == "displacement" else v for k, v in n["motion"].items()}))
        verbs = {"lift_carry_place": f"put the {slave} on the {master}",
                 "prismatic": f"pull the {slave} out of the {master}"
                 if n["moved_away_from_master"] else f"push the {slave} into the {master}",
                 "revolute": f"swing the {slave} open about its hinge on the {master}",
                 "screw": f"turn the {slave} about its axis on the {master}",
                 "tilt_pour": f"pour the {slave} into the {master}",
                 "tilt_pour_back": f"pour from the {slave} into the {master}",
                 "press": f"press the {master} with the {slave}",
                 "approach_retreat": f"bring the {slave} to the {master} and back"}
        if master == SUPPORT_LABEL and family == "prismatic" and n["moved_away_from_master"]:
            verbs["prismatic"] = f"lift the {slave} off the {master}"
        if (master != SUPPORT_LABEL and n["moved_away_from_master"]
                and n["end_distances"][master] > ON_TOLERANCE_M / 2):
            # carried away from the master and left apart from it: taken off it, not put on it
            verbs["lift_carry_place"] = f"take the {slave} off the {master} and put it down beside it"
        verb = verbs.get(family, f"move the {slave} relative to the {master}")
        # a touch (the fingers never closed on the slave) is learned apart from a grasp of the same object
        approach = "touch" if n.get("touch") else "grasp"
        return {"subtasks": [
            {"description": f"{approach} the {slave}", "phase": "grasp", "master": slave, "slave": n["hand"]},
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
        # fitted on the demonstrations that show the family: one whose tracking lost the motion (a pour
        # sampled past its peak tilt) would drag the parameters towards another family's
        parameters = families.fit_family(family, [d for d, vote in zip(demos, votes) if vote == family])
        return {"semantic": families.describe(family, parameters, query.slave, query.master),
                "family": family, "parameters": parameters,
                "code": families.trajectory_code(family, parameters)}

    # --- HighLevelPlan: the most similar demonstrated task whose objects are in the scene -----------
    def _highlevelplan(self, query: q.HighLevelPlan) -> dict:
        """The candidate scoring highest on text similarity plus how well its object roles match the
        scene's objects one to one (role_quality: by name, and by size where the numbers carry both the
        candidate's ``role_sizes`` and the scene's ``scene_sizes``; weighted by PLAN_OBJECT_WEIGHT) plus
        the fraction of the scene's objects it uses (PLAN_COVERAGE_WEIGHT) plus the share of the actions
        the instruction asks for that the candidate's recognised instructions and steps show
        (PLAN_ACTION_WEIGHT, `shown_actions`): an instruction alone does not tell "open the box" from "open
        the door", nor one block on a plate from a tower of three blocks on it; the objects in view do.
        Where look names share no noun with the instruction, its verbs still tell a drawer opened from
        blocks stacked. Roles are then mapped by that match."""
        candidates = query.numbers["candidates"]
        scene = [s for s in query.scene_objects if s != SUPPORT_LABEL]
        scene_sizes = query.numbers.get("scene_sizes", {})

        def roles_of(candidate) -> list[str]:
            return [r for r in candidate.get("objects", []) if r not in (*HAND_LABELS, SUPPORT_LABEL)]

        said = mentions(query.instruction)

        def matched_roles(candidate, colours: bool = True) -> dict[str, tuple[str, float]]:
            asked = {role: said[i] if colours else replace(said[i], colour=None)
                     for role, i in asked_roles(query.instruction, candidate.get("instructions", ())).items()}
            return match_roles_or_pairs(roles_of(candidate), scene, candidate.get("role_sizes"), scene_sizes,
                                        candidate.get("role_pairs", ()), across_scenes=True, asked=asked)

        asked = actions_of(query.instruction)

        def score(candidate) -> float:
            # the colours an instruction asks for say which objects play the roles, not which task to
            # plan with: scored with them, a task of one role would gain the whole bonus, one of two half
            roles = roles_of(candidate)
            matched = matched_roles(candidate, colours=False)
            fit = sum(quality for _, quality in matched.values()) / len(roles) if roles else 0.0
            coverage = len({name for name, _ in matched.values()}) / len(scene) if scene else 0.0
            shown = set().union(*map(shown_actions, [candidate.get("task", ""), *candidate.get("instructions", ()),
                                                  *(step["description"] for step in candidate["steps"])]))
            done = len(asked & shown) / len(asked) if asked else 0.0
            return (candidate["similarity"] + PLAN_OBJECT_WEIGHT * fit + PLAN_COVERAGE_WEIGHT * coverage
                    + PLAN_ACTION_WEIGHT * done)

        best = max(candidates, key=score)
        matched = matched_roles(best)
        mapping = {}
        taken = {name for name, _ in matched.values()}
        role_sizes = best.get("role_sizes") or {}
        for role in best["objects"]:
            # the demonstrator's hand becomes the robot's gripper; the support is wherever the slave stands
            if role in HAND_LABELS or role == SUPPORT_LABEL:
                mapping[role] = role
            elif role in matched:
                mapping[role] = matched[role][0]
            else:
                # a role nothing plays well enough goes to an object left over, by the words their names
                # share, then size: one another role has would put two roles on one object while the
                # scene offers others
                words = set(role.split("_"))
                left = [name for name in scene if name not in taken] or scene
                ranked = sorted(left, key=lambda name: (
                    -len(words & set(name.split("_"))),
                    -role_quality(role, name, role_sizes.get(role), scene_sizes.get(name), across_scenes=True)))
                mapping[role] = ranked[0] if ranked else role
                taken.add(mapping[role])
        steps = [{**step, "master": mapping.get(step["master"], step["master"]),
                  "slave": mapping.get(step["slave"], step["slave"])} for step in best["steps"]]
        return {"steps": steps, "object_mapping": mapping}

    # --- GraspAdaptation: two-view grid cells bound the region; depth and width follow the new size -
    def _graspadaptation(self, query: q.GraspAdaptation) -> dict:
        """Cells holding the demonstrated contacts, kept where both views agree (they share the x
        column), bound the normalised position box across the approach; along the approach the
        fingers keep their demonstrated depth in metres (not clipped to the cells, which were hit at
        the demonstrated object's proportions), and the opening scales with the object across the fingers.
        Converged when the box and widths no longer change."""
        n = query.numbers
        grid = (int(n["grid"][0]), int(n["grid"][1]))
        region = n["region"]
        new_extents = np.asarray(n["new_extents"], float)
        old_extents = np.asarray(n.get("region_extents", new_extents), float)
        selected, consistent = _two_view_cells(n["cell_hits"], grid)
        cells_low, cells_high = _cells_box(selected, grid)
        low, high = np.asarray(region["position_low"], float), np.asarray(region["position_high"], float)
        approach = np.asarray(region["approach"], float)
        low, high = _keep_depth(low, high, approach, old_extents / 2, new_extents / 2)
        new_low, new_high = np.clip(low, cells_low, cells_high), np.clip(high, cells_low, cells_high)
        disjoint = new_low > new_high          # the region lies outside the chosen cells on that axis
        new_low[disjoint] = np.clip(cells_low, -1, 1)[disjoint]
        new_high[disjoint] = np.clip(cells_high, -1, 1)[disjoint]
        # the cells were hit at the demonstration's normalised depth; on an object of another size the
        # metric depth just kept is what counts along the approach, so the cells bound only the face
        depth_axis = int(np.argmax(np.abs(approach)))
        new_low[depth_axis], new_high[depth_axis] = low[depth_axis], high[depth_axis]
        closing = np.abs(np.asarray(region["closing_axis"], float))
        width_scale = float(closing @ new_extents) / max(float(closing @ old_extents), 1e-9)
        widths = np.array([region["width_low"], region["width_high"]]) * width_scale
        adapted = {**region, "position_low": new_low.round(4).tolist(), "position_high": new_high.round(4).tolist(),
                   "width_low": round(float(widths[0]), 4), "width_high": round(float(widths[1]), 4)}
        before = np.concatenate([region["position_low"], region["position_high"],
                                 [region["width_low"], region["width_high"]]])
        after = np.concatenate([adapted["position_low"], adapted["position_high"],
                                [adapted["width_low"], adapted["width_high"]]])
        words = [f"grasp the {query.object} {direction_words(approach)} within cells "
                 + " and ".join(f"{', '.join(cells)} ({view})" for view, cells in selected.items()),
                 f"fingers opening {widths[0] * 100:.1f} to {widths[1] * 100:.1f} cm"]
        if not consistent:
            words.append("the two views disagree on the contact column, so all hit cells are kept")
        if widths[1] > GRIPPER_MAX_OPENING_M:
            words.append(f"the object may be wider than the gripper's {GRIPPER_MAX_OPENING_M * 100:.0f} cm opening")
        return {"selected_cells": selected, "region": adapted, "semantic": "; ".join(words),
                "converged": bool(np.allclose(before, after, atol=REGION_CONVERGED))}

    # --- ManipulationAdaptation: move the parameters by the measured discrepancy ------------------
    def _manipulationadaptation(self, query: q.ManipulationAdaptation) -> dict:
        """Measure the adapted trajectory as the family sees it (end point and clearance normalised by
        the master's extents, lift; or direction and travel ratio; or offsets from the start) against
        the demonstration, and move the parameters by the difference. Converged below tolerance."""
        n = query.numbers
        family, parameters = n["family"], dict(n["parameters"])
        master, slave = np.asarray(n["master_extents"], float), np.asarray(n["slave_extents"], float)
        demo_master = np.asarray(n.get("demo_master_extents", master), float)
        demo_slave = np.asarray(n.get("demo_slave_extents", slave), float)
        demonstrated, adapted = np.asarray(n["demonstrated"], float), np.asarray(n["adapted"], float)
        update = {"lift_carry_place": _adapt_lift_carry_place, "prismatic": _adapt_prismatic,
                  "keypoint_replay": _adapt_keypoint_replay}.get(family)
        if update is None:
            raise ValueError(f"cannot adapt trajectory family {family!r}")
        discrepancy, updated = update(parameters, demonstrated, adapted, (demo_master, demo_slave), (master, slave))
        converged = discrepancy < float(n.get("tolerance_m", ADAPTATION_TOLERANCE_M))
        if converged:
            updated = parameters
        semantic = families.describe(family, updated, query.slave, query.master)
        return {"parameters": updated, "semantic": semantic, "discrepancy_m": round(discrepancy, 5),
                "converged": bool(converged)}

    # --- FailureReasoning: a rule table from failure patterns to one corrective change -------------
    def _failurereasoning(self, query: q.FailureReasoning) -> dict:
        """Match the executor's failure reason against FAILURE_RULES (first match wins).

        ============================================  ===========================================
        failure reason contains                       change (parameters)
        ============================================  ===========================================
        "not visible"                                 give_up: perception, not the skill, failed
        "trajectory code refused"                     regenerate_code
        "grasp closed on nothing"                     shrink_grasp_region (scale 0.5): fingers missed
        "slipped out of the grasp"                    shrink_grasp_region (scale 0.5): held by an edge
        "no feasible candidate (best fraction f)"     f < 0.2: widen_grasp_region (scale 1.5, cone +10°);
                                                      else raise_lift (+3 cm) for lift_carry_place,
                                                      resample_grasp (2x samples) otherwise
        "trajectory only p% feasible"                 as for a partly feasible candidate above
        "no path to" / "did not reach the pre-grasp"  replan (planning time x2)
        "approach to the grasp failed"                resample_grasp (2x samples)
        "lost track of the trajectory"                replan (planning time x2)
        "success condition is not met"                lift_carry_place: lower_place_height (1 cm);
                                                      prismatic: extend_motion (x1.2); else resample
        anything else                                 resample_grasp
        ============================================  ===========================================
        A change already tried ``REPEAT_LIMIT`` times (``history``) becomes give_up.
        """
        n = query.numbers
        reason = str(n.get("failure_reason", ""))
        for pattern, rule in FAILURE_RULES:
            match = re.search(pattern, reason)
            if match:
                diagnosis, change, parameters = rule(match, n)
                break
        else:
            diagnosis, change, parameters = (f"unrecognised failure {reason!r}; try another grasp",
                                             "resample_grasp", {"samples_factor": 1.0})
        history = list(n.get("history", []))
        if change != "give_up" and history.count(change) >= REPEAT_LIMIT:
            diagnosis += f"; {change} was already tried {history.count(change)} times, so stop"
            change, parameters = "give_up", {}
        step = n.get("failed_step")
        return {"diagnosis": f"{step}: {diagnosis}" if step else diagnosis, "change": change,
                "parameters": parameters}


# ---- grasp adaptation helpers -------------------------------------------------------------------
def _two_view_cells(hits: dict, grid: tuple[int, int]) -> tuple[dict[str, list[str]], bool]:
    """Hit cells per view, keeping those whose x column is hit in both views (when any is)."""
    cells = {view: [parse_cell(c, grid) for c, count in hits.get(view, {}).items() if count > 0]
             for view in GRID_VIEWS}
    common = set.intersection(*({column for _, column in cells[view]} for view in GRID_VIEWS))
    consistent = bool(common)
    kept = {view: sorted(cell_name(r, c) for r, c in found if not consistent or c in common)
            for view, found in cells.items()}
    return kept, consistent


def _cells_box(selected: dict[str, list[str]], grid: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """The normalised box the selected cells span; edge cells are open outwards (contacts may lie
    on or just outside the object's surface)."""
    low, high = np.full(3, -np.inf), np.full(3, np.inf)
    for view, (h, v) in GRID_VIEWS.items():
        if not selected.get(view):
            continue
        bounds = [cell_bounds(c, view, grid) for c in selected[view]]
        for axis, which in ((h, 0), (v, 1)):
            lows, highs = [b[which][0] for b in bounds], [b[which][1] for b in bounds]
            low[axis] = max(low[axis], min(lows) if min(lows) > -1 + 1e-9 else -np.inf)
            high[axis] = min(high[axis], max(highs) if max(highs) < 1 - 1e-9 else np.inf)
    return low, high


def _keep_depth(low, high, approach, old_half, new_half) -> tuple[np.ndarray, np.ndarray]:
    """Bounds along the approach's main axis re-expressed so the fingertips reach as deep (metres)
    past the surface they enter on the new object as on the old one."""
    axis = int(np.argmax(np.abs(approach)))
    entry = -float(np.sign(approach[axis]) or 1.0)      # normalised coordinate of the entered face
    low, high = low.copy(), high.copy()
    mapped = [entry - entry * np.clip((entry - x) * entry * old_half[axis] / new_half[axis], -1.0, 2.0)
              for x in (low[axis], high[axis])]
    low[axis], high[axis] = min(mapped), max(mapped)
    return low, high


# ---- manipulation adaptation helpers ------------------------------------------------------------
def _lift_carry_place_measure(k: np.ndarray, master: np.ndarray, slave: np.ndarray, place_on: str = "top"
                              ) -> np.ndarray:
    """[goal x, goal y] normalised by the master's half extents, place clearance (m) above the place level
    (the master's top, or the support it stands on), lift (m)."""
    return np.array([*(k[-1, :2] / (master[:2] / 2)), families.place_clearance(k[-1], slave, master, place_on),
                     k[:, 2].max() - max(k[0, 2], k[-1, 2])])


def _adapt_lift_carry_place(parameters, demonstrated, adapted, demo_sizes, sizes) -> tuple[float, dict]:
    place_on = parameters.get("place_on", "top")
    delta = (_lift_carry_place_measure(adapted, *sizes, place_on)
             - _lift_carry_place_measure(demonstrated, *demo_sizes, place_on))
    end_m = np.linalg.norm([*(delta[:2] * sizes[0][:2] / 2), delta[2]])
    goal = np.asarray(parameters["goal_xy_normalised"], float) - delta[:2]
    return float(max(end_m, abs(delta[3]))), {
        **parameters,
        "goal_xy_normalised": goal.round(4).tolist(),
        "place_clearance_m": families.clip_place_clearance(parameters["place_clearance_m"] - delta[2], place_on),
        "lift_m": round(float(max(0.0, parameters["lift_m"] - delta[3])), 4)}


def _prismatic_measure(k: np.ndarray, master: np.ndarray) -> tuple[np.ndarray, float]:
    chord = k[-1, :3] - k[0, :3]
    direction = chord / max(np.linalg.norm(chord), 1e-9)
    return direction, float(np.linalg.norm(chord) / max(np.abs(direction) @ master, 1e-9))


def _closes(keypoints: np.ndarray, direction: np.ndarray) -> bool:
    """Whether a straight motion along ``direction`` takes the slave toward its master's centre (a drawer
    pushed in, a button pressed), not away from it (a drawer pulled out, a block lifted off)."""
    start, end = float(keypoints[0, :3] @ direction), float(keypoints[-1, :3] @ direction)
    return start < 0 and abs(end) < abs(start)


def _trailing_face(point: np.ndarray, direction: np.ndarray, master: np.ndarray, slave: np.ndarray) -> float:
    """Where the slave's face behind the motion (a drawer's front, a button's top) lies along
    ``direction`` from the master's centre, as a share of the master's extent along it."""
    return float(point @ direction - (np.abs(direction) @ slave) / 2) / max(float(np.abs(direction) @ master), 1e-9)


def _adapt_prismatic(parameters, demonstrated, adapted, demo_sizes, sizes) -> tuple[float, dict]:
    demo_direction, demo_ratio = _prismatic_measure(demonstrated, demo_sizes[0])
    direction, ratio = _prismatic_measure(adapted, sizes[0])
    extent = float(np.abs(demo_direction) @ sizes[0])
    if _closes(demonstrated, demo_direction):
        # a closing motion ends where its demos left the slave in the master: a drawer shoved part shut
        # before its push travels less, instead of pushing the demonstrated share of the cabinet past shut
        end = _trailing_face(demonstrated[-1, :3], demo_direction, *demo_sizes)
        start = _trailing_face(adapted[0, :3], demo_direction, *sizes)
        demo_ratio = max(0.0, end - start)
    expected = demo_direction * demo_ratio * extent
    discrepancy = float(np.linalg.norm((adapted[-1, :3] - adapted[0, :3]) - expected))
    updated = np.asarray(parameters["direction"], float) + (demo_direction - direction)
    updated /= max(np.linalg.norm(updated), 1e-9)
    distance_ratio = max(0.0, float(parameters["distance_ratio"] + demo_ratio - ratio))
    return discrepancy, {"direction": updated.round(4).tolist(), "distance_ratio": round(distance_ratio, 4)}


def _resample(points: np.ndarray, count: int) -> np.ndarray:
    """``count`` points evenly spaced along a polyline's arc length."""
    at = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    if at[-1] <= 0:
        return np.repeat(points[:1], count, axis=0)
    targets = np.linspace(0.0, at[-1], count)
    return np.stack([np.interp(targets, at, points[:, i]) for i in range(points.shape[1])], axis=1)


def _adapt_keypoint_replay(parameters, demonstrated, adapted, demo_sizes, sizes) -> tuple[float, dict]:
    offsets = np.asarray(parameters["offsets"], float)
    count = len(offsets)
    difference = (_resample(adapted[:, :3] - adapted[0, :3], count)
                  - _resample(demonstrated[:, :3] - demonstrated[0, :3], count))
    return float(np.linalg.norm(difference, axis=1).max()), {"offsets": (offsets - difference).round(4).tolist()}


# ---- failure reasoning rules ----------------------------------------------------------------------
REPEAT_LIMIT = 2


def _partly_feasible(feasible: float, n: dict) -> tuple[str, str, dict]:
    if n.get("family") == "lift_carry_place":
        diagnosis = (f"the carry is only {feasible:.0%} feasible: the slave probably sweeps too low past the "
                     "master or the table")
        return diagnosis, "raise_lift", {"delta_m": 0.03}
    diagnosis = (f"the motion is only {feasible:.0%} feasible from the grasps tried: another grasp gives the arm "
                 "another posture")
    return diagnosis, "resample_grasp", {"samples_factor": 2.0}


def _no_feasible_candidate(match: re.Match, n: dict) -> tuple[str, str, dict]:
    fraction = float(match.group(1))
    if fraction < 0.2:          # the executor scores 0.1 for a reachable pre-grasp whose approach fails
        diagnosis = (f"no sampled grasp could even be approached (best fraction {fraction:.2f}): the region is "
                     "too narrow for this placement")
        return diagnosis, "widen_grasp_region", {"scale": 1.5, "cone_deg": 10.0}
    return _partly_feasible((fraction - 0.2) / 0.8, n)


def _closed_on_nothing(n: dict) -> tuple[str, str, dict]:
    diagnosis = (f"the fingers closed to {float(n.get('gripper_width_m') or 0.0) * 1000:.0f} mm on nothing: the "
                 "sampled grasp missed the object, so sample nearer the region's centre")
    return diagnosis, "shrink_grasp_region", {"scale": 0.5}


def _not_met(match: re.Match, n: dict) -> tuple[str, str, dict]:
    family = n.get("family")
    if family == "lift_carry_place":
        diagnosis = ("the skill ran but the slave did not come to rest where the task needs it: released too "
                     "high, it bounced or tipped")
        return diagnosis, "lower_place_height", {"delta_m": 0.01}
    if family == "prismatic":
        return "the skill ran but the part did not travel far enough", "extend_motion", {"factor": 1.2}
    return "the skill ran but the task's condition is not met", "resample_grasp", {"samples_factor": 1.0}


FAILURE_RULES: list[tuple[str, object]] = [
    (r"not visible", lambda m, n: ("an object of the step was not seen, which no change to the skill fixes",
                                   "give_up", {})),
    (r"trajectory code refused", lambda m, n: ("the sandbox refused the trajectory code", "regenerate_code", {})),
    (r"grasp closed on nothing",
     lambda m, n: _closed_on_nothing(n)),
    (r"slipped out of the grasp",
     lambda m, n: ("slip: the fingers closed on nothing during the carry, so the grasp held the object by an "
                   "edge; grasp nearer the region's centre", "shrink_grasp_region", {"scale": 0.5})),
    (r"no feasible candidate \(best fraction ([0-9.]+)\)", _no_feasible_candidate),
    (r"trajectory only ([0-9.]+)% feasible", lambda m, n: _partly_feasible(float(m.group(1)) / 100, n)),
    (r"no path to|did not reach the pre-grasp",
     lambda m, n: ("the planner found no collision-free path to the pre-grasp", "replan",
                   {"planning_timeout_factor": 2.0})),
    (r"approach to the grasp failed",
     lambda m, n: ("the straight approach to the grasp was blocked", "resample_grasp", {"samples_factor": 2.0})),
    (r"lost track of the trajectory",
     lambda m, n: ("the controller could not follow the planned carry", "replan", {"planning_timeout_factor": 2.0})),
    (r"success condition is not met", _not_met),
]
