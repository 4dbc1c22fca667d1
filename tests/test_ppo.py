"""PPO (Algorithm 2): GAE, export folding, determinism, resume, logging, learning."""

import csv
import os

import numpy as np
import pytest
import torch

from star.kinematics.robots import load_robot
from star.learning.actor import (
    bank_distances,
    joint_sensitivity,
    one_shot_check,
    one_shot_checks,
    rollout_checks,
)
from star.learning.envs import ReachConfig, TorchReachEnv
from star.learning.ppo import (
    AlphaAdapt,
    BoundPenalty,
    HardTasks,
    PPOConfig,
    StdSteering,
    TaskGroups,
    WeightAverage,
    gae_advantages,
    gaussian_log_prob,
    group_advantages,
    train_ppo,
)
from star.learning.ppo.loop import new_run
from star.learning.ppo.rollout import collect, collect_steps
from star.pool import layers_forward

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


def test_the_record_keeps_the_keys_pools_store():
    """to_dict is the flat record of pool.json's train_config.ppo (the 40 keys, in their
    order); from_dict reads it back, an option off where its switch is."""
    from star.learning.ppo import RECORD_KEYS
    from star.learning.presets import default_ppo_config

    paper, star = PPOConfig(), default_ppo_config()
    assert list(paper.to_dict()) == list(RECORD_KEYS) and len(RECORD_KEYS) == 40
    off = paper.to_dict()
    assert (off["group_size"], off["std_feedback"], off["ema_decay"], off["keep_best"]) == (
        1, 0.0, 0.0, False)  # fmt: skip
    assert (off["max_seconds"], off["stop_success"]) == (None, None)  # JSON has no inf
    for cfg in (paper, star):
        assert PPOConfig.from_dict(cfg.to_dict()) == cfg
    assert PPOConfig.from_dict({}) == paper  # a missing key keeps Table I's value
    rec = star.to_dict()
    assert (rec["std_joint_ratio"], rec["hard_task_share"], rec["bound_coef"]) == (
        10.0,
        0.5,
        1000.0,
    )
    # an option switched off by its switch; what only it reads is left at its default
    no_alpha = star.updated({"alpha_adapt": 0.0})
    assert no_alpha.alpha is None and no_alpha.to_dict()["alpha_stat"] == "median"
    assert star.updated({"group_size": 1}).groups is None
    with pytest.raises(ValueError, match="not PPOConfig record keys"):
        PPOConfig.from_dict({"lr": 1e-4})
    with pytest.raises(ValueError, match="even group_size"):
        PPOConfig.from_dict({"antithetic": True})


def test_one_place_checks_the_options():
    for bad, match in [
        (dict(groups=TaskGroups(1)), "group_size"),
        (dict(groups=TaskGroups(3, antithetic=True)), "even group_size"),
        (dict(groups=TaskGroups(7)), "must divide the 2048"),
        (dict(average=WeightAverage(1.0)), "ema_decay"),
        (dict(alpha=AlphaAdapt(3.0, stat="max")), "alpha_stat"),
        (dict(bound=BoundPenalty(-1.0)), "bound_coef"),
        (dict(hard_tasks=HardTasks(0.5, power=0.0), actor_inputs="target"), "hard_task_power"),
        (dict(lr_schedule="cosine"), "lr_schedule"),
        (dict(num_minibatches=0), "num_minibatches"),
    ]:
        with pytest.raises(ValueError, match=match):
            PPOConfig(**bad).check()
    with pytest.raises(ValueError, match="needs one-shot tasks"):
        PPOConfig(groups=TaskGroups(8)).check(episode_steps=15)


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
    cfg = PPOConfig(groups=TaskGroups(4), num_steps=1, batch_size=64)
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


