"""train_ppo_batched: many partitions' actors trained at once, as one tensor program.

An iteration of train_ppo at K = 22 costs what its ~400 small tensor operations cost to
launch, not what they compute (docs/training.md's profile: the update is ~60% of a step).
Here G runs (partitions, inner actors, fine-tunes: one Run each, as train_ppo builds it)
share every heavy step: each layer's weights are one (G, out, in) tensor, the rollout's
forward pass and FK, the minibatch's forward and backward, the gradient clip and the Adam
step are one batched operation each (RowAdam: a learning rate, a step count and a clip
per row), so the launch cost is paid once for all G.

What stays per run is what is cheap or what each run decides alone: its env and target
bank, its research options (star.learning.ppo.strategies: alpha and std steering,
hard-task draws, the weight average, the best actor), its held-out check, log.csv and
checkpoint.pt. Each run's actor keeps seeing its row: its parameters are views of the
stacked ones, so the options, the checks and the checkpoints work on it unchanged.

A run stops on its own criteria (max_iterations, stop_success, max_seconds); the others
are stacked again without it. Its seconds are its share of the batch's wall time (wall /
runs training), so max_seconds caps each run's share and G runs capped at s seconds take
at most G * s seconds, as one at a time would, with more iterations in them.

Supported: the one-shot task-group configuration (`star train`'s "star" preset: no
critic, absolute mapping, episode_steps 1); anything else raises, and train_ppo trains it.
A run is the same algorithm as train_ppo's, not the same numbers: the noise comes from
one generator for the batch, and a row's gradient norm is rounded once, not per tensor.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any, cast

import torch
from torch import nn

from star.learning.actor import Actor, task_obs
from star.learning.envs import TorchReachEnv
from star.learning.flat_adam import FlatAdam, RowAdam
from star.learning.ppo.checkpoint import save_checkpoint, start
from star.learning.ppo.config import PPOConfig
from star.learning.ppo.estimates import gaussian_log_prob, group_advantages
from star.learning.ppo.log import append_row
from star.learning.ppo.loop import PPOResult, _run_files, check, new_run, returned
from star.learning.ppo.state import Batch, Run
from star.learning.ppo.strategies import DrawHardTasks
from star.progress import ProgressBar


def check_batchable(cfg: PPOConfig, env: TorchReachEnv) -> None:
    """ValueError unless train_ppo_batched can train cfg on env (one-shot task groups)."""
    cfg.check(env)
    if cfg.groups is None or env.cfg.episode_steps != 1 or env.mapping != "absolute":
        raise ValueError(
            "batched PPO trains one-shot task groups only (a group size >= 2, episode_steps "
            "1, absolute mapping: the 'star' preset); train this one with train_ppo"
        )


class ActorStack:
    """G actors' parameters as (G, ...) tensors, and their batched forward pass."""

    def __init__(self, actors: Sequence[Actor], envs: Sequence[TorchReachEnv]) -> None:
        self.actors, self.envs = list(actors), list(envs)
        self.lins = [_linears(a) for a in actors]
        n_layers = len(self.lins[0])
        self.W = [_stacked([ls[i].weight for ls in self.lins]) for i in range(n_layers)]
        self.b = [_stacked([ls[i].bias for ls in self.lins]) for i in range(n_layers)]
        self.log_std = _stacked([a.log_std for a in actors])

        def rows(get: Callable[[Actor], torch.Tensor]) -> torch.Tensor:
            return torch.stack([get(a).detach() for a in actors])[:, None, :]

        self.mean, self.std = rows(lambda a: a.norm.mean), rows(lambda a: a.norm.std)
        masks = rows(lambda a: a.input_mask)
        if not bool((masks == masks[0]).all()):
            raise ValueError("the runs of a batch must read the same inputs (actor_inputs)")
        # the inputs the actors read (a target-only actor: p_tar's 3 of 13); the others
        # have zero weights and a zero mask, so leaving them out changes no result
        self.read = torch.nonzero(masks[0, 0]).flatten()
        self.centre, self.half = rows(lambda a: a.centre), rows(lambda a: a.half_range)
        self.lo = torch.stack([e.lo for e in envs])[:, None, :]
        self.hi = torch.stack([e.hi for e in envs])[:, None, :]

    @property
    def G(self) -> int:
        return len(self.actors)

    def trainable(self) -> list[list[nn.Parameter]]:
        """The stacked parameters in the runs' optimiser groups: the layers, then the
        log-std where it is trained (group "scale" as in train_ppo)."""
        groups = [[p for pair in zip(self.W, self.b, strict=True) for p in pair]]
        if self.log_std.requires_grad:
            groups.append([self.log_std])
        return groups

    def point_actors(self) -> None:
        """Make each actor's parameters views of its row (call after RowAdam packed the
        stacked ones): the options and checks then see the live weights."""
        for g, (actor, lins) in enumerate(zip(self.actors, self.lins, strict=True)):
            for lin, W, b in zip(lins, self.W, self.b, strict=True):
                lin.weight.data, lin.bias.data = W.data[g], b.data[g]
            actor.log_std.data = self.log_std.data[g]

    def inputs(self, obs: torch.Tensor) -> torch.Tensor:
        """(G, B, obs_dim) observations -> the (G, read, B) normalised inputs the actors
        read, feature-major (see forward)."""
        x = (obs.index_select(2, self.read) - self.mean[..., self.read]) / self.std[..., self.read]
        return x.transpose(1, 2).contiguous()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(G, read, B) inputs -> (G, B, dof) policy means, normalised units.

        Feature-major, W (out, in) @ x (in, B) per run: for these small widths one bmm
        of that shape runs about 2.5x faster on the CPU than x @ W^T with the bias fused
        (baddbmm)."""
        last = len(self.W) - 1
        for i, (weight, b) in enumerate(zip(self.W, self.b, strict=True)):
            W: torch.Tensor = weight
            if i == 0 and len(self.read) < W.shape[2]:
                W = W.index_select(2, self.read)
            x = torch.bmm(W, x) + b[:, :, None]
            if i < last:
                x = torch.tanh(x)
        return x.transpose(1, 2)

    def joints(self, u: torch.Tensor) -> torch.Tensor:
        """(G, B, dof) normalised actions -> joint targets (rad), clipped as each run's
        env clips them."""
        return torch.maximum(torch.minimum(self.centre + self.half * u, self.hi), self.lo)

    @torch.no_grad()
    def distances(self, obs: torch.Tensor, tar: torch.Tensor, chunk: int = 8192) -> torch.Tensor:
        """(G, B) one-shot distances (m) of the policy means on (G, B, obs_dim)
        observations of (G, B, 3) targets, in chunks of B that stay in cache."""
        env, out = self.envs[0], []
        for s in range(0, obs.shape[1], chunk):
            q = self.joints(self.forward(self.inputs(obs[:, s : s + chunk])))
            p = env._fk(q.reshape(-1, q.shape[-1])).view(*q.shape[:2], 3)
            out.append(torch.linalg.vector_norm(p - tar[:, s : s + chunk], dim=-1))
        return torch.cat(out, 1)


def _linears(actor: Actor) -> list[nn.Linear]:
    return [m for m in actor.net if isinstance(m, nn.Linear)]


def _stacked(params: Sequence[torch.Tensor]) -> nn.Parameter:
    data = torch.stack([p.detach() for p in params])
    return nn.Parameter(data, requires_grad=params[0].requires_grad)


class _RowOptimiser:
    """What a run reads of its optimiser while it trains in a batch: its learning rate
    (the log row) and its state (the checkpoint)."""

    def __init__(self, opt: RowAdam, row: int) -> None:
        self.opt, self.row = opt, row

    @property
    def param_groups(self) -> list[dict[str, Any]]:
        return [{**g, "lr": float(g["lr"][self.row])} for g in self.opt.param_groups]

    def state_dict(self) -> dict[str, Any]:
        return self.opt.row_state_dict(self.row)


@dataclass
class Stack:
    """The runs training now: their stacked actors and optimiser, and their own
    optimisers (FlatAdam, given back when a run leaves the stack)."""

    runs: list[Run]
    actors: ActorStack
    opt: RowAdam
    own: list[FlatAdam]
    checks: tuple[torch.Tensor, torch.Tensor]  # the held-out pairs' (G, n, obs) and targets

    @classmethod
    def build(cls, runs: Sequence[Run]) -> Stack:
        own = [cast(FlatAdam, r.opt) for r in runs]
        actors = ActorStack([r.actor for r in runs], [r.env for r in runs])
        groups = []
        for i, params in enumerate(actors.trainable()):
            scale = own[0].param_groups[i].get("scale", 1.0)
            lr = [o.param_groups[i]["lr"] for o in own]
            groups.append({"params": params, "lr": lr, "scale": scale})
        opt = RowAdam(groups, len(runs), eps=own[0].eps)
        for g, o in enumerate(own):
            opt.load_row_state_dict(g, o.state_dict())
        actors.point_actors()
        for g, run in enumerate(runs):
            run.opt = cast(Any, _RowOptimiser(opt, g))
        obs = torch.stack([task_obs(r.env, r.ev_start, r.ev_tar) for r in runs])
        return cls(list(runs), actors, opt, own, (obs, torch.stack([r.ev_tar for r in runs])))

    def release(self) -> None:
        """Every run gets its own optimiser back, with its row's state and weights."""
        for g, (run, own) in enumerate(zip(self.runs, self.own, strict=True)):
            own.load_state_dict(self.opt.row_state_dict(g))
            own.repack()
            if not run.actor.log_std.requires_grad:  # steered, not in the optimiser
                run.actor.log_std.data = run.actor.log_std.data.clone()
            run.opt = own


