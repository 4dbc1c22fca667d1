"""The estimates of Algorithm 2: a Gaussian policy's log-density, GAE advantages and
returns (lines 7-9), advantages within task groups (the critic-free option), and how
much of the returns' variance the critic explains."""

from __future__ import annotations

import math

import torch


def gaussian_log_prob(x: torch.Tensor, mean: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
    """Log density of x under independent normals, summed over the last axis.

    The expression of torch.distributions.Normal.log_prob (bit-equal results), without
    building a distribution object twice per minibatch: about 4% of an iteration.
    """
    log_density = -((x - mean) ** 2) / (2 * std**2) - std.log() - math.log(math.sqrt(2 * math.pi))
    return log_density.sum(-1)


def gae_advantages(
    rew: torch.Tensor,
    val: torch.Tensor,
    done: torch.Tensor,
    last_val: torch.Tensor,
    gamma: float,
    lam: float,
) -> torch.Tensor:
    """GAE (Algorithm 2, lines 7-8) over a (T, N) rollout.

    delta_t = r_t + gamma V(s_{t+1}) (1 - done_t) - V(s_t);
    A_t = delta_t + gamma lam (1 - done_t) A_{t+1}. done_t marks a task that
    ended at step t (its s_{t+1} is the next task's first state, not used);
    last_val is V of the state after the rollout. Returns are A + V.
    """
    T = rew.shape[0]
    adv = torch.zeros_like(rew)
    gae = torch.zeros_like(last_val)
    for t in reversed(range(T)):
        nxt = last_val if t == T - 1 else val[t + 1]
        nonterm = 1.0 - done[t]
        delta = rew[t] + gamma * nxt * nonterm - val[t]
        gae = delta + gamma * lam * nonterm * gae
        adv[t] = gae
    return adv


def group_advantages(rew: torch.Tensor, group: int) -> torch.Tensor:
    """Advantages of one-step tasks tried `group` times each: (r - group mean) / group std.

    rew is (T, N) with environments j, j + N/group, ... holding one task (as
    TorchReachEnv(group=...) lays them out). A group whose rewards are all equal
    gets zeros. Scale-free per task: a task whose rewards are all ~1e-20 pulls as
    hard as one near 1.
    """
    T, N = rew.shape
    g = rew.reshape(T, group, N // group)
    dev = g - g.mean(1, keepdim=True)
    sd = g.std(1, keepdim=True)
    return torch.where(sd > 0, dev / sd.clamp_min(1e-38), 0.0).reshape(T, N)


def explained_variance(y_pred: torch.Tensor, y: torch.Tensor) -> float:
    """1 - Var(y - y_pred) / Var(y): the share of the returns' variance the critic's
    values explain (NaN for constant returns)."""
    var_y = torch.var(y)
    return float("nan") if var_y == 0 else float(1 - torch.var(y - y_pred) / var_y)


__all__ = ["explained_variance", "gae_advantages", "gaussian_log_prob", "group_advantages"]
