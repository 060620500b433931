"""Benchmark: the gripper_icp hand tracker alone, its CPU time and its pose error on the suite's demos.

    .venv/bin/python bench/gripper_tracking.py [--tasks a,b,...] [--seeds 1,2,3]

Tracks the demonstrator's gripper in each 320x240 15 fps demo (recorded once into the bench cache)
from RGB-D and intrinsics only, and compares each frame's pose with the recording's /hand/pose
channel (ground truth here: only this benchmark reads it). Prints per video and overall: CPU
seconds per frame, the position error (median, 90th percentile, share over 1 cm), the rotation
error modulo the fingers' half turn, the opening error against /hand/aperture (median / p90), and
lost frames. Merges the overall figures into
bench/results.json under "gripper_tracking".
"""

from __future__ import annotations

import os

for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

import argparse
import time

import numpy as np
from demos import demo
from grounding_accuracy import TASKS
from results import merge


def track_errors(path) -> dict:
    """CPU seconds, per-frame position / rotation errors and lost frames of gripper_icp on one demo."""
    from vlmimic_pipeline.evaluation.grounding_accuracy import HALF_TURN_Z
    from vlmimic_pipeline.geometry import pose_to_matrix, rotation_angle
    from vlmimic_pipeline.io.mcap_video import DemoVideo
    from vlmimic_pipeline.perception.gripper_tracking import GripperICPTracker

    frames = list(DemoVideo(path).frames())
    started = time.process_time()
    estimates = GripperICPTracker().track(frames)
    cpu_s = time.process_time() - started
    translation, rotation, opening = [], [], []
    for frame, estimate in zip(frames, estimates):
        if estimate is None or frame.hand_pose is None:
            continue
        if frame.hand_aperture_m is not None:
            opening.append(abs(estimate.aperture_m - frame.hand_aperture_m))
        T_est, T_gt = pose_to_matrix(estimate.pose7), pose_to_matrix(frame.hand_pose)
        translation.append(float(np.linalg.norm(T_est[:3, 3] - T_gt[:3, 3])))
        rotation.append(float(np.degrees(min(rotation_angle(T_gt, T_est),
                                             rotation_angle(T_gt, T_est @ HALF_TURN_Z)))))
    return {"frames": len(frames), "cpu_s": cpu_s, "lost": sum(e is None for e in estimates),
            "translation_m": translation, "rotation_deg": rotation, "opening_m": opening}


def summary(runs: list[dict]) -> dict:
    translation = np.concatenate([r["translation_m"] for r in runs])
    rotation = np.concatenate([r["rotation_deg"] for r in runs])
    opening = np.concatenate([r["opening_m"] for r in runs])
    frames = sum(r["frames"] for r in runs)
    cpu = sum(r["cpu_s"] for r in runs)
    return {"videos": len(runs), "frames": frames, "cpu_s": round(cpu, 2),
            "cpu_ms_per_frame": round(1000 * cpu / frames, 1),
            "lost_frames": sum(r["lost"] for r in runs),
            "translation_median_mm": round(1000 * float(np.median(translation)), 2),
            "translation_p90_mm": round(1000 * float(np.percentile(translation, 90)), 2),
            "share_over_1cm": round(float(np.mean(translation > 0.01)), 4),
            "rotation_median_deg": round(float(np.median(rotation)), 2),
            "opening_error_median_mm": round(1000 * float(np.median(opening)), 2),
            "opening_error_p90_mm": round(1000 * float(np.percentile(opening, 90)), 2)}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--tasks", default=",".join(TASKS))
    parser.add_argument("--seeds", default="1,2,3")
    args = parser.parse_args()
    runs = []
    for task in args.tasks.split(","):
        for seed in (int(s) for s in args.seeds.split(",")):
            path = demo(task, seed)
            run = track_errors(path)
            runs.append(run)
            one = summary([run])
            print(f"  {path.name:36s} {one['cpu_ms_per_frame']:6.1f} ms/frame  position median "
                  f"{one['translation_median_mm']:5.2f} mm, p90 {one['translation_p90_mm']:5.1f} mm, "
                  f"rotation {one['rotation_median_deg']:4.2f} deg, opening {one['opening_error_median_mm']:4.1f} / "
                  f"{one['opening_error_p90_mm']:4.1f} mm, lost {one['lost_frames']}/{one['frames']}",
                  flush=True)
    overall = summary(runs)
    print(f"overall: {overall}")
    print(f"wrote {merge('gripper_tracking', overall)}")


if __name__ == "__main__":
    main()
