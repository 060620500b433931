"""Frames per second of the human-hand tracker's parts on the shared real video (not a test).

Detection is MediaPipe Hands on frames downscaled to 640 px wide; lifting, ICP and retargeting run
on the detected landmarks over a synthetic depth plane (the real video has no depth). Run as
``.venv/bin/python bench/hands.py [--frames N]``; it prints figures and asserts nothing.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np

VIDEO = Path(__file__).resolve().parents[2] / "shared" / "videos" / "human_hand_video.mp4"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--frames", type=int, default=150)
    parser.add_argument("--width", type=int, default=640)
    args = parser.parse_args()
    from vlmimic_pipeline.perception.hand_retarget import grasp_from_landmarks, hand_mask, lift_landmarks, refine_with_icp
    from vlmimic_pipeline.perception.human_hand import HumanHandTracker, MediapipeHandDetector
    from vlmimic_pipeline.perception.pointcloud import backproject

    if not VIDEO.is_file():
        sys.exit(f"{VIDEO}: the shared real video is missing")
    capture = cv2.VideoCapture(str(VIDEO))
    frames = []
    while len(frames) < args.frames:
        ok, bgr = capture.read()
        if not ok:
            break
        height = round(bgr.shape[0] * args.width / bgr.shape[1])
        frames.append(cv2.cvtColor(cv2.resize(bgr, (args.width, height), interpolation=cv2.INTER_AREA),
                                   cv2.COLOR_BGR2RGB))
    height = frames[0].shape[0]
    focal = 0.5 * args.width / math.tan(math.radians(65.0) / 2)
    K = np.array([[focal, 0, args.width / 2], [0, focal, height / 2], [0, 0, 1.0]])
    depth = np.full((height, args.width), 0.45, np.float32)

    with MediapipeHandDetector(max_width=args.width) as detector:
        started = time.perf_counter()
        hands = [detector.detect(f) for f in frames]
        detect_s = time.perf_counter() - started
    hands = [h for h in hands if h is not None]
    timings = {}

    def timed(name, fn):
        started = time.perf_counter()
        out = [fn(h) for h in hands]
        timings[name] = time.perf_counter() - started
        return out

    lifted = timed("lift", lambda h: lift_landmarks(h, depth, K))
    masks = timed("mask", lambda h: hand_mask(h, depth.shape, depth, lift_landmarks(h, depth, K).points))
    pairs = list(zip(hands, lifted, masks))
    started = time.perf_counter()
    for _, lift, mask in pairs:
        refine_with_icp(lift, backproject(depth, K, mask))
    timings["icp (incl. back-projection)"] = time.perf_counter() - started
    timed("retarget", lambda h: grasp_from_landmarks(lift_landmarks(h, depth, K).points, h.handedness))
    tracker = HumanHandTracker(max_width=args.width)
    frame = SimpleNamespace(depth_m=depth, K=K)
    timed("estimate (lift+mask+icp+retarget)", lambda h: tracker.estimate(h, frame))

    print(f"{len(frames)} frames {args.width}x{height}, hand found in {len(hands)}")
    print(f"  {'detection (MediaPipe)':36s} {len(frames) / detect_s:8.1f} frames/s")
    for name, seconds in timings.items():
        print(f"  {name:36s} {len(hands) / seconds:8.1f} frames/s")


if __name__ == "__main__":
    main()
