"""Object-centric interaction extraction: object models and pose tracks, grasps, trajectories."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from pydantic import BaseModel

from vlmimic_pipeline.geometry import interpolate_poses, invert, matrix_to_pose, pose_to_matrix
from vlmimic_pipeline.grounding.observation import VideoObservation
from vlmimic_pipeline.grounding.segments import TOUCH_SETTLE_M, cloud_distance
from vlmimic_pipeline.grounding.subtasks import add_support
from vlmimic_pipeline.grounding.support import SUPPORT_LABEL
from vlmimic_pipeline.perception.object_model import ObjectView, make_object_model
from vlmimic_pipeline.perception.objects import (
    MIN_POINTS, ObjectProperties, convex_hull_mesh, estimate_properties, model_points_in_object, relative_pose,
    track_object)


class InteractionConfig(BaseModel):
    """``object_model``: a registered object-model builder (perception/object_model.py): "observed"
    (the reference frame's points) or "tsdf" (masked depth fused over the frames the object stands still)."""

    keypoints: int = 10                  # V_k per trajectory
    icp_max_correspondence_m: float = 0.015
    object_model: str = "observed"


@dataclass
class Interaction:
    subtask: int                  # the manipulation subtask
    grasp_subtask: int
    slave: str
    master: str
    description: str
    start_frame: int
    end_frame: int
    T_slave_tcp: np.ndarray       # grasp pose in the slave's frame
    grasp_width_m: float
    slave_props: ObjectProperties
    master_props: ObjectProperties
    keypoints: np.ndarray         # (K, 7) slave poses in the master frame
    track_fitness: float = 0.0
    grasp_rigidity_m: float = 0.0  # spread of the hand position in the slave frame during contact
    touch: bool = False           # the fingers touched the slave without closing on it (a press, a reach)


@dataclass
class InteractionsResult:
    interactions: list[Interaction]
    pose_tracks: pd.DataFrame
    hand_track: pd.DataFrame
    meshes: dict[str, bytes] = field(default_factory=dict)
    perception: str = "privileged"
    hand: str = "gripper"            # whose hand was tracked: the demonstrator's gripper or a human hand


def _shown(observation: VideoObservation, label: str, frame: int) -> int:
    """Points of the object in a frame, or 0 where too few to place a box on (MIN_POINTS)."""
    count = len(observation.frames[frame].points.get(label, ()))
    return count if count >= MIN_POINTS else 0


def _reference_frame(observation: VideoObservation, label: str, start: int, end: int) -> int:
    """The frame in [start, end] where the object shows the most points (least occluded); if it is
    hidden all that time (pixel tracks can be: the hand covers it), the nearest earlier frame that
    shows it (untouched, it has not moved since). A few pixels peeking between fingers do not show it."""
    counts = [_shown(observation, label, i) for i in range(start, end + 1)]
    if max(counts, default=0) > 0:
        return start + int(np.argmax(counts))
    earlier = [i for i in range(start) if _shown(observation, label, i)]
    if not earlier:
        raise ValueError(f"object {label!r} is not seen before frame {end}, so it has no model to track")
    return earlier[-1]


def _first_seen_held(observation: VideoObservation, label: str, start: int, end: int) -> int | None:
    """The first frame in (start, end] that shows an object never seen up to ``start`` (a small toy hidden
    by the fingers until lifted), if the hand's pose is known from ``start`` to it; None otherwise."""
    if any(observation.frames[i].pixels.get(label, 0) > 0 for i in range(start + 1)):
        return None
    seen = next((i for i in range(start + 1, end + 1) if _shown(observation, label, i)), None)
    if seen is None or any(observation.hand_poses[i] is None for i in range(start, seen + 1)):
        return None
    return seen


def _still_since(subtasks: pd.DataFrame, label: str, frame: int) -> int:
    """The first frame after ``label`` was last carried (as a slave) before ``frame``; 0 if never."""
    carried = subtasks[(subtasks["phase"] == "manipulation") & (subtasks["slave"] == label)
                       & (subtasks["end_frame"] < frame)]
    return int(carried["end_frame"].max()) + 1 if len(carried) else 0


def _view(frame, label: str) -> ObjectView:
    # the camera (intrinsics, /tf extrinsics) is not privileged
    return ObjectView(frame.points.get(label, np.zeros((0, 3))), frame.K, frame.T_world_camera,
                      None if frame.instances is None else frame.instances.shape[:2])


def _model_points(observation: VideoObservation, label: str, reference: int, still_from: int, still_to: int,
                  config: InteractionConfig) -> np.ndarray:
    """World points of the object's model, from the frames [still_from, still_to] it stands still in."""
    builder = make_object_model(config.object_model)
    first, last = min(still_from, reference), max(still_to, reference)
    views = [_view(observation.frames[i], label) for i in range(first, last + 1)]
    return builder.build(views, reference - first)


def _track(observation: VideoObservation, label: str, reference: int, end: int, still: tuple[int, int],
           config: InteractionConfig) -> tuple[ObjectProperties, list[np.ndarray], np.ndarray, np.ndarray]:
    # the frame and extents stay the reference view's: a fused surface bulges ~trunc/2 at edges
    props = estimate_properties(label, observation.frames[reference].points[label])
    model = model_points_in_object(_model_points(observation, label, reference, *still, config), props.T_world_object)
    track = track_object(model, [observation.frames[i].points.get(label, np.zeros((0, 3)))
                                 for i in range(reference, end + 1)],
                         props.T_world_object, config.icp_max_correspondence_m)
    return props, track.poses, track.fitness, model


# a touched object showing less than this share of its reference view is behind the fingers
PUSHED_HIDDEN_SHARE = 0.3


def _pushed_while_hidden(observation: VideoObservation, label: str, start: int, track: list[np.ndarray],
                         reference_pixels: int) -> list[np.ndarray]:
    """A touched object's track from frame ``start``, where the fingers hide it: it stays where it was
    last seen until the fingers reach it (their closest approach to its last seen points, within
    `TOUCH_SETTLE_M`), then is pushed along the hand's approach as deep as the hand has gone since (a
    pressed button cap under the fingertips; its own track stands still without points to fit). The
    hand backing off or turning leaves it: a touch pushes, it does not hold."""
    out = list(track)
    hidden = [observation.frames[start + i].pixels.get(label, 0) < PUSHED_HIDDEN_SHARE * reference_pixels
              for i in range(len(track))]
    poses, i = observation.hand_poses, 0
    while i < len(track):
        if not hidden[i]:
            i += 1
            continue
        # a run of hidden frames; before it, the object as last seen (before ``start``: untouched, unmoved)
        run = range(i, next((k for k in range(i, len(track)) if not hidden[k]), len(track)))
        seen_at = next((f for f in range(start + i - 1, -1, -1)
                        if observation.frames[f].pixels.get(label, 0) >= PUSHED_HIDDEN_SHARE * reference_pixels), None)
        base = out[max(i - 1, 0)]
        points = (np.zeros((0, 3)) if seen_at is None
                  else observation.frames[seen_at].points.get(label, np.zeros((0, 3))))
        if len(points) and all(poses[start + k] is not None for k in run):
            gaps = [cloud_distance(observation.hand_cloud(start + k), points) for k in run]
            reached = run[int(np.argmax(np.asarray(gaps) <= np.nanmin(gaps) + TOUCH_SETTLE_M))]
            at = np.asarray(poses[start + reached][:3], float)
            approach = at - np.asarray(poses[seen_at][:3], float) if poses[seen_at] is not None else np.zeros(3)
            push = approach / np.linalg.norm(approach) if np.linalg.norm(approach) > 1e-6 else np.zeros(3)
            depth = 0.0
            for k in run:
                # pushed along the approach as deep as the hand went; the hand backing off leaves it there
                if k > reached:
                    depth = max(depth, float(np.dot(np.asarray(poses[start + k][:3], float) - at, push)))
                out[k] = base.copy()
                out[k][:3, 3] += depth * push
        i = run[-1] + 1
    return out


def extract_interactions(observation: VideoObservation, subtasks: pd.DataFrame,
                         config: InteractionConfig) -> InteractionsResult:
    interactions, track_rows, meshes = [], [], {}
    for manip in subtasks[subtasks["phase"] == "manipulation"].itertuples():
        grasp = subtasks[(subtasks["segment"] == manip.segment) & (subtasks["phase"] == "grasp")].iloc[0]
        start, end = int(manip.start_frame), int(manip.end_frame)   # start = the grasp frame
        if manip.master == SUPPORT_LABEL and SUPPORT_LABEL not in observation.frames[start].points:
            # a re-read video (each Dagster stage observes it anew) lacks the support subtask
            # recognition placed under a lone object: place it the same way
            add_support(observation, manip.slave, int(grasp.start_frame), start)
        held_from = _first_seen_held(observation, manip.slave, start, end)
        if held_from is None:
            reference = _reference_frame(observation, manip.slave, int(grasp.start_frame), start)
            # both objects stand still from when they were last carried until the grasp closes
            slave_still = (_still_since(subtasks, manip.slave, start), start)
        else:
            reference, slave_still = held_from, (held_from, held_from)
        slave_props, slave_poses, fitness, slave_model = _track(observation, manip.slave, reference, end,
                                                                slave_still, config)
        if reference > start:
            # first seen in the hand: before that it moved with the hand, as a rigid grasp does
            lead = [pose_to_matrix(hand) @ invert(pose_to_matrix(observation.hand_poses[reference])) @ slave_poses[0]
                    for hand in observation.hand_poses[start:reference]]
            slave_poses, fitness = lead + list(slave_poses), np.concatenate([np.zeros(len(lead)), fitness])
            slave_props.T_world_object, reference = slave_poses[0], start
        master_ref = _reference_frame(observation, manip.master, int(grasp.start_frame), start)
        master_still = (_still_since(subtasks, manip.master, start), start)
        master_props, master_poses, _, master_model = _track(observation, manip.master, master_ref, end,
                                                             master_still, config)
        offset_s = start - reference
        slave_track = list(slave_poses[offset_s:])
        # nobody holds the master: it stands as measured on its least occluded view of the approach
        # (gravity aligned), while an ICP track drifts or turns over (a cube is symmetric) as the hand
        # and the slave come to cover it (a block with another set on top of it)
        master_track = [master_props.T_world_object] * (end - start + 1)
        hand = observation.hand_poses
        touch = bool(getattr(manip, "touch", False))
        # untouched objects do not move: the grasp is relative to the object as last seen unoccluded
        T_slave_tcp = invert(slave_props.T_world_object) @ pose_to_matrix(hand[start])
        # while held, the object moves with the hand, the best observed thing in view (its own track
        # drifts as the part in view changes: a drawer's inside slides under the cabinet's top; ICP of a
        # tilted cup slides). A touched one is not held: it stays as tracked
        for i in range(len(slave_track)):
            if not touch and hand[start + i] is not None:
                slave_track[i] = pose_to_matrix(hand[start + i]) @ invert(T_slave_tcp)
        if touch:
            slave_track = _pushed_while_hidden(observation, manip.slave, start, slave_track,
                                               observation.frames[reference].pixels.get(manip.slave, 0))
        in_slave = [(invert(slave_track[i - start]) @ pose_to_matrix(hand[i]))[:3, 3]
                    for i in range(start, end + 1) if hand[i] is not None]
        relative = np.array([matrix_to_pose(relative_pose(m, s)) for m, s in zip(master_track, slave_track)])
        slave_props.T_world_object = slave_track[0]
        master_props.T_world_object = master_track[0]
        interactions.append(Interaction(
            subtask=int(manip.subtask), grasp_subtask=int(grasp.subtask), slave=manip.slave, master=manip.master,
            description=manip.description, start_frame=start, end_frame=end,
            T_slave_tcp=T_slave_tcp, grasp_width_m=float(observation.apertures[start] or 0.0),
            slave_props=slave_props, master_props=master_props,
            keypoints=interpolate_poses(relative, config.keypoints),
            track_fitness=float(np.mean(fitness[offset_s:][fitness[offset_s:] > 0])) if np.any(fitness > 0) else 0.0,
            grasp_rigidity_m=float(np.linalg.norm(np.std(in_slave, axis=0))) if in_slave else 0.0, touch=touch))
        for label, poses, first in ((manip.slave, slave_poses, reference), (manip.master, master_poses, master_ref)):
            for i, T in enumerate(poses):
                pose = matrix_to_pose(T)
                track_rows.append({"subtask": int(manip.subtask), "object": label, "frame": first + i,
                                   "xyz": pose[:3].tolist(), "quat_xyzw": pose[3:].tolist()})
        for label, model in ((manip.slave, slave_model), (manip.master, master_model)):
            meshes.setdefault(label, convex_hull_mesh(model).export(file_type="ply"))
    hand_rows = [{"frame": f.index, "xyz": list(map(float, p[:3])), "quat_xyzw": list(map(float, p[3:])),
                  "aperture_m": float(a) if a is not None else float("nan")}
                 for f, p, a in zip(observation.frames, observation.hand_poses, observation.apertures)
                 if p is not None]
    # explicit columns: a video with no manipulation (or no tracked hand) still has well-formed tables
    return InteractionsResult(interactions,
                              pd.DataFrame(track_rows, columns=["subtask", "object", "frame", "xyz", "quat_xyzw"]),
                              pd.DataFrame(hand_rows, columns=["frame", "xyz", "quat_xyzw", "aperture_m"]), meshes,
                              observation.perception, observation.hand_kind)
