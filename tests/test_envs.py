"""Reach environments: Eq. (2)-(4), the batched kinematic env, and the Gymnasium env."""

import sys

import gymnasium as gym
import numpy as np
import pytest
import torch

import star.learning.envs  # noqa: F401  (registers the Gymnasium ids)
from star.kinematics.robots import load_robot
from star.kinematics.task_space import partition_of
from star.learning.envs import GYM_IDS, ReachConfig, TorchReachEnv, observation, reward


def test_observation_and_reward_definitions():
    q = np.array([[0.1, 0.2]])
    p, t = np.array([[0.0, 0.0, 1.0]]), np.array([[0.0, 0.3, 0.6]])
    obs = observation(q, p, t)
    np.testing.assert_allclose(obs, [[0.1, 0.2, 0, 0, 1, 0, 0.3, 0.6, 0.5]])
    obs_t = observation(*(torch.as_tensor(a) for a in (q, p, t)))
    np.testing.assert_allclose(obs_t.numpy(), obs)
    cfg = ReachConfig(tau=0.005, c=3.0, alpha=20.0)
    d = np.array([0.0, 0.005, 0.0051, 0.1])
    np.testing.assert_allclose(reward(d, cfg), [3.0, 3.0, np.exp(-20 * 0.0051), np.exp(-2.0)])
    np.testing.assert_allclose(reward(torch.as_tensor(d), cfg).numpy(), reward(d, cfg))


def test_torch_env_transitions():
    robot = load_robot("panda")
    cfg = ReachConfig(episode_steps=3)
    env = TorchReachEnv(robot, 8, 2, 64, cfg, seed=1, bank_size=2000)
    obs = env.reset()
    assert obs.shape == (64, robot.dof + 7) and obs.dtype == torch.float32
    tar = obs[:, robot.dof + 3 : robot.dof + 6].double().numpy()
    assert (partition_of(tar, 8) == 2).all()
    # initial poses cover the whole workspace, not just the partition
    assert len(set(partition_of(obs[:, robot.dof : robot.dof + 3].double().numpy(), 8))) > 3
    lo, hi = robot.joint_limits
    act = torch.as_tensor(hi + 1.0, dtype=torch.float32).expand(64, -1)  # beyond the limits
    obs2, r, term, trunc, info = env.step(act)
    fin = info["final_obs"]
    np.testing.assert_allclose(fin[:, : robot.dof].numpy(), np.broadcast_to(hi, (64, 7)), rtol=1e-6)
    p = robot.fk(hi[None])[0]
    np.testing.assert_allclose(
        fin[:, robot.dof : robot.dof + 3].numpy(), np.broadcast_to(p, (64, 3)), atol=1e-5
    )
    d = np.linalg.norm(p[None] - tar, axis=1)
    np.testing.assert_allclose(info["distance"].numpy(), d, atol=1e-5)
    np.testing.assert_allclose(r.numpy(), reward(d, cfg), rtol=1e-4)
    assert not trunc.any()
    env.step(act)
    _, _, term3, trunc3, _ = env.step(act)
    assert (trunc3 | term3).all()  # every task ends after episode_steps inferences


def test_task_groups_share_a_task():
    robot = load_robot("panda")
    env = TorchReachEnv(
        robot, 8, 2, 12, ReachConfig(episode_steps=1), seed=1, bank_size=500, group=3
    )
    for obs in (env.reset(), env.step(torch.zeros(12, robot.dof))[0]):
        g = obs.reshape(3, 4, -1)  # env j + 4 k holds task j
        assert torch.equal(g[0], g[1]) and torch.equal(g[0], g[2])
        assert len({tuple(r) for r in g[0].tolist()}) == 4  # four different tasks
    with pytest.raises(ValueError, match="divide"):
        TorchReachEnv(robot, 8, 2, 10, ReachConfig(episode_steps=1), bank_size=500, group=3)
    with pytest.raises(ValueError, match="episode_steps = 1"):
        TorchReachEnv(robot, 8, 2, 12, ReachConfig(episode_steps=3), bank_size=500, group=3)


