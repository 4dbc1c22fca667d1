"""Batched PPO (star.learning.ppo.batched): many runs as one tensor program, each run its
own gradient, optimiser row, options, log and checkpoint."""

import csv
from dataclasses import replace

import numpy as np
import pytest
import torch

from star.kinematics.robots import load_robot
from star.learning.actor import one_shot_checks
from star.learning.envs import ReachConfig, TorchReachEnv
from star.learning.flat_adam import FlatAdam, RowAdam
from star.learning.ppo import PPOConfig
from star.learning.ppo.batched import Stack, batch_loss, collect, train_ppo_batched
from star.learning.ppo.checkpoint import start
from star.learning.ppo.estimates import gaussian_log_prob
from star.learning.ppo.loop import new_run
from star.learning.presets import default_ppo_config


def _star(**kw):
    """The "star" preset's PPO (star.learning.presets) at test sizes."""
    sizes = dict(batch_size=512, num_steps=4, update_epochs=2, num_minibatches=2,
                 eval_targets=256, checkpoint_every=1)  # fmt: skip
    return replace(default_ppo_config(), **{**sizes, **kw})


def _envs(cfg, partitions, robot="drv90l", P=16):
    arm = load_robot(robot)
    reach = ReachConfig(episode_steps=1)
    return [
        TorchReachEnv(arm, P, i, cfg.num_envs, reach, bank_size=3000, group=cfg.group_size)
        for i in partitions
    ]


def _runs(cfg, partitions):
    runs = []
    for seed, env in enumerate(_envs(cfg, partitions)):
        run = new_run(env, 8, cfg, seed, None)
        start(run, None, None)
        runs.append(run)
    return runs


def test_the_stack_computes_what_each_actor_computes():
    torch.set_num_threads(1)
    cfg = _star()
    runs = _runs(cfg, [0, 5, 11])
    for i, run in enumerate(runs):  # three different actors
        with torch.no_grad():
            for p in run.actor.net.parameters():
                p.add_(0.1 * (i + 1) * torch.randn_like(p))
    stack = Stack.build(runs)
    obs = torch.stack([r.env.reset() for r in runs])
    with torch.no_grad():
        got = stack.actors.forward(stack.actors.inputs(obs))
        for g, run in enumerate(runs):
            torch.testing.assert_close(got[g], run.actor.forward_u(obs[g]), atol=2e-6, rtol=1e-5)
    o, tar = stack.checks
    d = stack.actors.distances(o, tar, chunk=100)  # chunks that do not divide the rows
    for g, run in enumerate(runs):
        want = one_shot_checks([run.actor], run.env, run.ev_start, run.ev_tar)[0]
        torch.testing.assert_close(d[g], want, atol=1e-6, rtol=1e-5)


def test_each_run_gets_its_own_gradient():
    """The batched loss's gradient in row g is the gradient of run g's own minibatch loss
    (its surrogate and its bound penalty), computed the single-run way."""
    torch.set_num_threads(1)
    cfg = _star()
    runs = _runs(cfg, [2, 9])
    with torch.no_grad():  # means beyond the limits, so that the penalty pulls
        runs[1].actor.net[-1].bias[1] = 1.5
    stack = Stack.build(runs)
    sb, batches = collect(runs, stack.actors, cfg)
    warm = torch.zeros(2, dtype=torch.bool)
    loss, *_ = batch_loss(runs, stack.actors, cfg, sb, warm)
    stack.opt.zero_grad()
    loss.backward()
    for g, (run, b) in enumerate(zip(runs, batches, strict=True)):
        actor = run.actor
        for p in actor.parameters():
            p.grad = None
        mean_u = actor.forward_u(b.obs)
        ratio = (gaussian_log_prob(b.act, mean_u, actor.log_std.exp()) - b.logp).exp()
        clipped = ratio.clamp(1 - cfg.clip_coef, 1 + cfg.clip_coef)
        own = torch.max(-b.adv * ratio, -b.adv * clipped).mean()
        own = own + run.parts[3].loss(run, mean_u)  # PenaliseBounds
        own.backward()
        lins = [m for m in actor.net if isinstance(m, torch.nn.Linear)]
        for W, lin in zip(stack.actors.W, lins, strict=True):
            torch.testing.assert_close(W.grad[g], lin.weight.grad, atol=1e-6, rtol=1e-4)
        assert float(lins[-1].bias.grad.abs().sum()) > 0


