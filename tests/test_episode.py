"""The one episode loop (star.learning.episode) and the one deployed pool
(star.deploy.deployed): every physics task and kinematic rollout runs through them."""

import numpy as np
import pytest
import torch

from star.deploy.deployed import DeployedPool, MissingPartitionError
from star.deploy.runtime import Controller
from star.hardware.accelerator import make_accelerator
from star.kinematics.robots import load_robot
from star.kinematics.task_space import sample_targets
from star.learning.envs import calibration_observations
from star.learning.episode import physics_step, rollout, run_episode
from star.learning.physics import host_act, run_tasks
from star.paths import models_dir
from star.pool import WeightPool

POOL = models_dir() / "pools" / "drv90l-8KiB-fp32-ppo-P512"


@pytest.fixture(scope="module")
def robot():
    return load_robot("drv90l")


@pytest.fixture(scope="module")
def pool(robot):
    return WeightPool.load(POOL, robot)


def test_joint_angles_are_the_arm_joints_of_qpos(robot):
    q = robot.sample_q(1, np.random.default_rng(0))[0]
    data = robot.new_data(q)
    np.testing.assert_array_equal(robot.joint_angles(data), q)
    a = robot.joint_angles(data)
    a[0] += 1.0  # a copy: the arm does not move
    assert data.qpos[0] == q[0]


def test_a_task_that_starts_on_target_infers_only_when_asked(robot):
    q = robot.sample_q(1, np.random.default_rng(1))[0]
    tar = robot.fk(q)
    seen = []

    def act(qq, p, t):
        seen.append(qq)
        return qq

    ep = run_episode(robot, robot.new_data(q), tar, act, 5, 0.005, 0.5)
    assert ep.inferences == 0 and not seen and ep.final_distance < 1e-9
    ep = run_episode(robot, robot.new_data(q), tar, act, 5, 0.005, 0.5, infer_first=True)
    assert ep.inferences == 1 and len(seen) == 1 and ep.sim_seconds > 0


def test_run_episode_is_the_gym_env_step_by_step(robot, pool):
    import gymnasium

    dep = DeployedPool(pool, "fp32", robot)
    rng = np.random.default_rng(2)
    (tar,), _ = sample_targets(robot, pool.P, 7, 1, rng)
    q0 = robot.sample_q(1, rng)[0]
    act = host_act(dep.policy(dep.key(tar)))
    ep = run_episode(robot, robot.new_data(q0), tar, act, 4, 1e-9, 1.0, infer_first=True)
    env = gymnasium.make("star/DRV90LReach-v0", tau=1e-9, episode_steps=4, settle_seconds=1.0)
    env.reset(options={"target": tar, "q": q0})
    base = env.unwrapped
    for d in ep.distances:
        q_cmd = act(robot.joint_angles(base.data), robot.ee_pos(base.data), tar)
        _, _, _, _, info = env.step(q_cmd)
        assert info["distance"] == d
    env.close()


def test_star_eval_and_the_runtime_run_the_same_episodes(robot, pool):
    """int16: the evaluation's host policy and the accelerator's network are one
    quantisation, so run_tasks and the Controller land the arm in the same place."""
    rng = np.random.default_rng(3)
    tar, _ = sample_targets(robot, pool.P, 11, 3, rng)
    starts = robot.sample_q(3, rng)
    dep = DeployedPool(pool, "int16", robot)
    res = run_tasks(robot, tar, starts, [dep.policy(dep.key(t)) for t in tar], 3, 0.005, 1.0)
    ctrl = Controller.from_pool(
        robot, pool, make_accelerator(), "int16", max_inferences=3, settle_seconds=1.0
    )
    traces = ctrl.run(tar, starts)
    assert res["success"] == np.mean([t.success for t in traces])
    assert res["median_distance_m"] == np.median([t.final_distance_m for t in traces])
    assert res["mean_inferences"] == np.mean([t.inferences for t in traces])


def test_deployed_pool_builds_each_actor_once(robot, pool, tmp_path):
    dep = DeployedPool(pool, "int16", robot)
    assert dep.network(5) is dep.network(5) and dep.policy(5) is dep.policy(5)
    net = dep.network(5)
    assert net.key == f"{POOL.name}/p5/int16" and net.precision == "int16"
    np.testing.assert_array_equal(net.calib, calibration_observations(robot))
    assert DeployedPool(pool).precision == pool.precision == "fp32"
    with pytest.raises(ValueError, match="precision must be one of"):
        DeployedPool(pool, "int8", robot)
    from conftest import new_pool

    part = DeployedPool(new_pool(tmp_path / "p", robot, P=4, K=4), robot=robot)
    with pytest.raises(MissingPartitionError, match="not trained"):
        part.key(np.array([0.3, 0.3, 0.4]))


def _toy(q, p, tar):
    # half way from q to a joint configuration that depends on the target
    return 0.5 * q + 0.1 * tar[:, :1]


def test_rollout_gathered_and_batched_agree_numpy_and_torch(robot):
    rng = np.random.default_rng(4)
    q0 = robot.sample_q(64, rng)
    tar = robot.fk(robot.sample_q(64, rng))
    q, d, n = rollout(_toy, robot.fk, q0, tar, 6, 0.2)
    assert n.max() <= 6 and n.min() >= 0 and np.all((d <= 0.2) | (n == 6))
    q_all, d_all, n_all = rollout(_toy, robot.fk, q0, tar, 6, 0.2, gather=False)
    np.testing.assert_allclose(q_all, q, atol=1e-12)
    np.testing.assert_array_equal(n_all, n)
    qt, dt, nt = rollout(_toy, robot.fk, torch.as_tensor(q0), torch.as_tensor(tar), 6, 0.2)
    np.testing.assert_allclose(dt.numpy(), d, atol=1e-12)
    np.testing.assert_array_equal(nt.numpy(), n)
    stay = lambda q, p, t: q  # noqa: E731
    assert np.all(rollout(stay, robot.fk, q0, robot.fk(q0), 3, 0.2)[2] == 0)
    # every task on target at the start: with infer_first, one inference each
    assert np.all(rollout(stay, robot.fk, q0, robot.fk(q0), 3, 0.2, infer_first=True)[2] == 1)


def test_physics_step_clips_the_command(robot):
    data = robot.new_data()
    _, hi = robot.joint_limits
    s, p, d = physics_step(robot, data, np.zeros(3), hi + 1.0, 2.0)
    assert np.all(robot.joint_angles(data) <= hi + 1e-2) and s > 0
    assert d == pytest.approx(np.linalg.norm(p))