def test_a_warm_start_never_continues_another_starts_checkpoint(tmp_path):
    """A folder holding a stopped run from another warm start (a partition trained
    another way before) is set aside, not continued: the run equals a fresh one."""
    cfg = PPOConfig(max_iterations=2, **TINY)
    torch.set_num_threads(1)

    def nudge(by):
        def init(actor):
            with torch.no_grad():
                actor.net[-1].bias.add_(by)

        return init

    train_ppo(_env(cfg), 8, cfg, seed=3, run_dir=tmp_path / "d", init_actor=nudge(0.1),
              progress=False)  # fmt: skip
    again = train_ppo(_env(cfg), 8, cfg, seed=3, run_dir=tmp_path / "d", init_actor=nudge(0.2),
                      progress=False)  # fmt: skip
    fresh = train_ppo(_env(cfg), 8, cfg, seed=3, run_dir=tmp_path / "f", init_actor=nudge(0.2),
                      progress=False)  # fmt: skip
    assert (tmp_path / "d" / "checkpoint.superseded.pt").is_file()
    assert (tmp_path / "d" / "log.superseded.csv").is_file()
    assert again.iterations == fresh.iterations == 2
    for (Wa, ba), (Wf, bf) in zip(again.layers, fresh.layers, strict=True):
        np.testing.assert_array_equal(Wa, Wf)
        np.testing.assert_array_equal(ba, bf)
    # the same warm start continues its own checkpoint
    cfg3 = PPOConfig(max_iterations=3, **TINY)
    more = train_ppo(_env(cfg3), 8, cfg3, seed=3, run_dir=tmp_path / "f", init_actor=nudge(0.2),
                     progress=False)  # fmt: skip
    assert more.iterations == 3 and not (tmp_path / "f" / "checkpoint.superseded.pt").exists()


def test_weight_average_and_best_actor_resume_exactly(tmp_path):
    torch.set_num_threads(1)
    # a learning rate far too high, so the held-out success jumps up and down
    kw = dict(
        TINY,
        average=WeightAverage(0.5),
        keep_best=True,
        learning_rate=0.05,
        lr_schedule="constant",
    )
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
    from star.kinematics.task_space import sample_targets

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


def test_joint_std_ratio_needs_steering():
    cfg = PPOConfig(max_iterations=1, **TINY, std=StdSteering(2.0, joint_ratio=0.5))
    with pytest.raises(ValueError, match="std_joint_ratio"):
        train_ppo(_env(cfg), 8, cfg, progress=False)
    # a record asking for a joint ratio without the steered std
    with pytest.raises(ValueError, match="needs the steered std"):
        PPOConfig.from_dict({"std_joint_ratio": 4.0})


def _group_env(cfg, group):
    reach = ReachConfig(episode_steps=1)
    panda = load_robot("panda")
    return TorchReachEnv(panda, 64, 1, cfg.num_envs, reach, bank_size=4000, group=group)


def test_joint_sensitivity_matches_finite_differences():
    cfg = PPOConfig(max_iterations=1, **TINY)
    env = _env(cfg)
    a = train_ppo(env, 8, cfg, seed=0, progress=False).actor
    rng = np.random.default_rng(1)
    starts = torch.as_tensor(env.robot.sample_q(300, rng), dtype=torch.float32)
    targets = env.bank.draw(300, rng)
    targets = torch.as_tensor(targets, dtype=torch.float32)
    got = joint_sensitivity(a, env, starts, targets).numpy()
    # central differences in float64 at the same (clipped) mean actions
    p0 = env.robot.fk(starts)
    with torch.no_grad():
        obs = torch.cat([starts, p0, targets, (p0 - targets).norm(dim=-1, keepdim=True)], -1)
        q = torch.maximum(torch.minimum(a(obs), env.hi), env.lo).double().numpy()
    lo, hi = load_robot("panda").joint_limits
    want = []
    for j in range(7):
        dq = np.zeros(7)
        dq[j] = 1e-6
        speed = np.linalg.norm(env.robot.fk(q + dq) - env.robot.fk(q - dq), axis=1) / 2e-6
        want.append(np.median(speed * (hi[j] - lo[j]) / 2))
    np.testing.assert_allclose(got, want, rtol=1e-3, atol=1e-6)
    assert got[6] < 1e-4 * got.max()  # the flange roll does not move the flange point


def test_gaussian_log_prob_is_torchs_bit_for_bit():
    g = torch.Generator().manual_seed(0)
    mean, x = torch.randn(300, 7, generator=g), torch.randn(300, 7, generator=g)
    std = torch.rand(7, generator=g) * 0.1 + 1e-3
    want = torch.distributions.Normal(mean, std).log_prob(x).sum(-1)
    assert torch.equal(gaussian_log_prob(x, mean, std), want)


