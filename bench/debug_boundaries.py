"""Debug: where pixel-only segment boundaries go wrong, per video (benchmark code: reads the ground truth).

    .venv/bin/python bench/debug_boundaries.py [--tasks a,b] [--seeds 1,2,3] [--perception gripper_icp]
        [--frames] [--cache DIR]

Observes each demo with the chosen perception (cached as a pickle in --cache, so the segment rules
can be iterated on without tracking again; delete the cache after changing the tracker), parses
segments, and prints the ground truth's segments beside the grounded contacts (start, grasp,
release, end). With --frames, per frame: the recorded and the estimated opening, the gripper's
position error and the hand's distance to each object.
"""

from __future__ import annotations

import os

for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

import argparse
import hashlib
import pickle
import time
from pathlib import Path

import numpy as np
from demos import demo
from grounding_accuracy import PERCEPTIONS, TASKS


def observation_of(path: Path, perception: str, cache: Path):
    from vlmimic_pipeline.grounding.observation import PerceptionConfig, observe_video
    from vlmimic_pipeline.io.mcap_video import DemoVideo

    source = Path(__file__).resolve().parents[1] / "vlmimic_pipeline"
    digest = hashlib.sha256()
    for module in sorted(source.glob("perception/*.py")) + [source / "grounding/observation.py"]:
        digest.update(module.read_bytes())
    key = cache / f"{path.stem}-{perception}-{digest.hexdigest()[:10]}.pkl"
    if key.exists():
        return pickle.loads(key.read_bytes()), float("nan")
    started = time.process_time()
    observation = observe_video(DemoVideo(path), PerceptionConfig(**PERCEPTIONS[perception]))
    cpu = time.process_time() - started
    cache.mkdir(parents=True, exist_ok=True)
    key.write_bytes(pickle.dumps(observation))
    return observation, cpu


def main() -> None:
    from vlmimic_pipeline.grounding.segments import SegmentConfig, parse_segments
    from vlmimic_pipeline.io.mcap_video import DemoVideo, read_ground_truth

    parser = argparse.ArgumentParser()
    parser.add_argument("--tasks", default=",".join(TASKS))
    parser.add_argument("--seeds", default="1,2,3")
    parser.add_argument("--perception", default="gripper_icp")
    parser.add_argument("--frames", action="store_true")
    parser.add_argument("--cache", default="/tmp/gripicp_debug_cache")
    args = parser.parse_args()
    for task in args.tasks.split(","):
        for seed in (int(s) for s in args.seeds.split(",")):
            path = demo(task, seed)
            truth = read_ground_truth(path)
            observation, cpu = observation_of(path, args.perception, Path(args.cache))
            result = parse_segments(observation, SegmentConfig())
            print(f"\n== {path.stem} ({args.perception}, observe {cpu:.1f} s CPU)")
            gt = truth["segments"]
            print("  truth:    " + "  ".join(f"{s['phase'][:5]} {s['start_frame']}-{s['end_frame']}" for s in gt))
            kept = result.kept
            print("  contacts: " + "  ".join(
                f"{r.object} {r.start_frame}/{r.grasp_frame}-{r.release_frame}/{r.end_frame}" for r in kept.itertuples()))
            from vlmimic_pipeline.grounding.segments import CARRY_NEAR_M, carried_spans
            for label in dict.fromkeys(result.segments["object"]):
                d = result.distances[result.distances["object"] == label]["distance_m"].to_numpy()
                spans = carried_spans(observation, label, ~(d >= CARRY_NEAR_M))
                print(f"  carried {label}: {spans}")
            dropped = result.segments[~result.segments["kept"].astype(bool)]
            if len(dropped):
                print("  dropped:  " + "  ".join(f"{r.object} {r.start_frame}-{r.end_frame} ({r.reason})"
                                               for r in dropped.itertuples()))
            if not args.frames:
                continue
            video = DemoVideo(path)
            table = result.distances.pivot_table(index="frame", columns="object", values="distance_m")
            objects = list(table.columns)
            print("  frame  true_open  est_open  pos_err_mm  " + "  ".join(f"{o[:12]:>12s}" for o in objects))
            for frame, pose, opening in zip(video.frames(), observation.hand_poses, observation.apertures):
                err = (float("nan") if pose is None or frame.hand_pose is None
                       else 1000 * np.linalg.norm(np.asarray(pose[:3]) - np.asarray(frame.hand_pose[:3])))
                est = float("nan") if opening is None else opening
                row = table.loc[frame.index] if frame.index in table.index else None
                dist = "  ".join(f"{1000 * row[o]:12.1f}" if row is not None else " " * 12 for o in objects)
                print(f"  {frame.index:5d}  {1000 * (frame.hand_aperture_m or np.nan):9.1f}  {1000 * est:8.1f}  "
                      f"{err:10.1f}  {dist}")


if __name__ == "__main__":
    main()
