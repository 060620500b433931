"""A bare PyBullet world (gravity and a floor) for the execution tests."""

import pybullet as p
import pybullet_data
import pytest


@pytest.fixture
def client():
    client = p.connect(p.DIRECT)
    p.setGravity(0, 0, -9.81, physicsClientId=client)
    p.loadURDF(f"{pybullet_data.getDataPath()}/plane.urdf", physicsClientId=client)
    yield client
    p.disconnect(client)
