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
from collections.abc import Sequence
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
    batch_size: int = 4096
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


@dataclass
class _Run:
    """One actor's FK training: its env, actor, draws, held-out tasks, log and checks."""

    env: TorchReachEnv
    actor: Actor
    rng: np.random.Generator
    ev_start: torch.Tensor
    ev_tar: torch.Tensor
    log_path: Path | None
    success: float = float("nan")
    med: float = float("nan")
    step: int = 0
    checked: int = 0
    seconds: float = 0.0
    best: tuple[float, float, Any] = (-1.0, math.inf, None)  # success, median, weights
    adam: list[dict[str, torch.Tensor]] | None = None  # its Adam state between stacks


def _new_run(env: TorchReachEnv, K: int, cfg: FKConfig, seed: int, run_dir: Any) -> _Run:
    """A fresh actor of width K for env's partition, its draws seeded by `seed`."""
    from star.kinematics.task_space import sample_targets

    torch.manual_seed(seed)
    rng = np.random.default_rng([seed, env.partition, 77])
    lo, hi = env.robot.joint_limits
    actor = Actor(measure_normaliser(env, seed=seed), K, lo, hi, init_log_std=0.0)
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
    return _Run(env, actor, rng, ev_start, ev_tar, log_path)


def _draw(run: _Run, B: int) -> tuple[torch.Tensor, torch.Tensor]:
    """B tasks as the env draws them: start joints (rad) and targets (m)."""
    q = torch.as_tensor(run.env.robot.sample_q(B, run.rng), dtype=torch.float32)
    return q, torch.as_tensor(run.env.bank.draw(B, run.rng), dtype=torch.float32)


def _measure(run: _Run) -> None:
    d = one_shot_check(run.actor, run.env, run.ev_start, run.ev_tar)
    run.success, run.med = float((d <= run.env.cfg.tau).float().mean()), float(d.median())


def _check(run: _Run, loss: float) -> None:
    """The held-out check at run.step: logged, and the best actor so far kept."""
    _measure(run)
    if run.log_path is not None:
        with open(run.log_path, "a", newline="") as f:
            row = [run.step, round(run.seconds, 3), loss, run.success, run.med]
            csv.writer(f).writerow(row)
    run.checked = run.step
    if (run.success, -run.med) > (run.best[0], -run.best[1]):
        run.best = (run.success, run.med, copy.deepcopy(run.actor.state_dict()))


def _stopped(run: _Run, cfg: FKConfig) -> bool:
    return (
        run.step >= cfg.max_steps
        or run.seconds >= cfg.max_seconds
        or (run.checked == run.step and run.step > 0 and run.success >= cfg.stop_success)
    )


def _result(run: _Run, cfg: FKConfig) -> FKResult:
    """The actor a run returns, with the success of that actor."""
    if run.step != run.checked or run.step == 0:  # stopped by the clock between checks
        _measure(run)
    if run.step < cfg.max_steps and run.success < cfg.stop_success and run.best[2] is not None:
        # Cut off by the clock, the cosine schedule has not annealed and the last weights
        # are a noisy iterate: return the best checked actor (a full or early-stopped run
        # returns its last weights, as before).
        if (run.best[0], -run.best[1]) > (run.success, -run.med):
            run.success, run.med = run.best[0], run.best[1]
            run.actor.load_state_dict(run.best[2])
    layers = run.actor.export_layers()
    return FKResult(run.actor, layers, run.step, run.seconds, run.success, run.med)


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
    run = _new_run(env, K, cfg, seed, run_dir)
    actor = run.actor
    opt = torch.optim.Adam(actor.net.parameters(), lr=cfg.learning_rate)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(
        opt, T_max=cfg.max_steps, eta_min=cfg.lr_final
    )
    label = progress if isinstance(progress, str) else ""
    bar = ProgressBar(cfg.max_steps, max_seconds=cfg.max_seconds, label=label) if progress else None
    t0 = time.monotonic()
    while not _stopped(run, cfg):
        q, tar = _draw(run, cfg.batch_size)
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
        run.step += 1
        run.seconds = time.monotonic() - t0
        if run.step % cfg.eval_every == 0 or run.step == cfg.max_steps:
            _check(run, float(loss.detach()))
            if bar is not None:
                bar.update(run.step, f"{run.seconds:.0f}s success {run.success:.3f} "
                           f"median {1000 * run.med:.2f}mm")  # fmt: skip
    res = _result(run, cfg)
    res.seconds = time.monotonic() - t0
    if bar is not None:
        bar.update(run.step, f"done success {res.success:.3f} median "
                   f"{1000 * res.median_distance:.2f}mm", force=True)  # fmt: skip
        bar.close()
    return res


