"""A scene description is data: saved as JSON and replayed, it rebuilds the same scene exactly."""

import json

import numpy as np
import pytest

from vlmimic_pipeline.sim.tasks import build_scene, get_task, object_pose, replay_scene, task_ids
from vlmimic_pipeline.sim.world import World


@pytest.mark.parametrize("task_id", task_ids())
def test_replayed_scene_has_the_same_objects_poses_and_joints(task_id):
    task = get_task(task_id)
    with World() as world:
        scene = build_scene(task, world, np.random.default_rng(7), "seen", seed=7)
        description = json.loads(json.dumps(scene.description()))
        poses = {label: object_pose(world, scene, label) for label in scene.urdfs}
        joints = {label: world.joint_position(*joint) for label, joint in scene.joints.items()}
        labels = world.instance_labels()
    with World() as other:
        distractor = other.load_object("distractor", scene.urdfs[next(iter(scene.urdfs))], [2, 2, 0.1, 0, 0, 0, 1])
        replayed = replay_scene(other, description)
        assert distractor not in replayed.objects.values()     # ids are remapped, not assumed
        assert replayed.seed == 7 and replayed.params == description["params"]
        for label, pose in poses.items():
            np.testing.assert_allclose(object_pose(other, replayed, label), pose, atol=1e-9)
        for label, q in joints.items():
            assert other.joint_position(*replayed.joints[label]) == pytest.approx(q)
        assert set(other.instance_labels().values()) == set(labels.values())
