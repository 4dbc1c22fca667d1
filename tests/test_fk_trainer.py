"""The FK trainer (beyond the paper): what it reports is the actor it returns."""

import numpy as np
import torch

from star.kinematics.robots import load_robot
from star.learning.actor import held_out_tasks, one_shot_check
from star.learning.envs import TorchReachEnv
from star.learning.fk_trainer import FKConfig, train_fk
from star.learning.spec import default_reach_config


def _env():
    return TorchReachEnv(load_robot("panda"), 8, 2, 1, default_reach_config(), bank_size=2000)


def _check(res, env, n):
    starts, targets = held_out_tasks(env, n, 0)
    d = one_shot_check(res.actor, env, starts, targets)
    return float((d <= 0.005).float().mean()), float(d.median())


def test_a_time_capped_run_reports_the_actor_it_returns():
    """Issue 13: a run stopped by --max-seconds reported the success of its last check,
    not of the weights it stored (0.296 printed, 0.003 stored)."""
    torch.set_num_threads(1)
    env = _env()
    # checks every 7 steps; the clock stops it between two of them
    cfg = FKConfig(max_steps=10**6, max_seconds=1.5, eval_every=7, eval_targets=256, batch_size=256)
    res = train_fk(env, 8, cfg, seed=0, progress=False)
    assert 0 < res.steps < cfg.max_steps
    success, med = _check(res, env, 256)
    assert res.success == success and np.isclose(res.median_distance, med)


def test_a_step_capped_run_returns_its_last_weights():
    torch.set_num_threads(1)
    env = _env()
    cfg = FKConfig(max_steps=30, eval_every=10, eval_targets=256, batch_size=256)
    a = train_fk(env, 8, cfg, seed=0, progress=False)
    b = train_fk(_env(), 8, cfg, seed=0, progress=False)
    assert a.steps == 30
    for (Wa, _), (Wb, _) in zip(a.layers, b.layers, strict=True):
        np.testing.assert_array_equal(Wa, Wb)  # deterministic, and the last iterate
    assert (a.success, a.median_distance) == _check(a, env, 256)