@pytest.mark.parametrize("group", [1, 4])
def test_one_shot_tasks_and_score_equal_step_by_step(group):
    """The batched path PPO takes for one-step tasks: the same tasks, distances, rewards
    and random state as step() by step(), bit for bit."""
    robot = load_robot("drv90l")
    cfg = ReachConfig(episode_steps=1, alpha=7.0)
    a, b = (TorchReachEnv(robot, 8, 3, 16, cfg, seed=2, bank_size=500, group=group) for _ in "ab")
    a.reset(), b.reset()
    gen = torch.Generator().manual_seed(0)
    acts = torch.rand(5, 16, robot.dof, generator=gen) * 8 - 4  # some beyond the limits
    obs_seq, d_seq, r_seq = [], [], []
    for t in range(5):
        obs_seq.append(a.obs())
        _, r, term, trunc, info = a.step(acts[t])
        assert (term | trunc).all()
        d_seq.append(info["distance"]), r_seq.append(r)
    obs, tar = b.one_shot_tasks(5)
    assert torch.equal(obs, torch.stack(obs_seq))
    assert torch.equal(tar, obs[..., robot.dof + 3 : robot.dof + 6])
    d, r = b.score(acts, tar)
    assert torch.equal(d, torch.stack(d_seq)) and torch.equal(r, torch.stack(r_seq))
    assert torch.equal(a.obs(), b.obs()) and torch.equal(a.t, b.t)
    assert a.rng.bit_generator.state == b.rng.bit_generator.state
    multi_step = TorchReachEnv(robot, 8, 3, 16, ReachConfig(episode_steps=2), bank_size=500)
    with pytest.raises(ValueError, match="one-step tasks"):
        multi_step.one_shot_tasks(2)


def test_relative_mapping_adds_a_clipped_joint_change():
    robot = load_robot("drv90l")
    env = TorchReachEnv(
        robot,
        1,
        0,
        32,
        ReachConfig(episode_steps=4),
        seed=2,
        bank_size=500,
        mapping="relative",
        max_step=0.1,
    )
    env.reset()
    q0 = env.q.clone()
    a = torch.linspace(-0.3, 0.3, robot.dof).expand(32, -1)
    _, _, _, _, info = env.step(a)
    lo, hi = (torch.as_tensor(x, dtype=torch.float32) for x in robot.joint_limits)
    want = torch.maximum(torch.minimum(q0 + a.clamp(-0.1, 0.1), hi), lo)
    torch.testing.assert_close(info["final_obs"][:, : robot.dof], want)
    assert not torch.equal(want, a)  # the step is relative, not the action itself
    with pytest.raises(ValueError, match="max_step > 0"):
        TorchReachEnv(robot, 1, 0, 4, bank_size=50, mapping="relative")
    with pytest.raises(ValueError, match="absolute has none"):
        TorchReachEnv(robot, 1, 0, 4, bank_size=50, max_step=0.1)
    with pytest.raises(ValueError, match="'absolute' or 'relative'"):
        TorchReachEnv(robot, 1, 0, 4, bank_size=50, mapping="delta", max_step=0.1)


@pytest.mark.parametrize("name", ["panda", "drv90l"])
def test_gym_env_checks_and_agrees_with_kinematic_env(name):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(GYM_IDS[name], P=16, partition=3)
    check_env(env.unwrapped, skip_render_check=True)
    robot = load_robot(name)
    kin = TorchReachEnv(robot, 16, 3, 1, seed=0, bank_size=200)
    obs, _ = env.reset(seed=5)
    rng = np.random.default_rng(3)
    for _ in range(4):
        q = robot.sample_q(1, rng)[0].astype(np.float32)
        obs, rew, term, trunc, info = env.step(q)
        kin.q = torch.as_tensor(q)[None].float()
        kin_p = kin._fk(kin.q)[0].double().numpy()
        assert np.linalg.norm(obs[robot.dof : robot.dof + 3] - kin_p) < 1e-3  # 1 mm
        assert np.isclose(
            info["distance"], np.linalg.norm(kin_p - obs[robot.dof + 3 : -1]), atol=1e-3
        )
        if term or trunc:
            env.reset()


def test_physics_evaluation_loop():
    from star.hardware.sizing import layer_sizes
    from star.learning.physics import policy, run_tasks

    robot = load_robot("drv90l")
    rng = np.random.default_rng(0)
    q_star = robot.sample_q(1, rng)[0]
    tar = np.repeat(robot.fk(q_star[None]), 3, axis=0)
    starts = robot.sample_q(3, rng)

    def constant_actor(q):  # ignores the observation, always commands q
        layers = [
            (np.zeros((o, i), np.float32), np.zeros(o, np.float32))
            for i, o in layer_sizes(robot.dof, 4)
        ]
        layers[-1] = (layers[-1][0], q.astype(np.float32))
        return policy(robot, layers, "fp32")

    good = run_tasks(robot, tar, starts, [constant_actor(q_star)] * 3, 15, 0.005, 3.0)
    assert good["success_one_shot"] == 1.0 and good["mean_inferences"] == 1.0
    assert good["median_distance_m"] < 1e-3
    q_off = robot.clip_q(q_star + 0.3)
    bad = run_tasks(robot, tar, starts, [constant_actor(q_off)] * 3, 4, 0.005, 3.0)
    assert bad["success"] == 0.0 and bad["mean_inferences"] == 4.0
    assert bad["median_distance_m"] > 0.01


