"""Second trainer (beyond the paper): minimise the reach distance through differentiable FK.

The actor is the same network as PPO's (star.learning.actor.Actor: fixed observation
normalisation, 4 x [K] tanh, linear output mapped to joint angles) and is
exported the same way, so a pool made by either trainer is deployed alike.

Each step draws a batch of tasks exactly as the reach environment does (start
configuration uniform in the joint limits, target from the partition's bank),
runs the actor on the Eq. (2) observation, and minimises

    mean over the batch and over `unroll` inferences of  |FK(clip(q)) - p_tar|
    + limit_weight * mean(relu(q - hi) + relu(lo - q))^2

where inference k + 1 observes the state inference k left (q_cur = clip(q_k),
p_cur = FK of it), i.e. the same repeated-inference loop the runtime runs.
The distance term is in metres (an L1-like loss, which favours the success
rate at tau over the mean squared error). Adam with a cosine learning-rate
decay; stops at max_steps, max_seconds, or when the held-out one-shot success
(the same check PPO logs) reaches stop_success. A run cut off by max_seconds
returns the best actor its checks saw (its schedule had not annealed), and the
success it reports is always that of the actor it returns.
"""

from __future__ import annotations

import copy
import csv
import math
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from star.learning.actor import Actor, measure_normaliser, one_shot_check
from star.learning.envs import TorchReachEnv, observation
from star.progress import ProgressBar


@dataclass
class FKConfig:
    learning_rate: float = 3e-3
    lr_final: float = 1e-5
    # tasks per step: 1,024 (4,096 until 2026-12-18) makes a step half as long, most of it
    # being per-call overhead at these widths, and is as good per step or better: the same
    # step count reached 0.949 / 0.938 (DRV90L sector 370 of 512, 8,000 steps), 0.967 /
    # 0.958 (its 380's inner band), 0.983 / 0.979 (sector 127, 20,000), 0.968 / 0.959
    # (Panda K = 32, partition 0 of 32, 10,000) and 0.976 / 0.971 (K = 48, 0 of 8)
    # kinematic held-out success at 1,024 / 4,096 (docs/training.md, "The second trainer")
    batch_size: int = 1024
    max_steps: int = 20_000
    max_seconds: float = math.inf
    stop_success: float = math.inf
    unroll: int = 1  # inferences per task the loss looks at
    limit_weight: float = 1.0
    eval_every: int = 100
    eval_targets: int = 2048

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["max_seconds"] = None if math.isinf(self.max_seconds) else self.max_seconds
        d["stop_success"] = None if math.isinf(self.stop_success) else self.stop_success
        return d


@dataclass
class FKResult:
    actor: Actor
    layers: list[tuple[np.ndarray, np.ndarray]]
    steps: int
    seconds: float
    success: float
    median_distance: float


def train_fk(
    env: TorchReachEnv,
    K: int,
    cfg: FKConfig,
    seed: int = 0,
    run_dir: str | os.PathLike | None = None,
    progress: bool | str = True,
) -> FKResult:
    """Train one actor of width K for env's partition by gradient descent through FK.

    env supplies the robot, the partition's target bank, the task sampling and
    the FK; its num_envs is not used (cfg.batch_size tasks per step).
    """
    torch.manual_seed(seed)
    rng = np.random.default_rng([seed, env.partition, 77])
    lo, hi = env.robot.joint_limits
    actor = Actor(measure_normaliser(env, seed=seed), K, lo, hi, init_log_std=0.0)
    opt = torch.optim.Adam(actor.net.parameters(), lr=cfg.learning_rate)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(
        opt, T_max=cfg.max_steps, eta_min=cfg.lr_final
    )
    from star.kinematics.task_space import sample_targets

    ev_rng = np.random.default_rng([seed, 424242])  # the same held-out draw as PPO's
    ev_xyz, _ = sample_targets(
        env.robot, env.P, env.partition, cfg.eval_targets, ev_rng, env.r_xy_max, env.r_xy_min
    )
    ev_tar = torch.as_tensor(ev_xyz, dtype=torch.float32)
    ev_start = torch.as_tensor(env.robot.sample_q(cfg.eval_targets, ev_rng), dtype=torch.float32)
    log_path = Path(run_dir) / "log.csv" if run_dir else None
    if log_path is not None:
        log_path.parent.mkdir(parents=True, exist_ok=True)
        with open(log_path, "w", newline="") as f:
            csv.writer(f).writerow(["step", "seconds", "loss", "success", "median_distance"])
    label = progress if isinstance(progress, str) else ""
    bar = ProgressBar(cfg.max_steps, max_seconds=cfg.max_seconds, label=label) if progress else None
    t0 = time.monotonic()
    success = med = float("nan")
    step = checked = 0
    best: tuple[float, float, Any] = (-1.0, math.inf, None)  # success, median, weights
    B = cfg.batch_size
    while step < cfg.max_steps and time.monotonic() - t0 < cfg.max_seconds:
        q = torch.as_tensor(env.robot.sample_q(B, rng), dtype=torch.float32)
        tar = torch.as_tensor(env.bank.draw(B, rng), dtype=torch.float32)
        p = env._fk(q)
        loss = torch.zeros(())
        for _k in range(cfg.unroll):
            q_raw = actor(observation(q, p, tar))
            q = torch.maximum(torch.minimum(q_raw, env.hi), env.lo)
            p = env._fk(q)
            viol = torch.relu(q_raw - env.hi) + torch.relu(env.lo - q_raw)
            loss = loss + (p - tar).norm(dim=-1).mean() + cfg.limit_weight * viol.pow(2).mean()
        opt.zero_grad()
        (loss / cfg.unroll).backward()
        opt.step()
        sched.step()
        step += 1
        if step % cfg.eval_every == 0 or step == cfg.max_steps:
            d = one_shot_check(actor, env, ev_start, ev_tar)
            success, med = float((d <= env.cfg.tau).float().mean()), float(d.median())
            secs = time.monotonic() - t0
            if log_path is not None:
                with open(log_path, "a", newline="") as f:
                    csv.writer(f).writerow(
                        [step, round(secs, 3), float(loss.detach()), success, med]
                    )
            if bar is not None:
                bar.update(step, f"{secs:.0f}s success {success:.3f} median {1000 * med:.2f}mm")
            checked = step
            if (success, -med) > (best[0], -best[1]):
                best = (success, med, copy.deepcopy(actor.state_dict()))
            if success >= cfg.stop_success:
                break
    if step != checked or step == 0:  # stopped by the clock between checks: measure it
        d = one_shot_check(actor, env, ev_start, ev_tar)
        success, med = float((d <= env.cfg.tau).float().mean()), float(d.median())
    if step < cfg.max_steps and success < cfg.stop_success and best[2] is not None:
        # Cut off by the clock, the cosine schedule has not annealed and the last weights
        # are a noisy iterate: return the best checked actor (a full or early-stopped run
        # returns its last weights, as before).
        if (best[0], -best[1]) > (success, -med):
            success, med = best[0], best[1]
            actor.load_state_dict(best[2])
    if bar is not None:
        bar.update(step, f"done success {success:.3f} median {1000 * med:.2f}mm", force=True)
        bar.close()
    return FKResult(actor, actor.export_layers(), step, time.monotonic() - t0, success, med)