def train_ppo_batched(
    envs: Sequence[TorchReachEnv],
    K: int,
    cfg: PPOConfig,
    seeds: Sequence[int],
    run_dirs: Sequence[str | os.PathLike | None] | None = None,
    progress: bool | str = True,
    init_actors: Sequence[Callable[[Actor], None] | None] | None = None,
) -> list[PPOResult]:
    """Train one actor of width K per env, all at once; one PPOResult per env, in order.

    Each (env, seed, run_dir, init_actor) is what train_ppo would take for that run:
    run_dir receives its log.csv and checkpoint.pt and a run continues from its own
    checkpoint. progress: one line on stderr for the batch (a string labels it).
    """
    G = len(envs)
    run_dirs = list(run_dirs) if run_dirs is not None else [None] * G
    init_actors = list(init_actors) if init_actors is not None else [None] * G
    if not G or len(seeds) != G or len(run_dirs) != G or len(init_actors) != G:
        raise ValueError("train_ppo_batched needs one seed, run_dir and init_actor per env")
    runs, files = [], []
    for env, seed, run_dir, init in zip(envs, seeds, run_dirs, init_actors, strict=True):
        check_batchable(cfg, env)
        env.cfg = replace(env.cfg)  # the run's own (SteerAlpha sets its alpha)
        run = new_run(env, K, cfg, seed, init)
        files.append(_run_files(run_dir))
        start(run, *files[-1])
        runs.append(run)
    torch.manual_seed(int(seeds[0]) * 1_000_003 + G)
    return _train(runs, files, cfg, progress)