def test_row_adam_rows_are_flat_adams():
    """Each row of a RowAdam steps as a FlatAdam of that row alone would: its own
    learning rate, step count and gradient clip (clipping in one row only)."""
    torch.manual_seed(0)
    rows, shapes = 3, [(4, 5), (4,), (2,)]
    init = [torch.randn(rows, *s) for s in shapes]
    stacked = [torch.nn.Parameter(t.clone()) for t in init]
    opt = RowAdam([{"params": stacked, "lr": [1e-2, 3e-3, 1e-1]}], rows, eps=1e-5)
    singles = []
    for r in range(rows):
        ps = [torch.nn.Parameter(t[r].clone()) for t in init]
        singles.append((ps, FlatAdam([{"params": ps, "lr": [1e-2, 3e-3, 1e-1][r]}], eps=1e-5)))
    for step in range(6):
        grads = [torch.randn(rows, *s) * torch.tensor([1.0, 50.0, 0.1]).view(-1, *[1] * len(s))
                 for s in shapes]  # fmt: skip
        opt.zero_grad()
        for p, gr in zip(stacked, grads, strict=True):
            p.grad.copy_(gr)
        norms = opt.clip_grad_norm_(0.5)
        opt.step()
        for r, (ps, single) in enumerate(singles):
            single.zero_grad()
            for p, gr in zip(ps, grads, strict=True):
                p.grad.copy_(gr[r])
            norm = single.clip_grad_norm_(ps, 0.5)
            single.step()
            torch.testing.assert_close(norms[r], norm, rtol=1e-5, atol=0)
            for p, q in zip(stacked, ps, strict=True):
                torch.testing.assert_close(p.data[r], q.data, rtol=1e-5, atol=1e-7)
        if step == 2:  # a row's state moves into a FlatAdam and back
            sd = opt.row_state_dict(1)
            singles[1][1].load_state_dict(sd)
            opt.load_row_state_dict(1, singles[1][1].state_dict())
    assert float(opt.steps[0]) == 6


def test_batched_training_learns_logs_checkpoints_and_continues(tmp_path):
    torch.set_num_threads(1)
    cfg = _star(max_iterations=30)
    dirs = [tmp_path / "a", tmp_path / "b"]
    res = train_ppo_batched(_envs(cfg, [0, 7]), 8, cfg, [0, 1], dirs, progress=False)
    assert [r.iterations for r in res] == [30, 30]
    for r in res:
        first, last = r.history[0]["median_distance"], r.history[-1]["median_distance"]
        assert last < 0.5 * first, (first, last)  # it learns
        assert len(r.layers) == 5 and r.layers[0][0].shape == (8, 13)
    assert not np.array_equal(res[0].layers[1][0], res[1].layers[1][0])
    for d in dirs:
        with open(d / "log.csv") as f:
            assert len(list(csv.DictReader(f))) == 30
        assert (d / "checkpoint.pt").is_file()
    # a longer run continues each from its own checkpoint
    more = replace(cfg, max_iterations=35)
    again = train_ppo_batched(_envs(more, [0, 7]), 8, more, [0, 1], dirs, progress=False)
    assert [r.iterations for r in again] == [35, 35]
    kept = [(h["iteration"], h["success"], h["median_distance"]) for h in res[0].history]
    assert [(h["iteration"], h["success"], h["median_distance"])
            for h in again[0].history[:30]] == kept  # fmt: skip


def test_each_run_stops_on_its_own_and_the_rest_go_on(tmp_path):
    """A run that meets stop_success leaves the batch; the others are stacked again."""
    torch.set_num_threads(1)
    cfg = _star(max_iterations=6, stop_success=0.5)
    envs = _envs(cfg, [0, 7, 12])
    res = train_ppo_batched(envs, 8, cfg, [0, 1, 2], progress=False)
    assert [r.iterations for r in res] == [6, 6, 6]  # none reaches 0.5 in 6
    easy = replace(cfg, stop_success=0.0)  # every check meets 0: all stop after one
    res = train_ppo_batched(_envs(easy, [0, 7, 12]), 8, easy, [0, 1, 2], progress=False)
    assert [r.iterations for r in res] == [1, 1, 1]


def test_what_it_cannot_batch_is_refused():
    cfg = PPOConfig(batch_size=512, num_steps=4)  # a critic: the paper's preset
    env = TorchReachEnv(load_robot("drv90l"), 16, 0, cfg.num_envs, ReachConfig(), bank_size=500)
    with pytest.raises(ValueError, match="one-shot task groups"):
        train_ppo_batched([env], 8, cfg, [0], progress=False)
    good = _star()
    with pytest.raises(ValueError, match="one seed, run_dir and init_actor per env"):
        train_ppo_batched(_envs(good, [0, 1]), 8, good, [0], progress=False)
