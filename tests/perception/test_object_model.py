"""Object models by name: a box rendered from several cameras fuses into a model of its size, which tracks it."""

from __future__ import annotations

import numpy as np
import open3d as o3d
import pytest

from vlmimic_pipeline.geometry import invert, rotation_angle, transform_points, yaw_matrix
from vlmimic_pipeline.perception.object_model import ObjectView, depth_image, make_object_model
from vlmimic_pipeline.perception.objects import estimate_properties, model_points_in_object, track_object
from vlmimic_pipeline.perception.pointcloud import backproject_world

BOX_EXTENTS = np.array([0.10, 0.06, 0.04])
BOX_CENTRE = np.array([0.50, 0.10, 0.02])
K = np.array([[300.0, 0.0, 160.0], [0.0, 300.0, 120.0], [0.0, 0.0, 1.0]])
SIZE = (240, 320)
# a ring of camera eyes above the table, as a moving camera (or several) would see the box
EYES = [BOX_CENTRE + 0.6 * np.array([np.cos(a), np.sin(a), 0.9]) for a in np.deg2rad([-120, -60, 0, 60, 120, 180])]


def look_at(eye, target) -> np.ndarray:
    """T_world_camera with OpenCV axes (z forward, y down) looking from ``eye`` at ``target``."""
    forward = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    T = np.eye(4)
    T[:3, :3] = np.stack([right, down, forward], axis=1)
    T[:3, 3] = eye
    return T


def render_box(T_world_box: np.ndarray, T_world_camera: np.ndarray, noise_m: float = 0.0,
               seed: int = 0) -> ObjectView:
    """The box's masked depth seen from one camera, back-projected: what a segmented frame holds."""
    box = o3d.geometry.TriangleMesh.create_box(*BOX_EXTENTS)
    box.translate(-BOX_EXTENTS / 2)
    box.transform(T_world_box)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(box))
    # Open3D casts through pixel centres (u + 0.5); the project's back-projection puts pixel u at u
    K_rays = K - np.array([[0, 0, 0.5], [0, 0, 0.5], [0, 0, 0]])
    rays = scene.create_rays_pinhole(o3d.core.Tensor(K_rays), o3d.core.Tensor(invert(T_world_camera)),
                                     SIZE[1], SIZE[0])
    hit = scene.cast_rays(rays)["t_hit"].numpy()
    rays = rays.numpy()
    seen = np.isfinite(hit)
    distance = hit[seen] + np.random.default_rng(seed).normal(0.0, noise_m, seen.sum())
    points = rays[seen][:, :3] + rays[seen][:, 3:] * distance[:, None]
    return ObjectView(points, K, T_world_camera, SIZE)


def box_pose(yaw_deg: float = 20.0, shift=(0.0, 0.0, 0.0)) -> np.ndarray:
    return yaw_matrix(np.deg2rad(yaw_deg), BOX_CENTRE + np.asarray(shift))


def test_depth_image_back_projects_to_the_views_points():
    from scipy.spatial import cKDTree

    view = render_box(box_pose(), look_at(EYES[0], BOX_CENTRE))
    again = backproject_world(depth_image(view), K, view.T_world_camera)
    assert len(again) == pytest.approx(len(view.points_world), rel=0.02)
    # each pixel keeps its point's depth; only the sub-pixel position is rounded (< 1 mm here)
    distances, _ = cKDTree(view.points_world).query(again)
    assert np.percentile(distances, 99) < 0.002


def test_tsdf_model_of_a_box_seen_around_has_the_box_extent():
    T_world_box = box_pose()
    views = [render_box(T_world_box, look_at(eye, BOX_CENTRE), noise_m=0.001, seed=k) for k, eye in enumerate(EYES)]
    fused = make_object_model("tsdf").build(views, reference=0)
    props = estimate_properties("box", fused)
    assert np.allclose(props.extents, BOX_EXTENTS, atol=0.006)
    # the fused surface covers the faces no single view sees all of: every side face has points
    local = transform_points(invert(T_world_box), fused)
    for axis in (0, 1):
        for side in (-1, 1):
            on_face = np.abs(local[:, axis] - side * BOX_EXTENTS[axis] / 2) < 0.004
            assert on_face.sum() > 20, (axis, side)