def _train(
    runs: list[Run], files: list[tuple[Any, Any]], cfg: PPOConfig, progress: bool | str
) -> list[PPOResult]:
    """The batched loop: iterate the live runs together, retire each as it stops."""
    results: dict[int, PPOResult] = {}
    live = [g for g, r in enumerate(runs) if not _finished(r, cfg, r.seconds_before, None)]
    spent = [r.seconds_before for r in runs]
    bar = _bar(len(runs), progress)
    for g in set(range(len(runs))) - set(live):
        results[g] = _result(runs[g], spent[g])
    while live:
        stack = Stack.build([runs[g] for g in live])
        while True:
            t0 = time.monotonic()
            rows = iteration([runs[g] for g in live], stack, cfg, [spent[g] for g in live])
            share = (time.monotonic() - t0) / len(live)
            done = []
            for g, (row, current) in zip(live, rows, strict=True):
                spent[g] += share
                run = runs[g]
                row["seconds"] = round(spent[g], 3)
                append_row(files[g][1], row)
                if run.it % cfg.checkpoint_every == 0:
                    save_checkpoint(run, files[g][0], spent[g])
                if _finished(run, cfg, spent[g], current):
                    done.append(g)
            if bar is not None:
                bar.update(len(results), _status(runs, live, results))
            if done:
                break
        stack.release()
        for g in done:
            save_checkpoint(runs[g], files[g][0], spent[g])
            results[g] = _result(runs[g], spent[g])
        live = [g for g in live if g not in done]
    if bar is not None:
        bar.update(len(results), _status(runs, [], results), force=True)
        bar.close()
    return [results[g] for g in range(len(runs))]


