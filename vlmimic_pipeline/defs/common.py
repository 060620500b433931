"""Shared wiring: the perception resource and the config classes the stage assets take."""

from __future__ import annotations

import dagster as dg

from vlmimic_pipeline.grounding.interactions import InteractionConfig
from vlmimic_pipeline.grounding.keyframes import KeyframeConfig
from vlmimic_pipeline.grounding.observation import PerceptionConfig
from vlmimic_pipeline.grounding.segments import SegmentConfig
from vlmimic_pipeline.skills.constraints import LearningConfig


class PerceptionResource(dg.ConfigurableResource):
    """Perception components for grounding; `instances` + `recorded` use privileged channels."""

    segmenter: str = "instances"
    hand_pose: str = "recorded"
    stride: int = 1

    def config(self) -> PerceptionConfig:
        return PerceptionConfig(segmenter=self.segmenter, hand_pose=self.hand_pose, stride=self.stride)


class KeyframesConfig(dg.Config, KeyframeConfig):
    """Keyframe selection settings."""


class SegmentsConfig(dg.Config, SegmentConfig):
    """ε, γ and the contact debouncing of video parsing."""


class InteractionsConfig(dg.Config, InteractionConfig):
    """Keypoints per trajectory and ICP settings."""


class ConstraintLearningConfig(dg.Config, LearningConfig):
    """Grasp grouping and constraint representation (the paper's Table 4 (a), (b) variants)."""

    def learning(self) -> LearningConfig:
        return LearningConfig(**self.model_dump())
