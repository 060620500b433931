"""Grounding accuracy: ground a demonstration with a given perception and compare with its ground truth.

Evaluation code: it reads the recording's `ground_truth` metadata, and, to know which ground-truth
object a pixel-named track is, the recorded instance masks. Grounding itself never sees either.

Figures (issue 4's targets in brackets):
- ``boundary_within_2``: share of ground-truth segments whose grounded counterpart (same position in
  the sequence) starts and ends within 2 frames of it [>= 90 %]; both follow one definition of where
  a grasp and a manipulation phase start and end (docs/perception.md, "Segment boundaries");
- ``object_translation_m`` / ``object_rotation_deg``: median error of the object pose tracks, after
  the fixed offset between the grounded object frame and the ground truth's at the track's first
  frame is taken out (the two conventions put the origin in different places) [< 1 cm, < 5 deg];
- ``instruction_ok``: the instruction's verb and, mapped to ground-truth names, its objects agree
  with the ground truth's instruction; ``phase_accuracy``, ``master_slave_accuracy`` per ground-truth
  segment [each >= 95 %];
- ``gripper_translation_m`` / ``gripper_rotation_deg`` (median, modulo the gripper's half-turn
  symmetry) against the recorded /hand/pose, and the share of frames with no hand estimate.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from vlmimic_pipeline.geometry import invert, pose_to_matrix, rotation_angle
from vlmimic_pipeline.grounding.observation import PerceptionConfig
from vlmimic_pipeline.grounding.pipeline import ground
from vlmimic_pipeline.grounding.support import SUPPORT_LABEL

BOUNDARY_FRAMES = 2
HAND_LABELS = ("gripper", "hand")


@dataclass
class GroundingAccuracy:
    video: str
    perception: str
    segments: int
    boundary_within_2: float
    phase_accuracy: float
    master_slave_accuracy: float
    instruction_ok: bool
    instruction: str
    expected_instruction: str
    object_translation_m: float
    object_rotation_deg: float
    gripper_translation_m: float
    gripper_rotation_deg: float
    hand_missing_fraction: float
    label_map: dict[str, str] = field(default_factory=dict)
    timings_s: dict[str, float] = field(default_factory=dict)
    error: str = ""

    def as_row(self) -> dict:
        row = dict(self.__dict__)
        row["label_map"] = ", ".join(f"{k}->{v}" for k, v in self.label_map.items())
        row["timings_s"] = round(sum(self.timings_s.values()), 3)
        return row


def label_map(video, observation) -> dict[str, str | None]:
    """Grounded label -> ground-truth instance name with the largest pixel overlap over the video.

    Uses the recorded /camera/instances channel: evaluation only.
    """
    names = video.instance_labels
    counts: dict[str, dict[str, int]] = {}
    indices = [f.index for f in observation.frames]
    for frame, observed in zip(video.frames(indices), observation.frames):
        if frame.instances is None or observed.instances is None:
            continue
        for k, label in enumerate(observed.pixels, start=1):
            mine = observed.instances == k
            if not mine.any():
                continue
            ids, n = np.unique(frame.instances[mine], return_counts=True)
            for instance_id, count in zip(ids, n):
                name = names.get(int(instance_id))
                if name is not None:
                    counts.setdefault(label, {}).setdefault(name, 0)
                    counts[label][name] += int(count)
    out = {label: max(c, key=c.get) for label, c in counts.items()}
    for label in HAND_LABELS:           # the hand's label is the tracker's choice, the truth calls it the gripper
        out.setdefault(label, "gripper")
    # the support is no instance: a cup lifted off it has no master in the truth
    out.setdefault(SUPPORT_LABEL, None)
    return out


def instruction_matches(instruction: str, expected: str, mapping: dict[str, str | None],
                        involved: set[str] | frozenset[str] = frozenset()) -> bool:
    """Same verb, and every object named (mapped to ground-truth names) is a word of the expected one
    or an object the ground truth's segments involve (``involved``: their masters and slaves; a task
    description says "the drawer" where the truth's segments name the drawer and its cabinet)."""
    words = instruction.lower().split()
    expected_words = expected.lower().split()
    if not words or not expected_words or words[0] != expected_words[0]:
        return False
    objects = [mapping[w] for w in words if mapping.get(w)]
    return bool(objects) and all(o in expected_words or o in involved for o in objects)


