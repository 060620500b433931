import numpy as np
import pybullet as p
import pytest

from vlmimic_pipeline.sim.camera import Camera
from vlmimic_pipeline.sim.objects import ASSETS_DIR, asset_path
from vlmimic_pipeline.sim.world import World


@pytest.fixture
def world():
    with World() as world:
        yield world


@pytest.mark.parametrize("name", ["block.urdf", "plate.urdf", "cabinet_drawer.urdf", "floating_gripper.urdf"])
def test_assets_exist_under_the_repo_assets_folder(name):
    path = asset_path(name)
    assert path.is_relative_to(ASSETS_DIR) and path.exists()


def test_instances_follow_registration_order_and_split_links(world):
    cabinet = world.load_object("cabinet", asset_path("cabinet_drawer.urdf"), [0.75, 0, 0, 0, 0, 0, 1], fixed=True)
    block = world.load_object("block", asset_path("block.urdf"), [0.45, -0.1, 0.0225, 0, 0, 0, 1])
    assert world.set_instance(cabinet, "cabinet", links=[-1]) == 1
    assert world.set_instance(cabinet, "drawer", links=["drawer", "drawer_handle"]) == 2
    assert world.set_instance(block, "block") == 3
    assert world.instance_labels() == {1: "cabinet", 2: "drawer", 3: "block"}
    rgb, depth, instances = world.render(Camera())
    assert rgb.dtype == np.uint8 and rgb.shape == (240, 320, 3)
    assert depth.dtype == np.float32 and instances.dtype == np.uint16
    assert set(np.unique(instances)) == {0, 1, 2, 3}


def test_handle_sits_where_the_urdf_says(world):
    cabinet = world.load_object("cabinet", asset_path("cabinet_drawer.urdf"), [0.75, 0, 0, 0, 0, 0, 1], fixed=True)
    assert world.link_pose(cabinet, "drawer_handle")[:3] == pytest.approx([0.55, 0.0, 0.22])
    world.set_joint_position(cabinet, "drawer_joint", 0.09)
    assert world.joint_fraction(cabinet, "drawer_joint") == pytest.approx(0.5)
    # The drawer slides toward the robot (-x) as it opens.
    assert world.link_pose(cabinet, "drawer_handle")[:3] == pytest.approx([0.46, 0.0, 0.22])


@pytest.mark.parametrize("force_n, opens", [(0.0, False), (3.0, True)])
def test_drawer_needs_a_small_pull_to_open(world, force_n, opens):
    cabinet = world.load_object("cabinet", asset_path("cabinet_drawer.urdf"), [0.75, 0, 0, 0, 0, 0, 1], fixed=True)
    handle = world.link_index(cabinet, "drawer_handle")
    for _ in range(120):
        position = world.link_pose(cabinet, handle)[:3].tolist()
        p.applyExternalForce(cabinet, handle, [-force_n, 0, 0], position, p.WORLD_FRAME, physicsClientId=world.client)
        world.step()
    assert (world.joint_position(cabinet, "drawer_joint") > 0.05) == opens


@pytest.mark.parametrize("name, z", [("block.urdf", 0.0225), ("plate.urdf", 0.0075)])
def test_objects_rest_on_the_table(world, name, z):
    body = world.load_object(name, asset_path(name), [0.5, 0.0, z, 0, 0, 0, 1])
    world.step(240)
    assert world.body_pose(body)[:3] == pytest.approx([0.5, 0.0, z], abs=0.002)


def test_unknown_link_names_are_reported(world):
    block = world.load_object("block", asset_path("block.urdf"), [0.5, 0.0, 0.0225, 0, 0, 0, 1])
    with pytest.raises(KeyError, match="no link 'lid'"):
        world.link_pose(block, "lid")
