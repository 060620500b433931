"""Benchmark: frames per second of each grounding stage, pixel perception against privileged.

    .venv/bin/python bench/perception.py VIDEO.mcap [--hand-pose gripper_icp] [--repeat N]

Prints seconds and frames/s per stage for two perception configs: privileged (recorded instance
masks and /hand/pose) and pixels (the "pixels" segmenter with the chosen hand tracker). Run it
pinned to one core (``taskset -c 0``) to read figures against the one-core target.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from timing import best_of  # noqa: E402


def main() -> None:
    from vlmimic_pipeline.grounding.observation import PerceptionConfig
    from vlmimic_pipeline.grounding.pipeline import ground
    from vlmimic_pipeline.io.mcap_video import DemoVideo
    from vlmimic_pipeline.reasoning.protocol import make_reasoner

    parser = argparse.ArgumentParser()
    parser.add_argument("video")
    parser.add_argument("--hand-pose", default="gripper_icp")
    parser.add_argument("--repeat", type=int, default=1)
    args = parser.parse_args()
    video = DemoVideo(args.video)
    reasoner = make_reasoner("geometric")
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    print(f"{Path(args.video).name}: {len(video)} frames {video.info.width}x{video.info.height}, "
          f"{cores} core(s) available, best of {args.repeat}")
    for name, config in (("privileged", PerceptionConfig()),
                         ("pixels", PerceptionConfig(segmenter="pixels", hand_pose=args.hand_pose))):
        total, result = best_of(args.repeat, lambda: ground(video, config, reasoner))
        print(f"  {name} ({config.segmenter} + {config.hand_pose}): {total:.2f} s in all")
        for stage, seconds in result.timings_s.items():
            frames = len(video)
            print(f"    {stage:18s} {seconds:7.3f} s  {frames / max(seconds, 1e-9):8.1f} frames/s")


if __name__ == "__main__":
    main()
