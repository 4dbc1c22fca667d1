"""Algorithm 2, lines 11-18: update_epochs passes over shuffled minibatches of the
clipped surrogate objective, the squared value error (x vf_coef) and the entropy bonus
(x ent_coef), one Adam step each (gradients clipped to max_grad_norm), and the
KL-adaptive learning rate."""

from __future__ import annotations

import math

import numpy as np
import torch

from star.learning.flat_adam import FlatAdam
from star.learning.ppo.config import PPOConfig
from star.learning.ppo.estimates import gaussian_log_prob
from star.learning.ppo.state import Batch, Run


def update(run: Run, b: Batch) -> dict[str, float]:
    """The clipped update over shuffled minibatches; its mean KL, clip fraction and
    losses."""
    cfg = run.cfg
    n_samples = len(b.logp)
    mb = n_samples // cfg.num_minibatches
    warm = run.it < cfg.critic_warmup
    logs: dict[str, list[float]] = {"kl": [], "clip": [], "v": [], "pg": []}
    for _epoch in range(cfg.update_epochs):
        perm = torch.randperm(n_samples)
        for s in range(0, mb * cfg.num_minibatches, mb):
            kl = _minibatch(run, b, perm[s : s + mb], warm, logs)
            if cfg.lr_schedule == "adaptive" and not warm:
                adapt_lr(run.opt, kl, cfg)
    return {
        "approx_kl": float(np.mean(logs["kl"])),
        "clip_fraction": float(np.mean(logs["clip"])),
        "value_loss": float(np.mean(logs["v"])) if run.uses_critic else math.nan,
        "policy_loss": float(np.mean(logs["pg"])),
    }


def _minibatch(
    run: Run, b: Batch, idx: torch.Tensor, warm: bool, logs: dict[str, list[float]]
) -> torch.Tensor:
    """One minibatch's step (lines 12-17); its approximate KL."""
    cfg, actor = run.cfg, run.actor
    # index_select: the same rows as b.obs[idx], a third of the time
    mean_u = actor.forward_u(b.obs.index_select(0, idx))
    logp = gaussian_log_prob(b.act.index_select(0, idx), mean_u, actor.log_std.exp())
    log_ratio = logp - b.logp.index_select(0, idx)
    ratio = log_ratio.exp()
    with torch.no_grad():
        kl = ((ratio - 1) - log_ratio).mean()
        logs["kl"].append(float(kl))
        logs["clip"].append(float(((ratio - 1).abs() > cfg.clip_coef).float().mean()))
    a = b.adv.index_select(0, idx)
    if cfg.norm_adv and run.uses_critic:  # group advantages are normalised per group
        a = (a - a.mean()) / (a.std() + 1e-8)
    pg_loss = torch.max(-a * ratio, -a * ratio.clamp(1 - cfg.clip_coef, 1 + cfg.clip_coef)).mean()
    if run.uses_critic:
        obs, ret = b.obs.index_select(0, idx), b.ret.index_select(0, idx)
        v_loss = 0.5 * (run.critic(obs) - ret).pow(2).mean()
    else:
        v_loss = torch.zeros(())
    loss = (0.0 if warm else pg_loss) + cfg.vf_coef * v_loss
    if cfg.ent_coef != 0:  # Table I's is 0: skip the term
        entropy = (0.5 + 0.5 * math.log(2 * math.pi) + actor.log_std).sum()
        loss = loss - cfg.ent_coef * entropy
    for part in run.parts:
        term = part.loss(run, mean_u)
        if term is not None:
            loss = loss + term
    run.opt.zero_grad()
    loss.backward()
    run.opt.clip_grad_norm_(run.params, cfg.max_grad_norm)
    run.opt.step()
    logs["v"].append(float(v_loss.detach()))
    logs["pg"].append(float(pg_loss.detach()))
    return kl


def adapt_lr(opt: FlatAdam, kl: torch.Tensor, cfg: PPOConfig) -> None:
    """The KL-adaptive learning rate: down 1.5x above 2 desired_kl, up below half."""
    lr = opt.param_groups[0]["lr"]
    if kl > 2.0 * cfg.desired_kl:
        lr = max(cfg.lr_min, lr / 1.5)
    elif kl < cfg.desired_kl / 2.0:
        lr = min(cfg.lr_max, lr * 1.5)
    for g in opt.param_groups:
        g["lr"] = lr * g["scale"]


__all__ = ["adapt_lr", "update"]
