"""Object models (the ICP model of an object's pose track), built by a component chosen by name.

- ``observed``: the reference frame's observed points (one view, one frame's depth noise).
- ``tsdf``: TSDF fusion (Open3D ``ScalableTSDFVolume``) of the object's masked depth over the frames
  where it stands still, each integrated from its own camera pose (the recording's extrinsics), and
  the fused surface's points.

A builder sees only what the grounding saw: each frame's masked points and that frame's camera.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from vlmimic_pipeline.geometry import invert, transform_points
from vlmimic_pipeline.perception.objects import MIN_POINTS
from vlmimic_pipeline.perception.pointcloud import project
from vlmimic_pipeline.registry import Registry


@dataclass
class ObjectView:
    """One frame's sight of an object: its masked depth back-projected, and the camera that saw it."""

    points_world: np.ndarray             # (N, 3), world frame (camera frame when T_world_camera is None)
    K: np.ndarray | None = None          # 3x3 intrinsics
    T_world_camera: np.ndarray | None = None
    image_size: tuple[int, int] | None = None   # (height, width)


class ObjectModelBuilder(Protocol):
    name: str

    def build(self, views: list[ObjectView], reference: int) -> np.ndarray:
        """The model's points in the world frame; ``views[reference]`` is the frame tracking starts from."""
        ...


OBJECT_MODELS = Registry("object model")
register_object_model = OBJECT_MODELS.register


def make_object_model(name: str, **config) -> ObjectModelBuilder:
    return OBJECT_MODELS.make(name, **config)


@register_object_model("observed")
class ObservedPoints:
    """The reference frame's points as they were seen."""

    def build(self, views: list[ObjectView], reference: int) -> np.ndarray:
        return views[reference].points_world


def depth_image(view: ObjectView) -> np.ndarray:
    """The view's masked depth (metres, 0 = no object) re-rendered from its points: nearest point per pixel."""
    if view.K is None or view.image_size is None:
        raise ValueError("a TSDF object model needs each frame's intrinsics and image size")
    height, width = view.image_size
    T_camera_world = np.eye(4) if view.T_world_camera is None else invert(view.T_world_camera)
    local = transform_points(T_camera_world, view.points_world)
    local = local[local[:, 2] > 1e-6]
    u, v = np.rint(project(local, view.K)).astype(int).T
    inside = (u >= 0) & (u < width) & (v >= 0) & (v < height)
    depth = np.full(height * width, np.inf)
    np.minimum.at(depth, v[inside] * width + u[inside], local[inside, 2])
    depth[~np.isfinite(depth)] = 0.0
    return depth.reshape(height, width).astype(np.float32)


@register_object_model("tsdf")
class TsdfFusion:
    """Fuse the views into a truncated signed distance volume and take its zero-crossing surface.

    Frames of a still object from a still camera average out depth noise; frames from other camera
    poses add the sides one view misses. A fused surface with too few points (an object seen in one
    sliver) falls back to the reference frame's points, so tracking always has a model.
    """

    def __init__(self, voxel_m: float = 0.003, truncation_m: float = 0.006, max_views: int = 8):
        self.voxel_m, self.truncation_m, self.max_views = voxel_m, truncation_m, max_views

    def build(self, views: list[ObjectView], reference: int) -> np.ndarray:
        import open3d as o3d      # heavy; only this builder needs it at import

        usable = [i for i, view in enumerate(views) if len(view.points_world) >= MIN_POINTS]
        if len(usable) > self.max_views:
            # evenly spread over the still period: cost stays bounded, noise still averages
            picks = np.linspace(0, len(usable) - 1, self.max_views).round().astype(int)
            usable = [usable[k] for k in sorted(set(picks.tolist()))]
        usable = sorted(set(usable) | {reference})
        volume = o3d.pipelines.integration.ScalableTSDFVolume(
            voxel_length=self.voxel_m, sdf_trunc=self.truncation_m,
            color_type=o3d.pipelines.integration.TSDFVolumeColorType.NoColor)
        for i in usable:
            view = views[i]
            depth = depth_image(view)
            if not depth.any():
                continue
            height, width = depth.shape
            rgbd = o3d.geometry.RGBDImage.create_from_color_and_depth(
                o3d.geometry.Image(np.zeros((height, width, 3), np.uint8)), o3d.geometry.Image(depth),
                depth_scale=1.0, depth_trunc=float(depth.max()) + 1.0, convert_rgb_to_intensity=False)
            intrinsic = o3d.camera.PinholeCameraIntrinsic(width, height, view.K[0, 0], view.K[1, 1],
                                                          view.K[0, 2], view.K[1, 2])
            extrinsic = np.eye(4) if view.T_world_camera is None else invert(view.T_world_camera)
            volume.integrate(rgbd, intrinsic, extrinsic)
        fused = np.asarray(volume.extract_point_cloud().points)
        if len(fused) < MIN_POINTS:
            return views[reference].points_world
        return fused
