import numpy as np
import pytest

from vlmimic_pipeline.sim.tasks import TASKS, get_task, task_ids
from vlmimic_pipeline.sim.world import World

TASK_IDS = ["put_block_on_plate", "open_drawer"]
EXPECTED_LABELS = {"put_block_on_plate": {"block", "plate"}, "open_drawer": {"cabinet", "drawer"}}


def test_registry_lists_the_tasks():
    assert set(TASK_IDS) <= set(task_ids())
    with pytest.raises(ValueError, match="unknown task"):
        get_task("juggle")


@pytest.mark.parametrize("task_id", TASK_IDS)
def test_task_documents_itself(task_id):
    task = TASKS[task_id]
    assert task.id == task_id and task.horizon == "single" and task.description and task.subtasks
    for section in ("Task Description:", "Randomizations", "Success Conditions:"):
        assert section in task.__doc__


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("task_id", TASK_IDS)
def test_scene_builds_unsolved_and_clear_of_the_robot(task_id, seed):
    task = get_task(task_id)
    with World() as world:
        scene = task.build(world, np.random.default_rng(seed))
        assert set(world.instance_labels().values()) == EXPECTED_LABELS[task_id]
        assert set(scene.objects) == EXPECTED_LABELS[task_id]
        assert not task.success(world, scene)
        for body in set(scene.objects.values()):
            assert np.linalg.norm(world.body_pose(body)[:2]) > 0.25


@pytest.mark.parametrize("seed", range(5))
def test_block_and_plate_layout(seed):
    task = get_task("put_block_on_plate")
    with World() as world:
        scene = task.build(world, np.random.default_rng(seed))
        block, plate = (world.body_pose(scene.objects[k]) for k in ("block", "plate"))
    for pose in (block, plate):
        assert 0.35 <= pose[0] <= 0.65 and -0.25 <= pose[1] <= 0.25
    assert np.linalg.norm(block[:2] - plate[:2]) >= 0.15


@pytest.mark.parametrize("task_id", TASK_IDS)
def test_same_seed_same_scene(task_id):
    poses = []
    for _ in range(2):
        with World() as world:
            scene = get_task(task_id).build(world, np.random.default_rng(7))
            poses.append(np.concatenate([world.body_pose(b) for b in scene.objects.values()]))
    assert poses[0] == pytest.approx(poses[1])


def test_an_environment_a_task_lacks_is_refused():
    from vlmimic_pipeline.sim.tasks.base import Task

    class SeenOnly(Task):
        id = "seen_only"

        def build(self, world, rng, env="seen", *, object_pool=None):
            self.check_env(env)

    with World() as world:
        with pytest.raises(NotImplementedError, match="implements only seen, not 'unseen'"):
            SeenOnly().build(world, np.random.default_rng(0), env="unseen")
        with pytest.raises(ValueError, match="unknown environment"):
            SeenOnly().build(world, np.random.default_rng(0), env="mars")


def test_block_on_plate_counts_only_when_resting_on_it():
    task = get_task("put_block_on_plate")
    with World() as world:
        scene = task.build(world, np.random.default_rng(0))
        plate = world.body_pose(scene.objects["plate"])
        block = scene.objects["block"]
        world.set_body_pose(block, [*plate[:2], 0.015 + 0.0225 + 0.05, 0, 0, 0, 1])    # hovering 5 cm up
        assert not task.success(world, scene)
        world.step(240)                                                                # drops and settles
        assert task.success(world, scene)
