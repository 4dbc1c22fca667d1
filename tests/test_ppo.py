"""PPO (Algorithm 2): GAE, export folding, determinism, resume, logging, learning."""

import csv

import numpy as np
import pytest
import torch

from star.envs import ReachConfig, TorchReachEnv
from star.pool import layers_forward
from star.ppo import PPOConfig, gae_advantages, group_advantages, train_ppo
from star.robots import load_robot

TINY = dict(
    batch_size=512,
    num_steps=4,
    update_epochs=2,
    num_minibatches=2,
    critic_width=16,
    eval_targets=256,
    checkpoint_every=1,
)


def _env(cfg, P=64, seed=0):
    return TorchReachEnv(
        load_robot("panda"),
        P,
        1,
        cfg.num_envs,
        ReachConfig(episode_steps=3),
        seed=seed,
        bank_size=4000,
    )


def test_table_one_defaults():
    c = PPOConfig()
    assert (
        c.learning_rate,
        c.batch_size,
        c.num_steps,
        c.gamma,
        c.gae_lambda,
        c.clip_coef,
        c.vf_coef,
        c.ent_coef,
        c.max_grad_norm,
    ) == (3e-4, 30720, 15, 0.8, 0.9, 0.1, 0.5, 0.0, 0.5)
    assert c.num_envs == 2048


def test_gae_matches_algorithm_2_sums():
    torch.manual_seed(0)
    T, N, g, lam = 6, 3, 0.8, 0.9
    rew, val, last = torch.rand(T, N), torch.rand(T, N), torch.rand(N)
    done = torch.zeros(T, N)
    adv = gae_advantages(rew, val, done, last, g, lam)
    vals = torch.cat([val, last[None]])
    delta = rew + g * vals[1:] - vals[:-1]
    for t in range(T):  # A_t = sum_l (g lam)^l delta_{t+l}
        want = sum((g * lam) ** k * delta[t + k] for k in range(T - t))
        torch.testing.assert_close(adv[t], want)
    done[2] = 1.0  # a task ending at t = 2 cuts the sum there
    adv = gae_advantages(rew, val, done, last, g, lam)
    torch.testing.assert_close(adv[2], rew[2] - val[2])
    torch.testing.assert_close(adv[1], delta[1] + g * lam * adv[2])


def test_group_advantages_are_per_task_and_scale_free():
    torch.manual_seed(0)
    T, G, M = 3, 4, 5  # env j + k M (k < G) holds task j
    rew = torch.rand(T, G * M)
    adv = group_advantages(rew, G).reshape(T, G, M)
    torch.testing.assert_close(adv.mean(1), torch.zeros(T, M), atol=1e-6, rtol=0)
    torch.testing.assert_close(adv.std(1), torch.ones(T, M))
    # one task's rewards shrunk to ~1e-20 (a target missed by far): same advantages
    tiny = rew.reshape(T, G, M).clone()
    tiny[:, :, 2] *= 1e-20
    adv_tiny = group_advantages(tiny.reshape(T, G * M), G).reshape(T, G, M)
    torch.testing.assert_close(adv_tiny[:, :, 2], adv[:, :, 2], rtol=1e-4, atol=1e-5)
    # equal rewards in a group (all succeeded, or all underflowed to 0): no signal
    flat = rew.clone().reshape(T, G, M)
    flat[:, :, 0] = 1.0
    flat[:, :, 1] = 0.0
    adv_flat = group_advantages(flat.reshape(T, G * M), G).reshape(T, G, M)
    assert (adv_flat[:, :, :2] == 0).all()


def test_group_size_must_match_env():
    cfg = PPOConfig(group_size=4, num_steps=1, batch_size=64)
    env = TorchReachEnv(load_robot("panda"), 64, 1, 64, ReachConfig(episode_steps=1), bank_size=500)
    with pytest.raises(ValueError, match="group=4"):
        train_ppo(env, 8, cfg, progress=False)


def test_same_seed_same_weights_and_resume(tmp_path):
    cfg = PPOConfig(max_iterations=3, **TINY)
    torch.set_num_threads(1)
    a = train_ppo(_env(cfg), 8, cfg, seed=3, progress=False)
    b = train_ppo(_env(cfg), 8, cfg, seed=3, run_dir=tmp_path / "b", progress=False)
    c = train_ppo(_env(cfg), 8, cfg, seed=4, progress=False)
    for (Wa, ba), (Wb, bb) in zip(a.layers, b.layers, strict=True):
        np.testing.assert_array_equal(Wa, Wb)
        np.testing.assert_array_equal(ba, bb)
    assert not np.array_equal(a.layers[0][0], c.layers[0][0])
    # Stop after 1 iteration, continue to 3 from the checkpoint: same weights as straight.
    cfg1 = PPOConfig(max_iterations=1, **TINY)
    train_ppo(_env(cfg1), 8, cfg1, seed=3, run_dir=tmp_path / "r", progress=False)
    r = train_ppo(_env(cfg), 8, cfg, seed=3, run_dir=tmp_path / "r", progress=False)
    assert r.iterations == 3
    for (Wa, _), (Wr, _) in zip(a.layers, r.layers, strict=True):
        np.testing.assert_array_equal(Wa, Wr)
    rows = list(csv.DictReader(open(tmp_path / "r" / "log.csv")))
    assert [int(x["iteration"]) for x in rows] == [1, 2, 3]
    for key in (
        "success",
        "mean_distance",
        "median_distance",
        "approx_kl",
        "clip_fraction",
        "explained_variance",
    ):
        assert np.isfinite(float(rows[-1][key]))