def test_start_bank_puts_every_start_in_its_partition():
    """Fig. 8's relative network trains from starts in its own partition."""
    from star.learning.envs import TargetBank

    robot = load_robot("panda")
    starts = TargetBank(robot, 32, 0, 500, seed=1)
    env = TorchReachEnv(
        robot,
        32,
        0,
        64,
        ReachConfig(episode_steps=2),
        bank_size=500,
        starts=starts,
        mapping="relative",
        max_step=0.25,
    )
    p0 = env.reset()[:, robot.dof : robot.dof + 3].double().numpy()
    assert (partition_of(p0, 32) == 0).all()
    q = env.sample_starts(200, np.random.default_rng(0))
    assert (partition_of(robot.fk(q), 32) == 0).all()
    free = TorchReachEnv(robot, 32, 0, 64, bank_size=500)  # STAR: starts anywhere
    assert (
        len(set(partition_of(robot.fk(free.sample_starts(200, np.random.default_rng(0))), 32))) > 8
    )


def test_import_star_registers_and_rgb_array_renders_frames():
    import subprocess
    import sys

    # a fresh interpreter: `import star` alone makes the ids known to gymnasium
    code = "import star, gymnasium as g; print(sorted(i for i in g.registry if 'star/' in i))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert "star/DRV90LReach-v0" in out.stdout and "star/PandaReach-v0" in out.stdout
    env = gym.make("star/PandaReach-v0", render_mode="rgb_array", width=160, height=120)
    env.reset(seed=0)
    first = env.render()
    assert first.shape == (120, 160, 3) and first.dtype == np.uint8 and first.std() > 5
    env.step(env.action_space.sample())
    assert np.abs(env.render().astype(int) - first).mean() > 0.1  # the arm moved
    env.close()
    with pytest.raises(ValueError, match="render_mode"):
        gym.make("star/PandaReach-v0", render_mode="video")


def test_reset_options_and_is_success():
    env = gym.make("star/DRV90LReach-v0").unwrapped
    robot = env.robot
    q = robot.sample_q(1, np.random.default_rng(2))[0]
    p = robot.fk(q[None])[0]
    obs, info = env.reset(seed=1, options={"target": p, "q": q})
    assert info["is_success"] and info["distance"] < 1e-6
    np.testing.assert_allclose(obs[robot.dof + 3 : robot.dof + 6], p, atol=1e-6)
    far = robot.sample_q(1, np.random.default_rng(3))[0]
    _, _, term, _, info = env.step(far.astype(np.float32))
    assert term == info["is_success"] and not term
    _, _, term, _, info = env.step(q.astype(np.float32))
    assert term and info["is_success"]
    for bad in ({"target": [1.0, 2.0]}, {"target": [np.nan, 0, 0]}, {"start": q}):
        with pytest.raises(ValueError, match="reset option"):
            env.reset(options=bad)


def test_goal_conditioned_observations_for_her():
    from gymnasium.utils.env_checker import check_env

    env = gym.make("star/PandaReach-v0", goal_conditioned=True).unwrapped
    check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=4)
    assert set(obs) == {"observation", "achieved_goal", "desired_goal"}
    obs, r, term, _, info = env.step(env.action_space.sample())
    # the goals are float32 observations, the step's reward used the float64 distance
    assert env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info) == pytest.approx(
        r, rel=1e-5
    )
    batch = np.stack([obs["achieved_goal"]] * 5)
    # relabelled with the goal it reached, every transition earns c (Eq. 4)
    np.testing.assert_allclose(env.compute_reward(batch, batch, None), env.cfg.c)


def test_bad_env_options_actions_and_reset_options_are_clear_errors(monkeypatch):
    # each was accepted (or failed far from the cause) before
    for kw, what in (
        (dict(c=np.nan), "c must"),
        (dict(alpha=np.inf), "alpha must"),
        (dict(P=2.5), "P must"),
        (dict(P=2, partition=2), "partition must"),
        (dict(goal_conditioned="yes"), "goal_conditioned"),
        (dict(width=0), "width must"),
        (dict(height=100_000), "height must"),
    ):
        with pytest.raises(ValueError, match=what):
            gym.make("star/UR5eReach-v0", **kw)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    if sys.platform.startswith("linux"):
        with pytest.raises(ValueError, match="needs a display"):
            gym.make("star/UR5eReach-v0", render_mode="human")
    env = gym.make("star/UR5eReach-v0").unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match="must be a dict"):
        env.reset(options="target")
    with pytest.raises(ValueError, match="real numbers"):
        env.reset(options={"target": np.array([0.3, 0.2, 0.3]) + 0j})
    before = env.data.qpos.copy()
    for bad in (np.full(6, np.inf), np.zeros(6, complex), np.full(6, np.nan), np.zeros(5)):
        with pytest.raises(ValueError, match="the action"):
            env.step(bad)
    np.testing.assert_array_equal(env.data.qpos, before)  # a refused step moved nothing