def pose_errors(tracks: pd.DataFrame, truth: dict, mapping: dict[str, str]) -> tuple[list, list]:
    """Per tracked frame after each track's first: (translation m, rotation deg) against the true pose
    of the object ``mapping`` names, once the fixed offset between the two conventions is taken out."""
    poses = {o["name"]: o["poses"] for o in truth.get("objects", [])}
    translation, rotation = [], []
    if tracks.empty:
        return translation, rotation
    for (_, label), rows in tracks.groupby(["subtask", "object"], sort=False):
        name = mapping.get(label)
        if name not in poses:
            continue
        rows = rows.sort_values("frame")
        estimated = [pose_to_matrix([*r.xyz, *r.quat_xyzw]) for r in rows.itertuples()]
        truth_T = [pose_to_matrix(poses[name][int(f)]) for f in rows["frame"]]
        offset = invert(truth_T[0]) @ estimated[0]
        for T_est, T_gt in list(zip(estimated, truth_T))[1:]:
            expected = T_gt @ offset
            translation.append(float(np.linalg.norm(T_est[:3, 3] - expected[:3, 3])))
            rotation.append(float(np.degrees(rotation_angle(expected, T_est))))
    return translation, rotation


def _involved(truth: dict) -> set[str]:
    """The objects the ground truth's segments act on or relative to (not the demonstrator's gripper)."""
    return {name for segment in truth.get("segments", []) for name in (segment.get("master"), segment.get("slave"))
            if name and name not in HAND_LABELS}


HALF_TURN_Z = np.diag([-1.0, -1.0, 1.0, 1.0])


def _gripper_errors(video, observation) -> tuple[list, list, float]:
    translation, rotation, missing = [], [], 0
    for frame, pose in zip(video.frames([f.index for f in observation.frames]), observation.hand_poses):
        if frame.hand_pose is None:
            continue
        if pose is None:
            missing += 1
            continue
        T_est, T_gt = pose_to_matrix(pose), pose_to_matrix(frame.hand_pose)
        translation.append(float(np.linalg.norm(T_est[:3, 3] - T_gt[:3, 3])))
        rotation.append(float(np.degrees(min(rotation_angle(T_gt, T_est), rotation_angle(T_gt, T_est @ HALF_TURN_Z)))))
    total = len(translation) + missing
    return translation, rotation, missing / total if total else float("nan")


def _median(values) -> float:
    return float(np.median(values)) if len(values) else float("nan")


def segment_scores(subtasks: pd.DataFrame, expected_segments: list[dict], mapping: dict[str, str | None]
                   ) -> tuple[float, float, float]:
    """Shares of the truth's segments that the grounded subtasks, in order, match: (boundaries within
    BOUNDARY_FRAMES, phase, master and slave). A truth with no segment (a reach touches no object) is
    matched exactly when grounding found none either."""
    subtasks = subtasks.sort_values(["start_frame", "subtask"]).reset_index(drop=True)
    if not expected_segments:
        right = float(subtasks.empty)
        return right, right, right
    boundary = phase = roles = 0
    for row, gt in zip(subtasks.itertuples(), expected_segments):
        boundary += (abs(int(row.start_frame) - gt["start_frame"]) <= BOUNDARY_FRAMES
                     and abs(int(row.end_frame) - gt["end_frame"]) <= BOUNDARY_FRAMES)
        phase += row.phase == gt["phase"]
        roles += (mapping.get(row.master, row.master) == gt["master"]
                  and mapping.get(row.slave, row.slave) == gt["slave"])
    n = len(expected_segments)
    return boundary / n, phase / n, roles / n