def test_tracking_against_the_tsdf_model_recovers_a_known_motion():
    start = box_pose()
    cameras = [look_at(eye, BOX_CENTRE) for eye in EYES]
    fused = make_object_model("tsdf").build([render_box(start, c, 0.001, k) for k, c in enumerate(cameras)], 0)
    props = estimate_properties("box", fused)
    model = model_points_in_object(fused, props.T_world_object)
    # slid 4 cm and turned 15 degrees over 8 frames, seen by one camera
    motion = [box_pose(20.0 + 15.0 * t, (0.04 * t, 0.01 * t, 0.0)) for t in np.linspace(0, 1, 8)]
    frames = [render_box(T, cameras[0], 0.001, 100 + k).points_world for k, T in enumerate(motion)]
    track = track_object(model, frames, props.T_world_object)
    T_box_object = invert(start) @ props.T_world_object        # the model frame's fixed offset from the box
    for T_est, T_true in zip(track.poses, motion):
        expected = T_true @ T_box_object
        assert np.linalg.norm(T_est[:3, 3] - expected[:3, 3]) < 0.003
        assert np.degrees(rotation_angle(T_est, expected)) < 2.0
    assert np.all(track.fitness > 0.5)


def test_tsdf_without_a_camera_says_so():
    view = ObjectView(np.random.default_rng(0).uniform(0, 0.05, (100, 3)))
    with pytest.raises(ValueError, match="intrinsics"):
        make_object_model("tsdf").build([view], 0)


def test_unknown_object_model_is_refused():
    with pytest.raises(ValueError, match="unknown object model 'bundlesdf'; known: observed, tsdf"):
        make_object_model("bundlesdf")


@pytest.mark.parametrize("label, frame, since", [
    ("block", 30, 21),     # carried until frame 20: still from 21 on
    ("block", 15, 0),      # that carry ends later: still since the start
    ("plate", 30, 0),      # a master is never carried
])
def test_an_object_stands_still_from_the_end_of_its_last_carry(label, frame, since):
    import pandas as pd

    from vlmimic_pipeline.grounding.interactions import _still_since

    subtasks = pd.DataFrame([
        {"phase": "grasp", "start_frame": 2, "end_frame": 5, "master": "block", "slave": "gripper"},
        {"phase": "manipulation", "start_frame": 5, "end_frame": 20, "master": "plate", "slave": "block"}])
    assert _still_since(subtasks, label, frame) == since


def test_tsdf_models_track_a_recorded_demo_as_the_observed_points_do(tiny_demos):
    from vlmimic_pipeline.grounding.interactions import InteractionConfig, extract_interactions
    from vlmimic_pipeline.grounding.observation import PerceptionConfig, observe_video
    from vlmimic_pipeline.grounding.segments import SegmentConfig, parse_segments
    from vlmimic_pipeline.grounding.subtasks import recognize_subtasks
    from vlmimic_pipeline.io.mcap_video import DemoVideo
    from vlmimic_pipeline.reasoning.protocol import make_reasoner

    video = DemoVideo(tiny_demos["put_block_on_plate"])
    observation = observe_video(video, PerceptionConfig())      # carries each frame's camera, as tsdf needs
    subtasks = recognize_subtasks(observation, parse_segments(observation, SegmentConfig()).kept,
                                  make_reasoner("geometric"))
    tracks = {name: extract_interactions(observation, subtasks, InteractionConfig(object_model=name)).pose_tracks
              for name in ("observed", "tsdf")}
    assert len(tracks["tsdf"]) == len(tracks["observed"]) > 0
    gap = np.linalg.norm(np.stack(tracks["tsdf"]["xyz"]) - np.stack(tracks["observed"]["xyz"]), axis=1)
    assert 0 < np.median(gap) < 0.002 and gap.max() < 0.01      # a fused model, tracking the same motion