def test_one_pass_check_of_several_actors_equals_separate_checks():
    cfg = PPOConfig(max_iterations=1, **TINY)
    env = _env(cfg)
    a = train_ppo(env, 8, cfg, seed=0, progress=False).actor
    b = train_ppo(env, 8, cfg, seed=1, progress=False).actor
    rng = np.random.default_rng(3)
    starts = torch.as_tensor(env.robot.sample_q(100, rng), dtype=torch.float32)
    targets = torch.as_tensor(env.bank.draw(100, rng), dtype=torch.float32)
    da, db = one_shot_checks([a, b], env, starts, targets)
    torch.testing.assert_close(da, one_shot_check(a, env, starts, targets), rtol=0, atol=1e-7)
    torch.testing.assert_close(db, one_shot_check(b, env, starts, targets), rtol=0, atol=1e-7)
    assert not torch.allclose(da, db)  # two different actors, two different answers


def test_prioritised_target_draws():
    from star.learning.envs import TargetBank

    bank = TargetBank(load_robot("panda"), 64, 1, 1000, seed=0)
    rng = np.random.default_rng(0)
    assert len({tuple(x) for x in bank.draw(400, rng)}) > 300  # uniform by default
    w = np.zeros(1000)
    w[17] = 1.0
    bank.set_priority(w, 0.25)
    got = bank.draw(400, rng)
    hits = np.all(got == bank.xyz[17], axis=1)
    assert hits.sum() >= 100 and np.all(hits[-100:])  # the prioritised quarter
    w[[3, 999]] = [2.0, 1.0]  # proportional, the last target included
    bank.set_priority(w, 1.0)
    got = bank.draw(40000, rng)
    freq = [np.all(got == bank.xyz[i], axis=1).mean() for i in (3, 17, 999)]
    np.testing.assert_allclose(freq, [0.5, 0.25, 0.25], atol=0.01)
    with pytest.raises(ValueError, match="non-negative"):
        bank.set_priority(-w, 0.5)
    with pytest.raises(ValueError, match="share 1.5"):
        bank.set_priority(w, 1.5)
    bank.set_priority(None)
    assert len({tuple(x) for x in bank.draw(400, rng)}) > 300


def test_hard_task_share_needs_a_target_only_actor():
    cfg = PPOConfig(max_iterations=1, **TINY, hard_tasks=HardTasks(0.5))
    with pytest.raises(ValueError, match="needs actor_inputs 'target'"):
        train_ppo(_env(cfg), 8, cfg, progress=False)


def test_joint_std_and_hard_tasks_without_a_critic_resume_exactly(tmp_path):
    torch.set_num_threads(1)
    kw = dict(
        TINY,
        num_steps=1,
        groups=TaskGroups(8),
        std=StdSteering(2.0, joint_ratio=4.0),
        init_log_std=-2.0,
        alpha=AlphaAdapt(1.0),
        actor_inputs="target",
        hard_tasks=HardTasks(0.5),
    )
    cfg = PPOConfig(max_iterations=30, **kw)
    a = train_ppo(_group_env(cfg, 8), 8, cfg, seed=3, run_dir=tmp_path / "a", progress=False)
    rel = (a.actor.log_std - a.actor.log_std.min()).detach().numpy()
    # the flange roll (no effect on the position) gets the widest std the ratio allows
    assert abs(rel[6] - np.log(4.0)) < 0.05, rel
    assert rel[:4].min() < 0.05  # the big joints keep the narrow std
    rows = list(csv.DictReader(open(tmp_path / "a" / "log.csv")))
    assert all(x["explained_variance"] == "nan" for x in rows)  # no critic with groups
    ck = torch.load(tmp_path / "a" / "checkpoint.pt", weights_only=False)
    n_opt = sum(len(g["params"]) for g in ck["optimizer"]["param_groups"])
    assert n_opt == sum(1 for p in a.actor.parameters() if p.requires_grad)
    # prioritised draws follow the policy's current errors on the bank
    d = bank_distances(a.actor, _group_env(cfg, 8))
    assert d.shape == (4000,) and float(d.min()) >= 0
    # stopped at 12 (between two sensitivity and priority updates) and continued: the
    # same weights
    cfg12 = PPOConfig(max_iterations=12, **kw)
    train_ppo(_group_env(cfg12, 8), 8, cfg12, seed=3, run_dir=tmp_path / "r", progress=False)
    r = train_ppo(_group_env(cfg, 8), 8, cfg, seed=3, run_dir=tmp_path / "r", progress=False)
    for (Wa, _), (Wr, _) in zip(a.layers, r.layers, strict=True):
        np.testing.assert_array_equal(Wa, Wr)