def grounding_accuracy(path, perception: PerceptionConfig, reasoner=None) -> GroundingAccuracy:
    """Ground one video with ``perception`` and measure it against the video's ground truth."""
    from vlmimic_pipeline.io.mcap_video import DemoVideo, read_ground_truth
    from vlmimic_pipeline.reasoning.protocol import make_reasoner

    truth = read_ground_truth(path)
    if truth is None:
        raise ValueError(f"{path}: no ground_truth metadata to measure against")
    video = DemoVideo(path)
    reasoner = reasoner or make_reasoner("geometric")
    mode = "privileged" if perception.segmenter == "instances" or perception.hand_pose == "recorded" else "pixels"
    expected_segments = truth.get("segments", [])
    try:
        grounded = ground(video, perception, reasoner)
    except Exception as error:       # a failed grounding scores zero, with its reason
        return GroundingAccuracy(str(path), mode, len(expected_segments), 0.0, 0.0, 0.0, False, "",
                                 truth.get("instruction", ""), float("nan"), float("nan"), float("nan"),
                                 float("nan"), float("nan"), error=f"{type(error).__name__}: {error}")
    observation = grounded.observation
    mapping = label_map(video, observation)
    boundary, phase, roles = segment_scores(grounded.subtasks, expected_segments, mapping)
    instruction = grounded.task.answer.instruction
    translation, rotation = pose_errors(grounded.interactions.pose_tracks, truth, mapping)
    hand_t, hand_r, missing = _gripper_errors(video, observation)
    return GroundingAccuracy(
        str(path), observation.perception, len(expected_segments), boundary, phase, roles,
        instruction_matches(instruction, truth.get("instruction", ""), mapping, _involved(truth)), instruction,
        truth.get("instruction", ""), _median(translation), _median(rotation), _median(hand_t), _median(hand_r),
        missing, mapping, dict(grounded.timings_s))


def accuracy_table(paths, perception: PerceptionConfig, progress=None) -> pd.DataFrame:
    rows = []
    for path in paths:
        result = grounding_accuracy(path, perception)
        rows.append(result.as_row())
        if progress:
            progress(f"{Path(path).name} [{result.perception}]: boundaries {result.boundary_within_2:.0%}, "
                     f"roles {result.master_slave_accuracy:.0%}, instruction {result.instruction_ok} {result.error}")
    return pd.DataFrame(rows)


def summary(table: pd.DataFrame) -> dict:
    """Figures over videos: segment-weighted accuracies, medians of the per-video medians."""
    weights = table["segments"].clip(lower=1)
    return {"videos": int(len(table)),
            "boundary_within_2": float(np.average(table["boundary_within_2"], weights=weights)),
            "phase_accuracy": float(np.average(table["phase_accuracy"], weights=weights)),
            "master_slave_accuracy": float(np.average(table["master_slave_accuracy"], weights=weights)),
            "instruction_accuracy": float(table["instruction_ok"].mean()),
            "object_translation_m": float(np.nanmedian(table["object_translation_m"])),
            "object_rotation_deg": float(np.nanmedian(table["object_rotation_deg"])),
            "gripper_translation_m": float(np.nanmedian(table["gripper_translation_m"])),
            "gripper_rotation_deg": float(np.nanmedian(table["gripper_rotation_deg"])),
            "failures": int((table["error"] != "").sum())}


def main(argv=None) -> None:
    """python -m vlmimic_pipeline.evaluation.grounding_accuracy DIR [--segmenter S] [--hand-pose H]"""
    import argparse
    import json
    import sys

    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument("folder")
    parser.add_argument("--segmenter", default="instances")
    parser.add_argument("--hand-pose", default="recorded")
    args = parser.parse_args(argv)
    paths = sorted(Path(args.folder).rglob("*.mcap"))
    table = accuracy_table(paths, PerceptionConfig(segmenter=args.segmenter, hand_pose=args.hand_pose),
                           progress=lambda line: print(line, file=sys.stderr))
    print(table.drop(columns=["video"]).to_string())
    print(json.dumps(summary(table), indent=1))


if __name__ == "__main__":
    main()
