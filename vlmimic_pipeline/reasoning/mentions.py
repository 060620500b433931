"""The objects an instruction mentions, in order, and what it says of their look.

"put the purple block on the plate" mentions a purple box-shaped thing, then a disc: an unseen scene
recolours the objects its demonstrations showed, and says so in its instruction. A demonstrated
instruction in look names ("put the red_box on the blue_disc") mentions its roles in the same order,
so the k-th object one mentions plays the k-th role the other does (`asked_roles`). This is the
offline reasoner's reading of an instruction by its words; it knows no object by what it is.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass

from vlmimic_pipeline.perception.pixel_segmentation import COLOURS, NEUTRAL, SHAPES, SYNONYMS, look_name_parts

ARTICLES = ("the", "a", "an")
# words that end a noun phrase: prepositions, conjunctions and the pronouns that replace one
PHRASE_ENDS = {"on", "in", "into", "onto", "from", "off", "to", "of", "and", "with", "beside", "then", "up",
               "it", "them", "out", "under", "over", "next", "at", "by", "inside", "behind"}
COLOUR_SYNONYMS = {"grey": "gray", "violet": "purple", "magenta": "pink"}
# hue neighbours on the colour wheel (and brown/tan beside their orange/yellow): a colour the light
# shifts into the next band is still half the colour asked for
HUE_RING = ("red", "orange", "yellow", "green", "cyan", "blue", "purple", "pink")
NEIGHBOURS = {("brown", "orange"), ("brown", "tan"), ("tan", "orange"), ("tan", "yellow")}


@dataclass(frozen=True)
class Mention:
    """An object an instruction mentions: its colour word and the shape its noun names, where it says."""

    words: str                  # the phrase ("purple block", "red_box")
    colour: str | None          # one of COLOURS
    shape: str | None           # one of SHAPES (nouns through SYNONYMS: "block" -> "box")


def _shape_of(noun: str) -> str | None:
    for word in (noun, noun[:-1] if noun.endswith("s") else noun):     # "blocks" names box-shaped things too
        shape = SYNONYMS.get(word, word)
        if shape in SHAPES:
            return shape
    return None


def mentions(text: str) -> list[Mention]:
    """The noun phrases after an article that name a colour or a shape, in order: "the first block" ->
    (None, "box"), "the red_box" -> ("red", "box"); "the beads" or "the toilet seat" tell neither and are
    left out. A phrase runs to the next article, preposition, conjunction or punctuation mark."""
    out: list[Mention] = []
    phrase: list[str] | None = None

    def close() -> None:
        mention = _mention(phrase) if phrase else None
        if mention is not None and (mention.colour or mention.shape):
            out.append(mention)

    for token in re.findall(r"[a-z0-9_]+|[,.;:]", text.lower()):
        if token in ARTICLES:
            close()
            phrase = []
        elif phrase is not None and (token in PHRASE_ENDS or not token[0].isalnum()):
            close()
            phrase = None
        elif phrase is not None:
            phrase.append(token)
    close()
    return out


def _mention(words: list[str]) -> Mention:
    looks = [look_name_parts(word) for word in words]
    look = next((parts for parts in looks if parts), None)
    if look is not None:
        return Mention(" ".join(words), *look)
    colour = next((COLOUR_SYNONYMS.get(w, w) for w in words if COLOUR_SYNONYMS.get(w, w) in COLOURS), None)
    return Mention(" ".join(words), colour, _shape_of(words[-1]))


def asked_roles(instruction: str, demonstrated: Iterable[str]) -> dict[str, int]:
    """{role: index into mentions(instruction)}: the roles a demonstrated instruction names by their look
    name, matched by order with the objects ``instruction`` mentions, from the first demonstrated
    instruction that mentions as many objects (any other tells nothing by order). {} if none does."""
    count = len(mentions(instruction))
    for text in demonstrated:
        said = mentions(text)
        if count and len(said) == count:
            return {m.words: i for i, m in enumerate(said) if look_name_parts(m.words)}
    return {}


def colour_likeness(asked: str, seen: str) -> float:
    """1 for the colour asked, 1/2 for a neighbour the light may shift it into (the next hue band; any
    neutral for a neutral: white, gray and black are shades of one surface), else 0."""
    if asked == seen:
        return 1.0
    if asked in NEUTRAL and seen in NEUTRAL:
        return 0.5
    if asked in HUE_RING and seen in HUE_RING:
        gap = abs(HUE_RING.index(asked) - HUE_RING.index(seen))
        return 0.5 if min(gap, len(HUE_RING) - gap) == 1 else 0.0
    return 0.5 if (asked, seen) in NEIGHBOURS or (seen, asked) in NEIGHBOURS else 0.0