def test_weight_average_and_best_actor_resume_exactly(tmp_path):
    torch.set_num_threads(1)
    # a learning rate far too high, so the held-out success jumps up and down
    kw = dict(TINY, ema_decay=0.5, keep_best=True, learning_rate=0.05, lr_schedule="constant")
    cfg = PPOConfig(max_iterations=8, **kw)

    def _loose_env(cfg):  # a loose tau so that the tiny run's success rates differ
        reach = ReachConfig(episode_steps=3, tau=0.3)
        return TorchReachEnv(load_robot("panda"), 64, 1, cfg.num_envs, reach, bank_size=4000)

    a = train_ppo(_loose_env(cfg), 8, cfg, seed=3, run_dir=tmp_path / "a", progress=False)
    rows = list(csv.DictReader(open(tmp_path / "a" / "log.csv")))
    ema = [float(x["ema_success"]) for x in rows]
    assert len(set(ema)) > 2 and ema[-1] < max(ema), ema  # else the test shows nothing
    assert a.success == max(ema)  # the returned actor is the best averaged one
    # its exported layers are what the held-out check measured
    lo, hi = (torch.as_tensor(x, dtype=torch.float32) for x in load_robot("panda").joint_limits)
    env = _loose_env(cfg)
    rng = np.random.default_rng([3, 424242])
    from star.task_space import sample_targets

    tar, _ = sample_targets(env.robot, env.P, env.partition, cfg.eval_targets, rng)
    q0 = env.robot.sample_q(cfg.eval_targets, rng)
    p0 = env.robot.fk(q0)
    obs = np.concatenate([q0, p0, tar, np.linalg.norm(p0 - tar, axis=1, keepdims=True)], 1)
    q = torch.as_tensor(layers_forward(a.layers, obs), dtype=torch.float32).clamp(lo, hi)
    d = (env.robot.fk(q) - torch.as_tensor(tar, dtype=torch.float32)).norm(dim=-1)
    assert abs(float((d <= env.cfg.tau).float().mean()) - a.success) <= 2 / cfg.eval_targets
    # stopped after 2 iterations and continued: the same average and the same best
    cfg2 = PPOConfig(max_iterations=2, **kw)
    train_ppo(_loose_env(cfg2), 8, cfg2, seed=3, run_dir=tmp_path / "r", progress=False)
    r = train_ppo(_loose_env(cfg), 8, cfg, seed=3, run_dir=tmp_path / "r", progress=False)
    assert r.success == a.success
    for (Wa, _), (Wr, _) in zip(a.layers, r.layers, strict=True):
        np.testing.assert_array_equal(Wa, Wr)


def test_export_folds_normalisation(capsys):
    cfg = PPOConfig(max_iterations=1, **TINY)
    env = _env(cfg)
    res = train_ppo(env, 8, cfg, seed=0, progress=True)
    assert "] 1 " in capsys.readouterr().err  # the progress line goes to stderr
    obs = env.reset()[:50]
    with torch.no_grad():
        want = res.actor(obs).double().numpy()
    np.testing.assert_allclose(layers_forward(res.layers, obs.double().numpy()), want, atol=2e-4)
    assert [W.shape for W, _ in res.layers] == [(8, 14), (8, 8), (8, 8), (8, 8), (7, 8)]


@pytest.mark.parametrize("group", [1, 8])  # critic baseline, and advantages within groups
def test_ppo_learns_tiny_partition(group):
    torch.set_num_threads(1)
    cfg = PPOConfig(
        max_iterations=25,
        batch_size=2048,
        num_steps=1,
        update_epochs=4,
        num_minibatches=2,
        critic_width=32,
        eval_targets=512,
        init_log_std=-2.0,
        alpha_adapt=1.0,
        group_size=group,
    )
    env = TorchReachEnv(
        load_robot("panda"),
        256,
        0,
        cfg.num_envs,
        ReachConfig(episode_steps=1),
        seed=0,
        bank_size=20000,
        group=group,
    )
    res = train_ppo(env, 16, cfg, seed=0, progress=False)
    first = res.history[0]["median_distance"]
    assert res.median_distance < 0.25 * first, (first, res.median_distance)
