"""Benchmark: grounding stages on one recorded demonstration, against decoding alone.

    .venv/bin/python bench/grounding.py [VIDEO.mcap] [--repeat N] [--perception privileged,pixels,gripper_icp]

Prints seconds per stage (best of N) and each stage's cost as a multiple of decoding the video,
the floor every stage pays, for each perception configuration: privileged (recorded masks and
hand pose), pixels (PerceptionConfig(segmenter="pixels", hand_pose="recorded")) and gripper_icp
(segmenter="pixels", hand_pose="gripper_icp"); then seconds per demo end to end
(grounding/pipeline.ground). Without VIDEO it records a 150-frame 320x240 `open_drawer` demo
(30 fps: the task's demonstration lasts 5 s) first. Target: pixel perception (gripper_icp: RGB-D
and intrinsics only) end to end under 10 s on one core. Writes figures to bench/results.json under "grounding".
"""

from __future__ import annotations

import os

# One BLAS thread per process: the figures are per core (and per worker), and OpenBLAS's own
# threads on an already busy machine made small (N, 3) @ (3, 3) products up to 26x slower here.
# Set OPENBLAS_NUM_THREADS yourself to measure otherwise; the value used is recorded.
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

import argparse
import time
from pathlib import Path

from demos import demo
from results import merge
from timing import best_of


def cpu_best_of(repeat: int, fn):
    """(fastest wall s, fastest CPU s of this process, last result): on a shared machine CPU time
    is the steadier figure; both are reported."""
    walls, cpus, result = [], [], None
    for _ in range(repeat):
        wall, cpu = time.perf_counter(), time.process_time()
        result = fn()
        walls.append(time.perf_counter() - wall)
        cpus.append(time.process_time() - cpu)
    return min(walls), min(cpus), result

PERCEPTIONS = {
    "privileged": {"segmenter": "instances", "hand_pose": "recorded"},
    "pixels": {"segmenter": "pixels", "hand_pose": "recorded"},
    "gripper_icp": {"segmenter": "pixels", "hand_pose": "gripper_icp"},
}


def stage_times(video, perception, reasoner, repeat: int) -> dict[str, tuple[float, float]]:
    """(wall s, CPU s) per stage, best of ``repeat``."""
    from vlmimic_pipeline.grounding.interactions import (
        InteractionConfig,
        extract_interactions,
    )
    from vlmimic_pipeline.grounding.keyframes import KeyframeConfig, select_keyframes
    from vlmimic_pipeline.grounding.observation import observe_video
    from vlmimic_pipeline.grounding.segments import SegmentConfig, parse_segments
    from vlmimic_pipeline.grounding.subtasks import recognize_subtasks
    from vlmimic_pipeline.grounding.task import recognize_task

    figures = {}

    def stage(name, fn):
        wall, cpu, result = cpu_best_of(repeat, fn)
        figures[name] = (wall, cpu)
        return result

    keyframes = stage("keyframes", lambda: select_keyframes(video, KeyframeConfig()))
    stage("task_recognition", lambda: recognize_task(video, keyframes, perception, reasoner))
    observation = stage("observe (segment + back-project)", lambda: observe_video(video, perception))
    segments = stage("segments (distances, markers)", lambda: parse_segments(observation, SegmentConfig()))
    subtasks = stage("subtasks", lambda: recognize_subtasks(observation, segments.kept, reasoner))
    stage("interactions (ICP tracks)", lambda: extract_interactions(observation, subtasks, InteractionConfig()))
    return figures


def main() -> None:
    from vlmimic_pipeline.grounding.observation import PerceptionConfig
    from vlmimic_pipeline.grounding.pipeline import ground
    from vlmimic_pipeline.io.mcap_video import DemoVideo
    from vlmimic_pipeline.reasoning.protocol import make_reasoner

    parser = argparse.ArgumentParser()
    parser.add_argument("video", nargs="?")
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--perception", default=",".join(PERCEPTIONS))
    args = parser.parse_args()
    path = Path(args.video) if args.video else demo("open_drawer", 1, fps=30.0)
    video = DemoVideo(path)
    frames = len(video)
    reasoner = make_reasoner("geometric")
    decode, _ = best_of(args.repeat, lambda: sum(1 for _ in video.frames()))
    document = {"video": str(path), "frames": frames, "width": video.info.width, "height": video.info.height,
                "repeat": args.repeat, "blas_threads": os.environ["OPENBLAS_NUM_THREADS"],
                "decode_s": decode, "decode_frames_per_s": frames / decode,
                "target_pixels_end_to_end_s": 10.0}
    print(f"{path.name}: {frames} frames {video.info.width}x{video.info.height}, best of {args.repeat}")
    print(f"  {'decode (baseline)':36s} {decode:7.3f} s  {frames / decode:8.1f} frames/s")
    for name in args.perception.split(","):
        perception = PerceptionConfig(**PERCEPTIONS[name])
        try:
            stages = stage_times(video, perception, reasoner, args.repeat)
            wall, cpu, _ = cpu_best_of(1, lambda perception=perception: ground(video, perception, reasoner))
        except Exception as error:  # noqa: BLE001  a configuration that cannot ground this demo is a finding, not a crash
            document[name] = {"error": f"{type(error).__name__}: {error}", "perception": PERCEPTIONS[name]}
            print(f"[{name}] failed: {document[name]['error']}")
            continue
        document[name] = {"stages": {stage: {"s": w, "cpu_s": c, "frames_per_s": frames / w,
                                             "frames_per_cpu_s": frames / c, "x_decode": w / decode}
                                     for stage, (w, c) in stages.items()},
                          "end_to_end_s": wall, "end_to_end_cpu_s": cpu, "perception": PERCEPTIONS[name]}
        print(f"[{name}] end to end {wall:.2f} s wall, {cpu:.2f} s CPU")
        for stage, (seconds, cpu_s) in stages.items():
            print(f"  {stage:36s} {seconds:7.3f} s ({cpu_s:7.3f} s CPU)  {seconds / decode:6.1f} x decode"
                  f"  {frames / seconds:8.1f} frames/s")
    # issue 10's target is pixel perception: RGB-D only, which is the gripper_icp configuration
    if "gripper_icp" in document:
        document["pixels_meets_target"] = document["gripper_icp"].get("end_to_end_s", float("inf")) < 10.0
        document["pixels_meets_target_cpu"] = document["gripper_icp"].get("end_to_end_cpu_s", float("inf")) < 10.0
    print(f"wrote {merge('grounding', document)}")


if __name__ == "__main__":
    main()
