"""train_ppo: Algorithm 2's loop, top to bottom; the research options hook into it as
strategies (star.learning.ppo.strategies), each at its step.

    set up     seeded actor and critic, Adam, the held-out check pairs
    repeat     steer (options)  ->  rollout + advantages (lines 3-10)
               ->  clipped update (lines 11-18)  ->  average (option)
               ->  held-out check, log row, checkpoint  ->  stop?
    return     the last iterate, or the average, or the best checked (options)
"""

from __future__ import annotations

import hashlib
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch
from torch import nn

from star.learning.actor import Actor, Critic, Normaliser, held_out_tasks, measure_normaliser
from star.learning.envs import TorchReachEnv
from star.learning.flat_adam import FlatAdam
from star.learning.ppo.checkpoint import save_checkpoint, start
from star.learning.ppo.config import PPOConfig
from star.learning.ppo.estimates import explained_variance
from star.learning.ppo.log import append_row, progress_text
from star.learning.ppo.rollout import collect
from star.learning.ppo.state import Batch, Candidate, Run
from star.learning.ppo.strategies import build_strategies
from star.learning.ppo.update import update
from star.progress import ProgressBar


@dataclass
class PPOResult:
    actor: Actor
    layers: list[tuple[np.ndarray, np.ndarray]]
    iterations: int
    seconds: float  # wall-clock training time, summed over resumed segments
    success: float  # held-out kinematic one-shot success rate of the returned actor
    median_distance: float  # m
    history: list[dict[str, float]] = field(default_factory=list)


def train_ppo(
    env: TorchReachEnv,
    K: int,
    cfg: PPOConfig,
    seed: int = 0,
    run_dir: str | os.PathLike | None = None,
    progress: bool | str = True,
    init_actor: Callable[[Actor], None] | None = None,
) -> PPOResult:
    """Train one actor of width K on `env` (whose num_envs must equal cfg.num_envs).

    run_dir (optional) receives log.csv and checkpoint.pt; if a checkpoint is
    there the run continues from it. init_actor, if given, may modify the
    fresh actor before training (a warm start); it is not applied on resume.
    progress: a progress line on stderr; a string labels it (say, "partition 12").
    """
    cfg.check(env)
    # the run's own reach config: SteerAlpha (AlphaAdapt) sets its alpha as it trains,
    # which must not leak into the config the caller (or the next run) holds
    env.cfg = replace(env.cfg)
    run = new_run(env, K, cfg, seed, init_actor)
    ckpt_path, log_path = _run_files(run_dir)
    next_obs = start(run, ckpt_path, log_path)
    bar = _progress_bar(cfg, progress)
    t0 = time.monotonic()

    def elapsed() -> float:
        return run.seconds_before + time.monotonic() - t0

    while run.it < cfg.max_iterations and elapsed() < cfg.max_seconds:
        next_obs, row, current = iteration(run, next_obs, elapsed)
        append_row(log_path, row)
        if bar is not None:
            bar.update(run.it, progress_text(row))
        if run.it % cfg.checkpoint_every == 0:
            save_checkpoint(run, ckpt_path, elapsed())
        if current.success >= cfg.stop_success:
            break
    save_checkpoint(run, ckpt_path, elapsed())
    seconds = elapsed()
    out = returned(run)
    if bar is not None:
        done = f"done: {out.label}, success {out.success:.3f} median {1000 * out.median:.1f}mm"
        bar.update(run.it, done, force=True)
        bar.close()
    a = out.actor
    return PPOResult(a, a.export_layers(), run.it, seconds, out.success, out.median, run.history)


def iteration(
    run: Run, next_obs: torch.Tensor, elapsed: Callable[[], float]
) -> tuple[torch.Tensor, dict[str, float], Candidate]:
    """One iteration of Algorithm 2 with the options' hooks: the next observation, the
    log row (appended to run.history) and the actor the run would return now."""
    for part in run.parts:  # steer alpha, the std, the targets
        part.before_rollout(run)
    batch, next_obs = collect(run, next_obs)  # lines 3-10
    stats = update(run, batch)  # lines 11-18
    run.it += 1
    for part in run.parts:  # the weight average
        part.after_update(run)
    row, current = check(run, batch, stats, elapsed())  # held-out targets
    run.history.append(row)
    return next_obs, row, current


def _run_files(run_dir: str | os.PathLike | None) -> tuple[Path | None, Path | None]:
    """checkpoint.pt and log.csv in run_dir (made if missing), or None without one."""
    if not run_dir:
        return None, None
    Path(run_dir).mkdir(parents=True, exist_ok=True)
    return Path(run_dir) / "checkpoint.pt", Path(run_dir) / "log.csv"


def _progress_bar(cfg: PPOConfig, progress: bool | str) -> ProgressBar | None:
    if not progress:
        return None
    label = progress if isinstance(progress, str) else ""
    return ProgressBar(cfg.max_iterations, max_seconds=cfg.max_seconds, label=label)


