"""The grounding stages of one video in sequence, without Dagster (the CLI's `ground`, benchmarks).

The assets run the same library calls one stage at a time, with their artifacts cached between.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import pandas as pd

from vlmimic_pipeline.grounding.interactions import InteractionConfig, InteractionsResult, extract_interactions
from vlmimic_pipeline.grounding.keyframes import KeyframeConfig, select_keyframes
from vlmimic_pipeline.grounding.observation import PerceptionConfig, VideoObservation, observe_video
from vlmimic_pipeline.grounding.segments import SegmentConfig, parse_segments
from vlmimic_pipeline.grounding.subtasks import recognize_subtasks
from vlmimic_pipeline.grounding.task import recognize_task


@dataclass
class Grounding:
    keyframes: pd.DataFrame
    task: object                    # TaskRecognition result (answer, detections)
    observation: VideoObservation
    segments: object                # SegmentsResult (segments, distances, kept)
    subtasks: pd.DataFrame
    interactions: InteractionsResult
    timings_s: dict[str, float] = field(default_factory=dict)


def ground(video, perception: PerceptionConfig, reasoner,
           progress: Callable[[str, float], None] | None = None) -> Grounding:
    """Keyframes, task recognition, segments, subtasks and interactions of a `DemoVideo`."""
    timings: dict[str, float] = {}
    started = time.perf_counter()

    def lap(stage: str) -> None:
        nonlocal started
        timings[stage] = round(time.perf_counter() - started, 3)
        started = time.perf_counter()
        if progress:
            progress(stage, timings[stage])

    keyframes = select_keyframes(video, KeyframeConfig())
    lap("keyframes")
    observation = observe_video(video, perception)
    lap("observe")            # segmentation and hand tracking of every frame, shared by the stages after
    task = recognize_task(video, keyframes, perception, reasoner, observation)
    lap("task_recognition")
    segments = parse_segments(observation, SegmentConfig())
    lap("video_segments")
    subtasks = recognize_subtasks(observation, segments.kept, reasoner)
    lap("subtasks")
    interactions = extract_interactions(observation, subtasks, InteractionConfig())
    lap("interactions")
    return Grounding(keyframes, task, observation, segments, subtasks, interactions, timings)


def video_knowledge_of(grounding: Grounding, key: str):
    """What a grounded video contributes to the knowledge bank (without its image descriptors)."""
    from vlmimic_pipeline.io.records import interactions_table
    from vlmimic_pipeline.skills.bank import VideoKnowledge
    from vlmimic_pipeline.skills.constraints import grasp_demos, manipulation_demos

    table = interactions_table(grounding.interactions)
    steps = grounding.subtasks[["description", "phase", "master", "slave"]].to_dict("records")
    return VideoKnowledge(key, grounding.task.answer.instruction, steps,
                          grasp_demos(table, grounding.subtasks, key), manipulation_demos(table, key))
