"""Named evaluation variants (ablations and baselines) as typed, registered configs."""

from __future__ import annotations

from pydantic import BaseModel


class Variant(BaseModel):
    name: str
    description: str
    reasoner: str = "geometric"
    grasp_samples: int = 12


VARIANTS: dict[str, Variant] = {}


def register_variant(variant: Variant) -> Variant:
    if variant.name in VARIANTS:
        raise ValueError(f"variant {variant.name!r} is already registered")
    VARIANTS[variant.name] = variant
    return variant


def get_variant(name: str) -> Variant:
    if name not in VARIANTS:
        raise ValueError(f"unknown variant {name!r}; known: {', '.join(sorted(VARIANTS))}")
    return VARIANTS[name]


register_variant(Variant(name="default", description="the full method with the offline geometric reasoner"))