def new_run(
    env: TorchReachEnv,
    K: int,
    cfg: PPOConfig,
    seed: int,
    init_actor: Callable[[Actor], None] | None,
) -> Run:
    """Seeded networks, optimiser, held-out pairs and the options' strategies (the order
    of the random draws fixes the run)."""
    torch.manual_seed(seed)
    actor, critic = _networks(env, K, cfg, seed)
    if init_actor is not None:
        init_actor(actor)
    start_sha256 = ""
    if init_actor is not None:
        state = b"".join(t.numpy().tobytes() for t in actor.state_dict().values())
        start_sha256 = hashlib.sha256(state).hexdigest()
    parts = build_strategies(cfg)
    for part in parts:
        part.prepare(actor)
    params, opt = _optimiser(actor, critic, cfg)
    ev_start, ev_tar = held_out_tasks(env, cfg.eval_targets, seed)
    run = Run(env, cfg, K, seed, actor, critic, opt, params, parts, ev_start, ev_tar,
              start_sha256=start_sha256)  # fmt: skip
    for part in parts:
        part.begin(run)
    return run


def _networks(env: TorchReachEnv, K: int, cfg: PPOConfig, seed: int) -> tuple[Actor, Critic]:
    """The actor (its output range the joint limits, or the relative step) and the
    critic, both reading observations normalised as measured on the env."""
    if env.mapping == "relative":  # the actor's range is the joint change per step
        step = cast(float, env.max_step)  # a relative env always has one
        lo, hi = np.full(env.dof, -step), np.full(env.dof, step)
    else:
        lo, hi = env.robot.joint_limits
    norm = measure_normaliser(env, seed=seed)
    actor = Actor(norm, K, lo, hi, cfg.init_log_std)
    critic = Critic(Normaliser(norm.mean, norm.std), cfg.critic_width)
    # a relative step depends on where the arm is, so only the absolute mapping starts
    # blind to the start
    if cfg.zero_init_nuisance and env.mapping != "relative":
        with torch.no_grad():
            for net in (actor.net, critic.net):
                first = cast(nn.Linear, net[0])
                first.weight[:, : env.dof + 3] = 0.0
                first.weight[:, -1] = 0.0
    if cfg.actor_inputs == "target":
        actor.mask_to_target()
    return actor, critic


def _optimiser(actor: Actor, critic: Critic, cfg: PPOConfig) -> tuple[list[nn.Parameter], FlatAdam]:
    """What Adam trains (the critic only where advantages need it) and Adam itself, the
    log-std at log_std_lr_scale times the learning rate."""
    # With task groups the critic is neither evaluated nor trained (about a third of an
    # iteration's time at K = 48).
    values = list(critic.parameters()) if cfg.groups is None else []
    params = [p for p in list(actor.parameters()) + values if p.requires_grad]
    groups: list[dict[str, Any]] = [
        {"params": [p for p in params if p is not actor.log_std], "scale": 1.0}
    ]
    if actor.log_std.requires_grad:
        groups.append({"params": [actor.log_std], "scale": cfg.log_std_lr_scale})
    for g in groups:
        g["lr"] = cfg.learning_rate * g["scale"]
    # torch.optim.Adam's numbers, bit for bit, in a few operations per step
    return params, FlatAdam(groups, eps=1e-5)


def check(
    run: Run,
    b: Batch,
    stats: dict[str, float],
    seconds: float,
    distances: list[torch.Tensor] | None = None,
) -> tuple[dict[str, float], Candidate]:
    """The held-out check of the iterate (and of what the options add, in one pass):
    this iteration's log row, and the actor the run would return now. distances, if
    given, are that pass's result, computed elsewhere (star.learning.ppo.batched)."""
    extra = [(part, part.checked_actor()) for part in run.parts]
    checked = [(part, a) for part, a in extra if a is not None]
    if distances is None:
        distances = run.checks([run.actor, *(a for _, a in checked)])
    d_ev, *d_extra = distances
    row = _row(run, b, stats, seconds, d_ev)
    current = Candidate(run.actor, row["success"], row["median_distance"], "last iterate")
    by_part = {id(part): d for (part, _), d in zip(checked, d_extra, strict=True)}
    for part in run.parts:
        current = part.after_check(run, row, by_part.get(id(part)), current)
    return row, current


def _row(
    run: Run, b: Batch, stats: dict[str, float], seconds: float, d_ev: torch.Tensor
) -> dict[str, float]:
    """One iteration's log row (LOG_FIELDS); the options' columns NaN until they fill them."""
    tau = run.env.cfg.tau
    return {
        "iteration": run.it,
        "seconds": round(seconds, 3),
        "samples": run.it * len(b.logp),
        "success": float((d_ev <= tau).float().mean()),
        "mean_distance": float(d_ev.mean()),
        "median_distance": float(d_ev.median()),
        "rollout_success": float((b.distances <= tau).float().mean()),
        "rollout_median_distance": float(b.distances.median()),
        "approx_kl": stats["approx_kl"],
        "clip_fraction": stats["clip_fraction"],
        "explained_variance": explained_variance(b.val, b.ret) if run.uses_critic else math.nan,
        "value_loss": stats["value_loss"],
        "policy_loss": stats["policy_loss"],
        "learning_rate": run.opt.param_groups[0]["lr"],
        "mean_std": float(run.actor.log_std.detach().exp().mean()),
        "alpha": run.env.cfg.alpha,
        "ema_success": math.nan,
        "ema_median_distance": math.nan,
    }


def returned(run: Run) -> Candidate:
    """The actor the run returns (last iterate, average or best), with its last check."""
    row = run.history[-1] if run.history else {}
    success, median = row.get("success", math.nan), row.get("median_distance", math.nan)
    out = Candidate(run.actor, success, median, "last iterate")
    for part in run.parts:
        out = part.returned(run, row, out)
    return out


__all__ = ["PPOResult", "check", "iteration", "new_run", "returned", "train_ppo"]