def _finished(run: Run, cfg: PPOConfig, seconds: float, current: Any) -> bool:
    if run.it >= cfg.max_iterations or seconds >= cfg.max_seconds:
        return True
    return current is not None and current.success >= cfg.stop_success


def _result(run: Run, seconds: float) -> PPOResult:
    out = returned(run)
    a = out.actor
    return PPOResult(a, a.export_layers(), run.it, seconds, out.success, out.median, run.history)


def _bar(G: int, progress: bool | str) -> ProgressBar | None:
    if not progress:
        return None
    label = progress if isinstance(progress, str) else f"{G} actors"
    return ProgressBar(G, label=label)


def _status(runs: list[Run], live: list[int], results: dict[int, PPOResult]) -> str:
    """The batch's progress line after the count of runs done: the live runs' iterations
    and held-out checks, or the lowest success at the end."""
    if not live:
        return f"done, lowest success {min(r.success for r in results.values()):.3f}"
    last = [runs[g].history[-1] for g in live if runs[g].history]
    its = sorted({runs[g].it for g in live})
    it = f"{its[0]}" if len(its) == 1 else f"{its[0]}-{its[-1]}"
    succ = sorted(h["success"] for h in last) or [math.nan]
    return f"done, {len(live)} training (iteration {it}, success {succ[0]:.3f}-{succ[-1]:.3f})"


def iteration(
    runs: list[Run], stack: Stack, cfg: PPOConfig, seconds: list[float]
) -> list[tuple[dict[str, float], Any]]:
    """One iteration of Algorithm 2 for every run of the stack: the options' steering,
    one batched rollout and update, the options' after-update, each run's check (the
    check's distances for all runs in one pass)."""
    _hard_task_distances(runs, stack.actors)
    for run in runs:
        for part in run.parts:
            part.before_rollout(run)
    sb, batches = collect(runs, stack.actors, cfg)
    stats = update(runs, stack, sb, cfg)
    for run in runs:
        run.it += 1
        for part in run.parts:
            part.after_update(run)
    checked = _check_distances(runs, stack)
    out = []
    for run, b, st, s, d in zip(runs, batches, stats, seconds, checked, strict=True):
        row, current = check(run, b, st, s, d)
        run.history.append(row)
        out.append((row, current))
    return out


def _hard_task_distances(runs: list[Run], actors: ActorStack) -> None:
    """The bank distances every due DrawHardTasks would compute, for all runs in one
    stacked pass (handed to each as its `pending`)."""
    due = [(g, p) for g, r in enumerate(runs) for p in r.parts
           if isinstance(p, DrawHardTasks) and p.due(r)]  # fmt: skip
    if len(due) != len(runs):  # the runs are at different iterations: each on its own
        return
    banks = [torch.as_tensor(r.env.bank.xyz, dtype=torch.float32) for r in runs]
    if len({len(b) for b in banks}) != 1:
        return
    tar = torch.stack(banks)
    obs = torch.zeros(*tar.shape[:2], runs[0].env.obs_dim)
    n = runs[0].env.dof
    obs[..., n + 3 : n + 6] = tar  # a target-only actor (DrawHardTasks needs one)
    d = actors.distances(obs, tar)
    for g, part in due:
        part.pending = d[g]


