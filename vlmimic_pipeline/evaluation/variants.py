"""Named evaluation variants (the method, its ablations, baselines) as typed, registered configs.

A variant that changes what is learned (the paper's Table 4 (a) constraint representation, (b) grasp
grouping, (c) number of videos) relearns the knowledge bank from the grounded videos the default bank
was built on, inside its own evaluation: the default's cached artifacts are never touched.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel

from vlmimic_pipeline.skills.constraints import LearningConfig

FAMILIES = ("method", "constraints", "grasp grouping", "videos", "baseline", "comparison", "adapter iterations",
            "failure rounds")


class Variant(BaseModel):
    name: str
    description: str
    family: Literal["method", "constraints", "grasp grouping", "videos", "baseline", "comparison",
                    "adapter iterations", "failure rounds"] = "method"
    reasoner: str = "geometric"
    grasp_samples: int = 12
    grasp_grouping: Literal["reasoner", "dbscan", "value"] | None = None
    representation: Literal["hierarchical", "geometric_only", "semantic_only"] | None = None
    videos_per_task: int | None = None
    baseline: str | None = None        # a registered baseline (evaluation/baselines.py) instead of the method
    adapt_iterations: int | None = None     # Table 4: comparison rounds per step (None: the episode default)
    failure_rounds: int | None = None       # Table 4: failure-reasoning retries (None: the episode default)
    comparison: Literal["both", "keypoint", "visual"] | None = None   # Table 4 (d) (None: the episode default)

    @property
    def relearns(self) -> bool:
        return any(v is not None for v in (self.grasp_grouping, self.representation, self.videos_per_task))

    def learning(self, base: LearningConfig | None = None) -> LearningConfig:
        """The learning config of this variant: ``base`` with this variant's choices."""
        changes = {k: v for k, v in (("grasp_grouping", self.grasp_grouping),
                                     ("representation", self.representation)) if v is not None}
        return (base or LearningConfig()).model_copy(update=changes)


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
register_variant(Variant(name="constraints_geometric_only", family="constraints", representation="geometric_only",
                         description="Table 4 (a): trajectory code only, no semantic constraint"))
register_variant(Variant(name="constraints_semantic_only", family="constraints", representation="semantic_only",
                         description="Table 4 (a): semantic constraint only, the family's default parameters"))
register_variant(Variant(name="grouping_dbscan", family="grasp grouping", grasp_grouping="dbscan",
                         description="Table 4 (b): grasps grouped by DBSCAN instead of by the reasoner"))
register_variant(Variant(name="grouping_value", family="grasp grouping", grasp_grouping="value",
                         description="Table 4 (b): one region over all grasps (direct value prediction)"))
for _name, _text in {"open_loop_replay": "baseline: open-loop replay of one demonstration in the object frame",
                     "behaviour_cloning": "baseline: MLP policy from 100 state-only demos (obs-act; simulator state)",
                     "code_as_policies": "baseline: hand-written primitive programs per task, nothing learned"}.items():
    register_variant(Variant(name=_name, family="baseline", baseline=_name, reasoner="none", description=_text))
for _count in (1, 3, 5, 7, 9, 11):
    register_variant(Variant(name=f"videos_{_count}", family="videos", videos_per_task=_count,
                             description=f"Table 4 (c): the bank learned from the first {_count} video(s) per task"))


def report_labels() -> dict:
    """The keyword arguments `build_report` takes to group tasks and variants (horizon, family, videos)."""
    from vlmimic_pipeline.sim.tasks import TASKS

    return {"horizons": {task_id: cls.horizon for task_id, cls in TASKS.items()},
            "families": {v.name: v.family for v in VARIANTS.values()},
            "descriptions": {v.name: v.description for v in VARIANTS.values()},
            "videos_per_variant": {v.name: v.videos_per_task for v in VARIANTS.values() if v.videos_per_task},
            "iterations_per_variant": {v.name: v.adapt_iterations for v in VARIANTS.values()
                                       if v.adapt_iterations is not None},
            "rounds_per_variant": {v.name: v.failure_rounds for v in VARIANTS.values() if v.failure_rounds is not None}}


# Table 4 (e), (f): the adapter's iterative comparison rounds and failure-reasoning rounds; nothing is
# relearned, the episode runs with the changed count.
for _count in range(6):
    register_variant(Variant(name=f"adapt_iterations_{_count}", family="adapter iterations", adapt_iterations=_count,
                             description=f"Table 4: {_count} iterative-comparison round(s) per step"))
    register_variant(Variant(name=f"failure_rounds_{_count}", family="failure rounds", failure_rounds=_count,
                             description=f"Table 4: up to {_count} failure-reasoning retry round(s) per step"))

# Table 4 (d): what the adapter's manipulation comparison looks at; nothing is relearned.
for _comparison, _text in {"both": "the 3-D keypoints and the two rendered views, converged only when both agree",
                           "keypoint": "the 3-D keypoints as numbers only, no picture",
                           "visual": "the two rendered views only (positions as drawn, at pixel resolution)"}.items():
    register_variant(Variant(name=f"comparison_{_comparison}", family="comparison", comparison=_comparison,
                             description=f"Table 4 (d): comparison on {_text}"))