def train_fk_batched(
    envs: Sequence[TorchReachEnv],
    K: int,
    cfg: FKConfig,
    seeds: Sequence[int],
    run_dirs: Sequence[str | os.PathLike | None],
    progress: bool | str = True,
) -> list[FKResult]:
    """train_fk for several actors at once (envs of one robot): one (G, out, in) weight
    tensor per layer (star.learning.ppo.batched.ActorStack), so each step's forward and
    backward passes, FK and Adam step run once for all G. Each actor draws the same
    tasks, starts from the same weights and checks, logs and stops as its own train_fk
    would (Adam is elementwise, so one over the stacked weights is one per actor); the
    numbers differ from train_fk's only by rounding (the batched products, the cosine
    schedule's closed form). An actor's seconds are its share of the wall time, as in
    batched PPO."""
    from star.learning.ppo.batched import ActorStack

    runs = [_new_run(e, K, cfg, s, d) for e, s, d in zip(envs, seeds, run_dirs, strict=True)]
    bar = ProgressBar(cfg.max_steps, label=progress) if isinstance(progress, str) else None
    live = list(runs)
    while live:
        stack = ActorStack([r.actor for r in live], [r.env for r in live])
        stack.point_actors()
        live = _train_stacked(live, stack, cfg, bar)
    if bar is not None:
        bar.close()
    return [_result(r, cfg) for r in runs]


def _train_stacked(
    runs: list[_Run], stack: Any, cfg: FKConfig, bar: ProgressBar | None
) -> list[_Run]:
    """Steps of the stacked runs until one stops; the runs still to train."""
    params = stack.trainable()[0]
    opt = torch.optim.Adam(params, lr=_cosine_lr(cfg, runs[0].step))
    saved = [r.adam for r in runs if r.adam is not None]
    if saved:  # a restack: each run's rows of the last stack's Adam state
        for i, par in enumerate(params):
            opt.state[par] = {k: torch.stack([a[i][k] for a in saved])
                              for k in ("exp_avg", "exp_avg_sq")}  # fmt: skip
            opt.state[par]["step"] = saved[0][i]["step"].clone()
    fk, G = runs[0].env._fk, len(runs)
    while True:
        t = time.monotonic()
        draws = [_draw(r, cfg.batch_size) for r in runs]
        q, tar = torch.stack([d[0] for d in draws]), torch.stack([d[1] for d in draws])
        p = fk(q.reshape(-1, q.shape[-1])).view(G, -1, 3)
        loss = torch.zeros(G)
        for _k in range(cfg.unroll):
            u = stack.forward(stack.inputs(observation(q, p, tar)))
            q_raw = stack.centre + stack.half * u
            q = torch.maximum(torch.minimum(q_raw, stack.hi), stack.lo)
            p = fk(q.reshape(-1, q.shape[-1])).view(G, -1, 3)
            viol = torch.relu(q_raw - stack.hi) + torch.relu(stack.lo - q_raw)
            dist = torch.linalg.vector_norm(p - tar, dim=-1).mean(-1)
            loss = loss + dist + cfg.limit_weight * viol.pow(2).mean((-2, -1))
        opt.zero_grad()
        (loss.sum() / cfg.unroll).backward()
        opt.step()
        share = (time.monotonic() - t) / G
        for g, r in enumerate(runs):
            r.step += 1
            r.seconds += share
            if r.step % cfg.eval_every == 0 or r.step == cfg.max_steps:
                _check(r, float(loss[g].detach()))
        if bar is not None and runs[0].step % cfg.eval_every == 0:
            best = max(r.success for r in runs)
            bar.update(runs[0].step, f"{G} actors, best success {best:.3f}")
        if any(_stopped(r, cfg) for r in runs):
            for g, r in enumerate(runs):
                r.adam = [{k: v[g].clone() if v.ndim else v.clone()
                           for k, v in opt.state[par].items()} for par in params]  # fmt: skip
            return [r for r in runs if not _stopped(r, cfg)]
        for group in opt.param_groups:  # the cosine schedule of train_fk, by step
            group["lr"] = _cosine_lr(cfg, runs[0].step)


def _cosine_lr(cfg: FKConfig, step: int) -> float:
    """CosineAnnealingLR's learning rate after `step` steps (its closed form)."""
    lo, hi = cfg.lr_final, cfg.learning_rate
    return lo + (hi - lo) * (1 + math.cos(math.pi * step / cfg.max_steps)) / 2