@pytest.mark.parametrize("antithetic", [False, True])
def test_one_shot_rollout_in_one_batch_equals_the_step_loop(antithetic):
    """collect's batched path for one-step task groups gives the step loop's batch,
    and leaves both random generators where the loop leaves them."""
    torch.set_num_threads(1)
    groups = TaskGroups(4, antithetic=antithetic)
    cfg = PPOConfig(**dict(TINY, batch_size=384, num_steps=3, groups=groups))
    runs = [new_run(_group_env(cfg, 4), 8, cfg, 5, None) for _ in "ab"]
    (fast, slow), obs_f, obs_s = runs, runs[0].env.reset(), runs[1].env.reset()
    assert not fast.uses_critic  # so collect takes the batched path
    for _ in range(2):
        state = torch.get_rng_state()
        bf, obs_f = collect(fast, obs_f)
        after = torch.get_rng_state()
        torch.set_rng_state(state)
        bs, obs_s = collect_steps(slow, obs_s)
        assert not fast.buffers  # the step loop's storage: the batched path ran
        assert torch.equal(after, torch.get_rng_state())
        assert fast.env.rng.bit_generator.state == slow.env.rng.bit_generator.state
        assert torch.equal(obs_f, obs_s)
        for k in ("obs", "act", "logp", "adv", "ret", "val", "distances"):
            assert torch.equal(getattr(bf, k), getattr(bs, k)), k


@pytest.mark.parametrize("coef", [0.0, 1000.0])
def test_bound_penalty_pulls_a_mean_back_inside_the_limits(coef):
    torch.set_num_threads(1)
    cfg = PPOConfig(max_iterations=10, **TINY, bound=BoundPenalty(coef) if coef else None)

    def beyond_the_limit(actor):  # joint 2's mean starts at 1.5 half ranges from centre
        with torch.no_grad():
            actor.net[-1].bias[1] = 1.5

    res = train_ppo(_env(cfg), 8, cfg, seed=0, progress=False, init_actor=beyond_the_limit)
    obs = _env(cfg).reset()
    with torch.no_grad():
        u = res.actor.forward_u(obs)[:, 1]
    if coef:
        assert float(u.max()) < 1.05, float(u.max())
    else:  # without the penalty nothing pulls it back
        assert float(u.min()) > 1.3, float(u.min())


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
        alpha=AlphaAdapt(1.0),
        groups=TaskGroups(group) if group > 1 else None,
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


def _relative_env(cfg, episode_steps=20):
    return TorchReachEnv(
        load_robot("panda"),
        1,
        0,
        cfg.num_envs,
        ReachConfig(episode_steps=episode_steps),
        seed=0,
        bank_size=4000,
        mapping="relative",
        max_step=0.25,
    )


def test_relative_mapping_learns_to_approach_targets():
    """PPO on the relative mapping (the baselines'): many steps per task, a critic."""
    torch.set_num_threads(1)
    cfg = PPOConfig(
        max_iterations=20,
        batch_size=2048,
        num_steps=8,
        gamma=0.95,
        update_epochs=4,
        num_minibatches=2,
        critic_width=32,
        eval_targets=256,
        init_log_std=-1.0,
    )
    res = train_ppo(_relative_env(cfg), 32, cfg, seed=0, progress=False)
    first, last = res.history[0]["median_distance"], res.history[-1]["median_distance"]
    assert last < 0.75 * first, (first, last)
    lo, hi = res.layers[-1][1].min(), res.layers[-1][1].max()
    assert -0.25 < lo and hi < 0.25  # outputs are joint changes around zero, not angles