def _check_distances(runs: list[Run], stack: Stack) -> list[list[torch.Tensor]]:
    """Each run's held-out check distances, of its iterate and of the actors its options
    add (Run.checks' order), in one stacked pass per kind of actor."""
    obs, tar = stack.checks
    out = [[d] for d in stack.actors.distances(obs, tar)]
    extra = [[a for a in (p.checked_actor() for p in r.parts) if a is not None] for r in runs]
    for k in range(len(extra[0])):
        others = ActorStack([e[k] for e in extra], [r.env for r in runs])
        for row, d in zip(out, others.distances(obs, tar), strict=True):
            row.append(d)
    return out


@dataclass
class StackedBatch:
    """Every run's rollout, (G, samples, ...), as the update reads it: x the actors'
    normalised inputs, feature-major (G, read, samples)."""

    x: torch.Tensor
    act: torch.Tensor
    logp: torch.Tensor
    adv: torch.Tensor


@torch.no_grad()
def collect(
    runs: list[Run], actors: ActorStack, cfg: PPOConfig
) -> tuple[StackedBatch, list[Batch]]:
    """Lines 3-10 for all runs: each env's one-shot tasks, one forward pass, one FK pass;
    advantages within each run's task groups."""
    T, env0 = cfg.num_steps, runs[0].env
    N, n, G = env0.num_envs, env0.dof, len(runs)
    tasks = [r.env.one_shot_tasks(T) for r in runs]
    obs = torch.stack([o.view(T * N, -1) for o, _ in tasks])
    tar = torch.stack([t.view(T * N, 3) for _, t in tasks])
    x = actors.inputs(obs)
    mean_u = actors.forward(x)
    std = actors.log_std.detach().exp()[:, None, :]
    u = mean_u + std * _noise(cfg, G, T, N, n)
    q = actors.joints(u)
    p = env0._fk(q.reshape(-1, n)).view(G, T * N, 3)
    d = torch.linalg.vector_norm(p - tar, dim=-1)
    alpha = torch.tensor([r.env.cfg.alpha for r in runs])[:, None]
    rc = env0.cfg
    r = torch.where(d <= rc.tau, torch.full_like(d, rc.c), torch.exp(-alpha * d))
    adv = group_advantages(r.view(G * T, N), cfg.group_size).view(G, T * N)
    logp = gaussian_log_prob(u, mean_u, std)
    zeros = torch.zeros(T * N)
    batches = [Batch(obs[g], u[g], logp[g], adv[g], r[g], zeros, d[g]) for g in range(G)]
    return StackedBatch(x, u, logp, adv), batches


