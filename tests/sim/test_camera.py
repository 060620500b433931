import numpy as np
import pytest

from vlmimic_pipeline.sim.camera import Camera
from vlmimic_pipeline.sim.objects import asset_path
from vlmimic_pipeline.sim.world import World


@pytest.fixture(scope="module")
def camera():
    return Camera()


def test_intrinsics_follow_the_vertical_fov(camera):
    K = camera.K
    # Half the image height subtends half the vertical field of view.
    assert np.degrees(2 * np.arctan(camera.height / 2 / K[1, 1])) == pytest.approx(camera.fov_deg)
    assert K[0, 0] == pytest.approx(K[1, 1])
    assert (K[0, 2], K[1, 2]) == pytest.approx((160.0, 119.0))   # the tiny renderer's sampling


def test_camera_pose_uses_opencv_axes(camera):
    T = camera.T_world_camera
    forward = np.subtract(camera.target, camera.eye)
    assert T[:3, 3] == pytest.approx(camera.eye)
    assert T[:3, 2] == pytest.approx(forward / np.linalg.norm(forward))
    assert T[2, 0] == pytest.approx(0.0)            # x (right) is horizontal
    assert T[2, 1] < 0                              # y points down in the world
    assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)


def test_camera_pose_agrees_with_the_pybullet_view_matrix(camera):
    world_to_gl = np.asarray(camera.view_matrix).reshape(4, 4).T        # pybullet lists are column-major
    gl_to_opencv = np.diag([1.0, -1.0, -1.0, 1.0])
    assert np.linalg.inv(world_to_gl) @ gl_to_opencv == pytest.approx(camera.T_world_camera, abs=1e-6)


def test_project_and_back_project_are_inverse(camera):
    points = np.array([[0.5, 0.1, 0.0], [0.4, -0.2, 0.1], [0.7, 0.05, 0.3]])
    uvz = camera.project(points)
    assert camera.back_project(uvz[:, 0], uvz[:, 1], uvz[:, 2]) == pytest.approx(points, abs=1e-9)


def test_depth_to_metres_maps_buffer_ends_to_clip_planes(camera):
    assert camera.depth_to_metres([0.0, 1.0]) == pytest.approx([camera.near, camera.far])


@pytest.fixture(scope="module")
def rendered_block(camera):
    with World() as world:
        block = world.load_object("block", asset_path("block.urdf"), [0.5, 0.05, 0.0225, 0, 0, 0, 1])
        world.set_instance(block, "block")
        yield world.render(camera)


def test_rendered_table_back_projects_onto_z0(camera, rendered_block):
    _, depth, instances = rendered_block
    v, u = np.mgrid[10:camera.height:23, 5:camera.width:29]
    keep = (instances[v, u] == 0) & (depth[v, u] > 0)
    points = camera.back_project(u[keep], v[keep], depth[v, u][keep])
    assert keep.sum() > 50
    assert np.abs(points[:, 2]).max() < 0.0005


def test_rendered_pixel_back_projects_onto_the_block_top(camera, rendered_block):
    _, depth, instances = rendered_block
    top_centre = np.array([0.5, 0.05, 0.045])
    u, v, _ = camera.project(top_centre)[0]
    u, v = int(round(u)), int(round(v))
    assert instances[v, u] == 1
    point = camera.back_project(u, v, depth[v, u])[0]
    assert np.linalg.norm(point - top_centre) < 0.002


@pytest.mark.parametrize("width, height", [(320, 240), (160, 120)])
def test_wall_pixels_back_project_onto_the_wall(width, height):
    import pybullet as p

    camera = Camera(width=width, height=height)
    with World() as world:
        # A wall whose face is the plane x = 0.6: x error would expose a wrong cx.
        shape = dict(halfExtents=[0.05, 1.0, 1.0], physicsClientId=world.client)
        wall = p.createMultiBody(0, p.createCollisionShape(p.GEOM_BOX, **shape),
                                 p.createVisualShape(p.GEOM_BOX, **shape), [0.65, 0.0, 1.0],
                                 physicsClientId=world.client)
        world.set_instance(wall, "wall")
        _, depth, instances = world.render(camera)
    v, u = np.nonzero(instances == 1)
    points = camera.back_project(u, v, depth[v, u])
    assert len(points) > 100
    assert np.abs(points[:, 0] - 0.6).max() < 0.0005