def test_relative_check_is_the_runtime_rollout():
    """rollout_checks (torch, training) and star.paper.baselines.kinematic_rollout (the C++
    core's float32 network, what the bench deploys) give the same final distances."""
    from star.paper.baselines import kinematic_rollout

    cfg = PPOConfig(max_iterations=2, **TINY)
    env = _relative_env(cfg, episode_steps=6)
    res = train_ppo(env, 16, cfg, seed=0, progress=False)
    rng = np.random.default_rng(4)
    q0 = env.robot.sample_q(200, rng)
    tar = env.robot.fk(env.robot.sample_q(200, rng))
    (d,) = rollout_checks(
        [res.actor],
        env,
        torch.as_tensor(q0, dtype=torch.float32),
        torch.as_tensor(tar, dtype=torch.float32),
    )
    want = kinematic_rollout(env.robot, res.layers, 0.25, q0, tar, 6)
    assert np.median(want) > 0.05  # a barely trained network: the tasks are not done
    np.testing.assert_allclose(d.numpy(), want, atol=2e-4)


@pytest.mark.parametrize("bad", [dict(std=StdSteering(2.0)), dict(actor_inputs="target")])
def test_relative_mapping_refuses_one_shot_options(bad):
    cfg = PPOConfig(max_iterations=1, **TINY, **bad)
    with pytest.raises(ValueError, match="relative mapping"):
        train_ppo(_relative_env(cfg), 8, cfg, seed=0, progress=False)


def test_a_checkpoint_of_another_width_is_a_clear_error(tmp_path):
    cfg = PPOConfig(max_iterations=1, **TINY)
    train_ppo(_env(cfg), 8, cfg, seed=0, run_dir=tmp_path, progress=False)
    with pytest.raises(ValueError, match="K=8, not 12.*cannot be continued"):
        train_ppo(_env(cfg), 12, cfg, seed=0, run_dir=tmp_path, progress=False)


class _RunsOnLoad:
    """A pickled object that would run code when a full unpickler builds it."""

    def __reduce__(self):
        return (os.system, ("touch pwned",))


@pytest.mark.parametrize("kind", ["code", "junk", "not-ours"])
def test_a_hostile_or_foreign_checkpoint_is_refused_without_running_it(tmp_path, kind):
    cfg = PPOConfig(max_iterations=1, **TINY)
    ck = tmp_path / "checkpoint.pt"
    if kind == "code":
        torch.save({"actor": _RunsOnLoad()}, ck)
    elif kind == "junk":
        ck.write_bytes(b"\x80\x04not a checkpoint at all")
    else:
        torch.save({"weights": torch.zeros(3)}, ck)
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        with pytest.raises(ValueError, match="not a STAR training checkpoint"):
            train_ppo(_env(cfg), 8, cfg, seed=0, run_dir=tmp_path, progress=False)
    finally:
        os.chdir(cwd)
    assert not (tmp_path / "pwned").exists()


def test_critic_warmup_leaves_a_warm_started_actor_as_it_was():
    """During critic_warmup only the critic learns; after it the actor moves."""
    from star.learning.transfer import widen_layers

    base = PPOConfig(max_iterations=1, **TINY)
    start = train_ppo(_relative_env(base, 6), 8, base, seed=1, progress=False).layers

    def run(iterations, warmup):
        cfg = PPOConfig(max_iterations=iterations, critic_warmup=warmup, **TINY)
        res = train_ppo(
            _relative_env(cfg, 6),
            16,
            cfg,
            seed=0,
            progress=False,
            init_actor=lambda a: a.import_layers(widen_layers(start, a.export_layers())),
        )
        return res.actor.export_layers()

    wide = widen_layers(start, run(0, 0))  # the warm start itself, widened
    during = run(2, 2)
    after = run(3, 2)
    for (W, b), (Wd, bd) in zip(wide, during, strict=True):
        np.testing.assert_allclose(Wd, W, atol=1e-6)
        np.testing.assert_allclose(bd, b, atol=1e-6)
    moved = [not np.allclose(Wa, W, atol=1e-6) for (W, _), (Wa, _) in zip(wide, after, strict=True)]
    assert any(moved)
