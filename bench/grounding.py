"""Benchmark: grounding stages on one recorded demonstration, against decoding alone.

    .venv/bin/python bench/grounding.py [VIDEO.mcap] [--repeat N]

Prints seconds per stage (best of N) and each stage's cost as a multiple of decoding the video,
the floor every stage pays. Without VIDEO it records a fresh `open_drawer` demo first.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from timing import best_of  # noqa: E402  (bench/ is on sys.path when a script runs)




def main() -> None:
    from vlmimic_pipeline.grounding.interactions import InteractionConfig, extract_interactions
    from vlmimic_pipeline.grounding.keyframes import KeyframeConfig, select_keyframes
    from vlmimic_pipeline.grounding.observation import PerceptionConfig, observe_video
    from vlmimic_pipeline.grounding.segments import SegmentConfig, parse_segments
    from vlmimic_pipeline.grounding.subtasks import recognize_subtasks
    from vlmimic_pipeline.io.mcap_video import DemoVideo
    from vlmimic_pipeline.reasoning.protocol import make_reasoner

    parser = argparse.ArgumentParser()
    parser.add_argument("video", nargs="?")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    if args.video is None:
        from vlmimic_pipeline.sim.recorder import record

        args.video = str(record("open_drawer", "seen", 1, Path(tempfile.mkdtemp()) / "bench.mcap").path)
    video = DemoVideo(args.video)
    reasoner = make_reasoner("geometric")
    decode, _ = best_of(args.repeat, lambda: sum(1 for _ in video.frames()))
    figures = {"decode (baseline)": decode}
    figures["keyframes"], _ = best_of(args.repeat, lambda: select_keyframes(video, KeyframeConfig()))
    figures["observe (segment + back-project)"], observation = best_of(
        args.repeat, lambda: observe_video(video, PerceptionConfig()))
    figures["segments (distances, markers)"], segments = best_of(
        args.repeat, lambda: parse_segments(observation, SegmentConfig()))
    figures["subtasks"], subtasks = best_of(args.repeat, lambda: recognize_subtasks(observation, segments.kept, reasoner))
    figures["interactions (ICP tracks)"], _ = best_of(
        args.repeat, lambda: extract_interactions(observation, subtasks, InteractionConfig()))
    print(f"{Path(args.video).name}: {len(video)} frames {video.info.width}x{video.info.height}, best of {args.repeat}")
    for stage, seconds in figures.items():
        print(f"  {stage:36s} {seconds:7.3f} s  {seconds / decode:6.1f} x decode  {len(video) / seconds:8.1f} frames/s")


if __name__ == "__main__":
    main()
