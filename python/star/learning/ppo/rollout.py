"""Algorithm 2, lines 3-10: a rollout of num_steps steps in every environment, with its
advantages: GAE over the critic's values (the paper), or, with task groups, each
action's reward against its own group's (no critic)."""

from __future__ import annotations

import torch

from star.learning.ppo.config import PPOConfig
from star.learning.ppo.estimates import gae_advantages, gaussian_log_prob, group_advantages
from star.learning.ppo.state import Batch, Run


def noise(cfg: PPOConfig, N: int, n: int) -> torch.Tensor:
    """One step's exploration noise eps ~ N(0, 1), (N, n); antithetic task groups: the
    second half the first half's negated."""
    if cfg.groups is not None and cfg.groups.antithetic:
        eps = torch.randn(N // 2, n)
        return torch.cat([eps, -eps])
    return torch.randn(N, n)


def collect(run: Run, next_obs: torch.Tensor) -> tuple[Batch, torch.Tensor]:
    """num_steps steps of every environment, with advantages; the batch and the next
    observation."""
    if not run.uses_critic and run.env.cfg.episode_steps == 1 and not run.relative:
        return collect_one_shot(run)
    return collect_steps(run, next_obs)


def _buffers(run: Run) -> dict[str, torch.Tensor]:
    """The rollout's storage, allocated once: every step overwrites its slice."""
    if not run.buffers:
        T, N, n, env = run.cfg.num_steps, run.env.num_envs, run.env.dof, run.env
        run.buffers = {
            "obs": torch.zeros(T, N, env.obs_dim),
            "act": torch.zeros(T, N, n),
            **{k: torch.zeros(T, N) for k in ("logp", "rew", "done", "val")},
        }
    return run.buffers


@torch.no_grad()
def collect_steps(run: Run, next_obs: torch.Tensor) -> tuple[Batch, torch.Tensor]:
    """collect step by step (tasks of several steps, or a critic)."""
    cfg, env, actor, critic = run.cfg, run.env, run.actor, run.critic
    T, N, n = cfg.num_steps, env.num_envs, env.dof
    b = _buffers(run)
    roll_d = []
    for t in range(T):  # line 4: a_t from pi(a | s_t)
        b["obs"][t] = next_obs
        mean_u = actor.forward_u(next_obs)
        std = actor.log_std.exp()
        u = mean_u + std * noise(cfg, N, n)
        b["logp"][t] = gaussian_log_prob(u, mean_u, std)
        b["act"][t] = u
        if run.uses_critic:
            b["val"][t] = critic(next_obs)
        next_obs, r, term, trunc, info = env.step(actor.centre + actor.half_range * u)
        # A truncated task is bootstrapped from the state it ended in.
        if run.uses_critic and trunc.any():
            r = r + cfg.gamma * trunc.float() * critic(info["final_obs"])
        b["rew"][t] = r
        b["done"][t] = (term | trunc).float()
        roll_d.append(info["distance"])
    if run.uses_critic:  # lines 7-9
        last = critic(next_obs)
        adv = gae_advantages(b["rew"], b["val"], b["done"], last, cfg.gamma, cfg.gae_lambda)
        ret = adv + b["val"]
    else:  # one-step tasks: compare each action with its group
        adv = group_advantages(b["rew"], cfg.group_size)
        ret = b["rew"]
    batch = Batch(
        b["obs"].reshape(T * N, -1),
        b["act"].reshape(T * N, n),
        b["logp"].reshape(-1),
        adv.reshape(-1),
        ret.reshape(-1),
        b["val"].reshape(-1),
        torch.cat(roll_d),
    )
    return batch, next_obs


@torch.no_grad()
def collect_one_shot(run: Run) -> tuple[Batch, torch.Tensor]:
    """collect for one-step tasks compared within their groups (`star train`'s default):
    no action changes a later task, so the num_steps steps run as one batch, with the
    same draws and the same numbers as step by step, in about a fifth of the time."""
    cfg, env, actor = run.cfg, run.env, run.actor
    T, N, n = cfg.num_steps, env.num_envs, env.dof
    obs, tar = env.one_shot_tasks(T)
    mean_u = actor.forward_u(obs.view(T * N, -1)).view(T, N, n)
    std = actor.log_std.exp()
    u = mean_u + std * torch.stack([noise(cfg, N, n) for _ in range(T)])
    d, r = env.score(actor.centre + actor.half_range * u, tar)
    batch = Batch(
        obs.view(T * N, -1),
        u.view(T * N, n),
        gaussian_log_prob(u, mean_u, std).view(-1),
        group_advantages(r, cfg.group_size).reshape(-1),
        r.reshape(-1),
        torch.zeros(T * N),
        d.reshape(-1),
    )
    return batch, env.obs()


__all__ = ["collect", "collect_one_shot", "collect_steps", "noise"]