def _noise(cfg: PPOConfig, G: int, T: int, N: int, n: int) -> torch.Tensor:
    """(G, T * N, n) exploration noise; antithetic groups as rollout.noise lays them out
    (each step's second half of the environments the first half negated)."""
    groups = cfg.groups
    if groups is not None and groups.antithetic:
        eps = torch.randn(G, T, N // 2, n)
        return torch.cat([eps, -eps], 2).view(G, T * N, n)
    return torch.randn(G, T * N, n)


def update(runs: list[Run], stack: Stack, sb: StackedBatch, cfg: PPOConfig) -> list[dict]:
    """Lines 11-18 for all runs: shuffled minibatches, the clipped surrogate summed over
    runs (their parameters are disjoint, so each run gets its own gradient), a clip and
    an Adam step per row, each row's adaptive lr.

    One permutation per epoch serves every run: each run's samples are its own, so each
    still sees its batch in a uniformly random order, and the batch is reordered once
    per epoch, leaving each minibatch a slice."""
    G, S = sb.logp.shape
    mb = S // cfg.num_minibatches
    warm = torch.tensor([r.it < cfg.critic_warmup for r in runs])
    logs: dict[str, list[torch.Tensor]] = {"kl": [], "clip": [], "pg": []}
    for _epoch in range(cfg.update_epochs):
        perm = torch.randperm(S)
        x, act = sb.x.index_select(2, perm), sb.act.index_select(1, perm)
        logp, adv = sb.logp.index_select(1, perm), sb.adv.index_select(1, perm)
        for s in range(0, mb * cfg.num_minibatches, mb):
            part = StackedBatch(x[..., s : s + mb], act[:, s : s + mb], logp[:, s : s + mb],
                                adv[:, s : s + mb])  # fmt: skip
            kl = _minibatch(runs, stack, cfg, part, warm, logs)
            if cfg.lr_schedule == "adaptive":
                adapt_lr(stack.opt, kl, cfg, warm)
    means = {k: torch.stack(v).mean(0) for k, v in logs.items()}
    return [{"approx_kl": float(means["kl"][g]), "clip_fraction": float(means["clip"][g]),
             "value_loss": math.nan, "policy_loss": float(means["pg"][g])}
            for g in range(G)]  # fmt: skip


def _minibatch(
    runs: list[Run],
    stack: Stack,
    cfg: PPOConfig,
    b: StackedBatch,
    warm: torch.Tensor,
    logs: dict[str, list[torch.Tensor]],
) -> torch.Tensor:
    """One minibatch's step for every run; each run's approximate KL, (G,)."""
    loss, kl, clip, pg = batch_loss(runs, stack.actors, cfg, b, warm)
    logs["kl"].append(kl)
    logs["clip"].append(clip)
    logs["pg"].append(pg)
    stack.opt.zero_grad()
    loss.backward()
    stack.opt.clip_grad_norm_(cfg.max_grad_norm)
    stack.opt.step()
    return kl


def batch_loss(
    runs: list[Run], actors: ActorStack, cfg: PPOConfig, b: StackedBatch, warm: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """The sum over runs of each run's minibatch loss (lines 12-16), and per run its
    approximate KL, clip fraction and surrogate loss, (G,) each."""
    mean_u = actors.forward(b.x)
    std = actors.log_std.exp()[:, None, :]
    log_ratio = gaussian_log_prob(b.act, mean_u, std) - b.logp
    ratio = log_ratio.exp()
    with torch.no_grad():
        kl = ((ratio - 1) - log_ratio).mean(1)
        clip = ((ratio - 1).abs() > cfg.clip_coef).float().mean(1)
    clipped = ratio.clamp(1 - cfg.clip_coef, 1 + cfg.clip_coef)
    pg = torch.max(-b.adv * ratio, -b.adv * clipped).mean(1)
    loss = torch.where(warm, 0.0, pg).sum()
    if cfg.ent_coef != 0:
        entropy = (0.5 + 0.5 * math.log(2 * math.pi) + actors.log_std).sum()
        loss = loss - cfg.ent_coef * entropy
    # the runs share one config, so their options are alike; an option's loss is a
    # mean over its minibatch's rows, so over all runs' rows it is the mean of their
    # terms, and G times it their sum (each run's own term, for its gradient)
    for part in runs[0].parts:
        term = part.loss(runs[0], mean_u)
        if term is not None:
            loss = loss + actors.G * term
    return loss, kl, clip, pg.detach()


def adapt_lr(opt: RowAdam, kl: torch.Tensor, cfg: PPOConfig, warm: torch.Tensor) -> None:
    """star.learning.ppo.update.adapt_lr per row (a warm row keeps its rate)."""
    g0 = opt.param_groups[0]
    lr = g0["lr"] / g0["scale"]
    kl = kl.double()
    down = (lr / 1.5).clamp_min(cfg.lr_min)
    up = (lr * 1.5).clamp_max(cfg.lr_max)
    new = torch.where(
        kl > 2.0 * cfg.desired_kl, down, torch.where(kl < cfg.desired_kl / 2.0, up, lr)
    )
    new = torch.where(warm, lr, new)
    for g in opt.param_groups:
        g["lr"] = new * g["scale"]


__all__ = [
    "ActorStack",
    "Stack",
    "StackedBatch",
    "batch_loss",
    "check_batchable",
    "collect",
    "train_ppo_batched",
]
