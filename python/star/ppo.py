"""PPO for the reach task (paper Algorithm 2), readable top to bottom.

Actor: observation (Eq. 2) -> 4 hidden tanh layers of K units -> n outputs,
the mean of a diagonal Gaussian over the absolute joint targets; the log
standard deviation is a learned, state-independent vector. Critic: same shape
with its own width (only the actor is deployed, so only the actor is sized).

Both networks see the observation through a fixed affine normalisation
measured once from the environment's initial observations, and the actor's
output u is mapped to joint angles by q = centre + half_range * u. Both maps
are folded into the first and last Linear layers when the actor is exported
(`Actor.export_layers`), so a deployed actor is exactly 5 (W, b) pairs taking
raw radians/metres and giving radians.

One iteration (Algorithm 2): roll out `num_steps` steps in `num_envs`
parallel environments (batch = num_envs * num_steps transitions), compute TD
errors and GAE advantages (gamma, lambda) with returns = advantages + values,
then `update_epochs` passes over shuffled minibatches of the clipped surrogate
objective, the squared value error (x vf_coef) and the entropy bonus
(x ent_coef), one Adam optimiser, gradients clipped to max_grad_norm.
Defaults are Table I of the paper; the rest (epochs, minibatches, the
KL-adaptive learning rate, the initial log-std) are our choices, documented in
docs/training.md with what they were measured to do. Options beyond Algorithm 2,
all off in PPOConfig(): task groups (each one-shot task tried by group_size
actions, advantages taken within the group instead of against a critic, which
is then not trained), a moving average of the actor's weights, returning the
best actor on the held-out check, a steered std shaped across joints by each
joint's effect on the end effector, more practice on the targets the actor
still misses, and a penalty on a mean outside the joint limits.

The same loop trains the baselines' relative mapping (an env built with
mapping "relative": actions are joint changes, many steps per task, the
held-out check runs the policy mean for up to episode_steps steps).

Logged per iteration (CSV, and a one-line progress bar on stderr): success
rate and mean / median final distance of a deterministic (policy-mean) one-shot
(relative: multi-step) check on held-out targets, the rollout's success rate, approx KL, clip
fraction, explained variance, learning rate, mean std.

Same seed, same thread count, CPU: same weights. A checkpoint (every
`checkpoint_every` iterations and at the end) holds everything needed to
continue a stopped run exactly where it was.
"""

from __future__ import annotations

import copy
import csv
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch
from torch import nn

from star.envs import TorchReachEnv
from star.progress import ProgressBar


@dataclass
class PPOConfig:
    """PPO hyper-parameters. Table I of the paper gives the first nine."""

    learning_rate: float = 3e-4
    batch_size: int = 30_720  # transitions per iteration = num_envs * num_steps
    num_steps: int = 15  # rollout length per environment per iteration
    gamma: float = 0.8
    gae_lambda: float = 0.9
    clip_coef: float = 0.1
    vf_coef: float = 0.5
    ent_coef: float = 0.0
    max_grad_norm: float = 0.5
    # Not given by the paper:
    update_epochs: int = 5
    num_minibatches: int = 4
    norm_adv: bool = True
    lr_schedule: str = "adaptive"  # "constant" | "adaptive" (KL-driven, as rsl_rl)
    desired_kl: float = 0.01
    lr_min: float = 1e-6
    lr_max: float = 1e-2
    init_log_std: float = -1.0  # in normalised action units (fraction of half range)
    critic_width: int = 64
    # If > 0, before each rollout set the reward's alpha (1/m) to
    # alpha_adapt / (median one-shot distance of the last held-out check), within
    # [alpha_min, alpha_max], so exp(-alpha d) keeps its slope at the current error scale.
    alpha_adapt: float = 0.0
    alpha_stat: str = "median"  # "median" or "mean" one-shot distance sets the adaptive alpha
    alpha_min: float = 5.0
    # If > 0, the log-std is not learned but steered: after each iteration every joint's
    # log-std moves by 0.5 * log(std_feedback * median one-shot distance of the policy mean
    # / median distance of the rollout's sampled actions), at most +-0.1, so the
    # exploration noise stays at that multiple of the current error and the whole KL
    # budget of the update goes to the mean.
    std_feedback: float = 0.0
    # If > 0 (with std_feedback), the steering also shapes the std across joints: each
    # joint's std is set inversely to how far a unit of it moves the end effector
    # (median Jacobian column norm at the policy mean's actions on the held-out
    # targets, recomputed every 10 iterations), at most this many times the most
    # sensitive joint's; each joint's log-std moves at most 0.1 per iteration. Equal noise in
    # every joint wastes the KL budget: a joint that barely moves the end effector (the
    # flange roll) gets gradients of pure noise, and its random walk counts in the KL.
    std_joint_ratio: float = 0.0
    # Weight of a penalty on the policy mean outside the joint limits, in normalised
    # units: bound_coef * mean(sum_j max(|u_j| - 1, 0)^2). A mean beyond a limit is
    # clipped, and so are nearly all of its samples: they earn the same reward, so the
    # policy gradient has nothing to pull it back with.
    bound_coef: float = 0.0
    # If > 0 (actor_inputs "target" only), this share of the training targets is drawn
    # with probability proportional to the policy mean's one-shot distance on them
    # (recomputed over the whole target bank every 25 iterations), the rest uniformly:
    # more practice where the actor still misses. Held-out checks stay uniform.
    hard_task_share: float = 0.0
    # Those draws weight a target by (its one-shot distance) ** hard_task_power: above 1
    # the practice shifts from the many near-misses to the few tasks still failed.
    hard_task_power: float = 1.0
    # Task groups (one-shot tasks only; the env must be built with group=group_size): each
    # task is tried with group_size independent actions per rollout step, and an action's
    # advantage is its reward relative to its own group, (r - group mean) / group std, in
    # place of r - V(s) and the batch-wide normalisation (the critic is then neither
    # used nor trained; explained_variance logs NaN). Every task then pulls with the
    # same strength whatever its reward scale: a target still missed by centimetres
    # (exp(-alpha d) ~ 0 for all its actions) is not drowned by the near-misses.
    group_size: int = 1
    # Antithetic exploration (needs an even group_size): the second half of the batch
    # repeats the first half's tasks with the opposite noise (mean - std * eps), so
    # the two rewards of a pair differ by the action alone (no baseline error).
    antithetic: bool = False
    # "all": the actor reads the whole Eq. (2) state. "target": its first-layer weights on
    # q_cur, p_cur and d are held at zero, so by construction it maps p_tar alone to the
    # absolute joint target (the deployed layer 0 keeps its (K, n + 7) shape, with zeros).
    actor_inputs: str = "all"
    # Start the actor and critic independent of q_cur, p_cur and d (first-layer weights on
    # those inputs zero); the absolute mapping needs only p_tar. Still trained.
    zero_init_nuisance: bool = True
    # Adam moves each parameter by about lr per step whatever its gradient, so with one
    # learning rate the log-std could shrink by at most ~lr * steps per iteration; it
    # gets this multiple of the learning rate instead.
    log_std_lr_scale: float = 10.0
    alpha_max: float = 2000.0
    # The policy mean keeps jittering at a constant KL per update, so the last iterate
    # is a noisy sample. If ema_decay > 0, an exponential moving average of the actor's
    # weights (this decay per iteration, less in the first iterations: at iteration t
    # min(ema_decay, t / (t + 9))) is kept and checked on the held-out targets too.
    ema_decay: float = 0.0
    # Return (and stop on) the actor with the best held-out success seen at any iteration
    # (the averaged one when ema_decay > 0) rather than the last one: early stopping on
    # a validation set; the pool's success rates are measured afterwards on other targets.
    keep_best: bool = False
    # A warm-started actor meets a fresh critic, whose advantages are noise until it has
    # learnt the values: for this many first iterations only the critic is trained (the
    # actor and the adaptive learning rate stay as they are).
    critic_warmup: int = 0
    # Stopping: whichever comes first.
    max_iterations: int = 2000
    max_seconds: float = math.inf
    stop_success: float = math.inf  # stop once the held-out check reaches this
    eval_targets: int = 2048  # held-out targets of the per-iteration check
    checkpoint_every: int = 25

    @property
    def num_envs(self) -> int:
        if self.batch_size % self.num_steps:
            raise ValueError(
                f"batch_size {self.batch_size} must be a multiple of num_steps {self.num_steps}"
            )
        return self.batch_size // self.num_steps

    def check(self) -> None:
        """ValueError naming the option (and its `star train` flag) that cannot work."""
        if self.critic_warmup < 0:
            raise ValueError(f"critic_warmup must be >= 0, got {self.critic_warmup}")
        if self.actor_inputs not in ("all", "target"):
            raise ValueError(
                "actor_inputs (--actor-inputs) must be 'all' or 'target', "
                f"got {self.actor_inputs!r}"
            )
        if self.antithetic and self.group_size % 2:
            raise ValueError("antithetic exploration needs an even group_size (tasks in pairs)")
        if self.std_joint_ratio and (self.std_joint_ratio < 1 or self.std_feedback <= 0):
            raise ValueError(
                f"std_joint_ratio (--std-joint-ratio) {self.std_joint_ratio}: must be 0 (the "
                "same std for every joint) or >= 1 (widest joint std / narrowest), and needs "
                "the steered std (std_feedback > 0)"
            )
        if not 0 <= self.hard_task_share <= 1:
            raise ValueError(
                f"hard_task_share (--hard-task-share) {self.hard_task_share}: must be in [0, 1]"
            )
        if self.hard_task_share and self.actor_inputs != "target":
            raise ValueError(
                "hard_task_share (--hard-task-share) needs actor_inputs 'target' "
                "(--actor-inputs target), so that a target's error does not depend on the start"
            )
        if not self.hard_task_power > 0:
            raise ValueError(
                f"hard_task_power (--hard-task-power) {self.hard_task_power}: must be > 0"
            )
        if self.bound_coef < 0:
            raise ValueError(f"bound_coef (--bound-coef) {self.bound_coef}: must be >= 0")

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["max_seconds"] = None if math.isinf(self.max_seconds) else self.max_seconds
        d["stop_success"] = None if math.isinf(self.stop_success) else self.stop_success
        return d


def mlp(n_in: int, width: int, n_out: int, out_gain: float) -> nn.Sequential:
    """Linear-tanh x4 then Linear; orthogonal init (gain sqrt 2 hidden, out_gain last)."""
    dims = [n_in] + [width] * 4
    layers: list[nn.Module] = []
    for a, b in zip(dims[:-1], dims[1:], strict=True):
        lin = nn.Linear(a, b)
        nn.init.orthogonal_(lin.weight, math.sqrt(2.0))
        nn.init.zeros_(lin.bias)
        layers += [lin, nn.Tanh()]
    last = nn.Linear(width, n_out)
    nn.init.orthogonal_(last.weight, out_gain)
    nn.init.zeros_(last.bias)
    layers.append(last)
    return nn.Sequential(*layers)


class Normaliser(nn.Module):
    """Fixed affine map x -> (x - mean) / std (buffers, not trained)."""

    mean: torch.Tensor
    std: torch.Tensor

    def __init__(self, mean: torch.Tensor, std: torch.Tensor) -> None:
        super().__init__()
        self.register_buffer("mean", mean.clone().float())
        self.register_buffer("std", std.clone().float())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.std


class Actor(nn.Module):
    """Gaussian policy; `forward` gives the mean joint targets in radians."""

    # buffers, declared for the type checker (register_buffer does not type them)
    centre: torch.Tensor
    half_range: torch.Tensor
    input_mask: torch.Tensor

    def __init__(
        self, norm: Normaliser, K: int, lo: np.ndarray, hi: np.ndarray, init_log_std: float
    ) -> None:
        super().__init__()
        n = len(lo)
        self.norm = norm
        self.net = mlp(norm.mean.numel(), K, n, out_gain=0.01)
        self.register_buffer("centre", torch.as_tensor((lo + hi) / 2, dtype=torch.float32))
        self.register_buffer("half_range", torch.as_tensor((hi - lo) / 2, dtype=torch.float32))
        self.log_std = nn.Parameter(torch.full((n,), float(init_log_std)))
        self.register_buffer("input_mask", torch.ones(norm.mean.numel()))

    def mask_to_target(self) -> None:
        """Read only p_tar (Eq. 2 entries n+3 .. n+5); zero the other inputs' weights."""
        n = self.half_range.numel()
        self.input_mask.zero_()
        self.input_mask[n + 3 : n + 6] = 1.0
        with torch.no_grad():
            cast(nn.Linear, self.net[0]).weight.mul_(self.input_mask)

    def forward_u(self, obs: torch.Tensor) -> torch.Tensor:
        """Mean in normalised action units (u = 0 is mid-range, +-1 the limits)."""
        return self.net(self.norm(obs) * self.input_mask)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.centre + self.half_range * self.forward_u(obs)

    def import_layers(self, layers: Sequence[tuple[np.ndarray, np.ndarray]]) -> None:
        """Set the weights so that export_layers() gives `layers` back (a warm start from
        a deployed actor, e.g. a neighbour's turned one). Inputs this actor's mask holds
        at zero must have zero weights in `layers`."""
        lins = [m for m in self.net if isinstance(m, nn.Linear)]
        if len(layers) != len(lins):
            raise ValueError(f"expected {len(lins)} layers, got {len(layers)}")
        mask = self.input_mask.double().numpy()
        for li, (lin, (W, b)) in enumerate(zip(lins, layers, strict=True)):
            W = np.asarray(W, dtype=np.float64)
            b = np.asarray(b, dtype=np.float64)
            if W.shape != tuple(lin.weight.shape) or b.shape != tuple(lin.bias.shape):
                raise ValueError(
                    f"layer {li}: W {W.shape}, b {b.shape} do not fit "
                    f"{tuple(lin.weight.shape)}, {tuple(lin.bias.shape)}"
                )
            if li == 0:
                if np.any(W[:, mask == 0.0] != 0.0):
                    raise ValueError("the actor reads inputs this actor's mask holds at zero")
                mean = self.norm.mean.double().numpy()
                b = b + W @ mean
                W = W * self.norm.std.double().numpy()[None, :]
            if li == len(lins) - 1:
                half = self.half_range.double().numpy()
                W = W / half[:, None]
                b = (b - self.centre.double().numpy()) / half
            with torch.no_grad():
                lin.weight.copy_(torch.from_numpy(W))
                lin.bias.copy_(torch.from_numpy(b))

    def export_layers(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """The deployable actor: 5 (W (out, in), b) float32 pairs on raw observations.

        Layer 0 absorbs the observation normalisation: W0' = W0 / std,
        b0' = b0 - W0' mean. Layer 4 absorbs the action map: W4' = half * W4,
        b4' = centre + half * b4. Computed in float64, stored float32.
        """
        lins = [m for m in self.net if isinstance(m, nn.Linear)]
        out: list[tuple[np.ndarray, np.ndarray]] = []
        for li, lin in enumerate(lins):
            W = lin.weight.detach().double().numpy().copy()
            b = lin.bias.detach().double().numpy().copy()
            if li == 0:
                mean = self.norm.mean.double().numpy()
                std = self.norm.std.double().numpy()
                W = W * self.input_mask.double().numpy()[None, :] / std[None, :]
                b = b - W @ mean
            if li == len(lins) - 1:
                half = self.half_range.double().numpy()
                W = half[:, None] * W
                b = self.centre.double().numpy() + half * b
            out.append((W.astype(np.float32), b.astype(np.float32)))
        return out


class Critic(nn.Module):
    def __init__(self, norm: Normaliser, width: int) -> None:
        super().__init__()
        self.norm = norm
        self.net = mlp(norm.mean.numel(), width, 1, out_gain=1.0)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(self.norm(obs)).squeeze(-1)


def measure_normaliser(env: TorchReachEnv, n: int = 8192, seed: int = 0) -> Normaliser:
    """Mean / std (floored at 1e-3) of n initial task observations of env's partition.

    Tasks drawn as the environment draws them (start uniform in the joint
    limits or from its start bank, target from the partition), with their own
    seeded generator.
    """
    from star.envs import observation

    rng = np.random.default_rng([seed, env.partition, 5])
    q = torch.as_tensor(env.sample_starts(n, rng), dtype=torch.float32)
    tar = torch.as_tensor(env.bank.draw(n, rng), dtype=torch.float32)
    obs = observation(q, env._fk(q), tar)
    return Normaliser(obs.mean(0), obs.std(0).clamp_min(1e-3))


def _task_obs(env: TorchReachEnv, starts: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    p0 = env._fk(starts)
    return torch.cat([starts, p0, targets, (p0 - targets).norm(dim=-1, keepdim=True)], -1)


def _clip(env: TorchReachEnv, q: torch.Tensor) -> torch.Tensor:
    return torch.maximum(torch.minimum(q, env.hi), env.lo)


@torch.no_grad()
def mean_action(
    actor: Callable[[torch.Tensor], torch.Tensor],
    env: TorchReachEnv,
    starts: torch.Tensor,
    targets: torch.Tensor,
) -> torch.Tensor:
    """The policy mean's joint targets (rad), clipped to the limits as the env clips them,
    for (start q, target) pairs."""
    return _clip(env, actor(_task_obs(env, starts, targets)))


@torch.no_grad()
def one_shot_checks(
    actors: Sequence[nn.Module], env: TorchReachEnv, starts: torch.Tensor, targets: torch.Tensor
) -> list[torch.Tensor]:
    """one_shot_check of several actors on the same pairs, in one FK pass for all of them
    (training checks the iterate and the weight average every iteration)."""
    obs = _task_obs(env, starts, targets)
    q = torch.cat([_clip(env, a(obs)) for a in actors])
    d = (env._fk(q) - targets.repeat(len(actors), 1)).norm(dim=-1)
    return list(d.split(len(targets)))


@torch.no_grad()
def rollout_checks(
    actors: Sequence[Actor], env: TorchReachEnv, starts: torch.Tensor, targets: torch.Tensor
) -> list[torch.Tensor]:
    """Relative mapping: final distances (m) of each actor's policy mean run kinematically
    from `starts` for up to env.cfg.episode_steps steps, a task stopping once d <= tau
    (as the runtime stops it)."""
    k = len(actors)
    tar = targets.repeat(k, 1)
    q = starts.repeat(k, 1).clone()
    p = env._fk(q)
    d = (p - tar).norm(dim=-1)
    for _ in range(env.cfg.episode_steps):
        act = d > env.cfg.tau
        if not act.any():
            break
        obs = _task_obs(env, q, tar)
        dq = torch.cat([a(o) for a, o in zip(actors, obs.split(len(targets)), strict=True)])
        step = cast(float, env.max_step)  # a relative env always has one
        q_new = _clip(env, q + dq.clamp(-step, step))
        q = torch.where(act[:, None], q_new, q)
        p = env._fk(q)
        d = (p - tar).norm(dim=-1)
    return list(d.split(len(targets)))


def held_out_tasks(env: TorchReachEnv, n: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The (start q, target) pairs of the per-iteration held-out check (rad, metres):
    a draw of env's partition seeded apart from the training targets."""
    from star.task_space import sample_targets

    rng = np.random.default_rng([seed, 424242])
    xyz, _ = sample_targets(env.robot, env.P, env.partition, n, rng)
    starts = torch.as_tensor(env.sample_starts(n, rng), dtype=torch.float32)
    return starts, torch.as_tensor(xyz, dtype=torch.float32)


def one_shot_check(
    actor: Actor, env: TorchReachEnv, starts: torch.Tensor, targets: torch.Tensor
) -> torch.Tensor:
    """Kinematic one-shot distances (m) of the policy mean on fixed (start q, target) pairs."""
    return one_shot_checks([actor], env, starts, targets)[0]


def joint_sensitivity(
    actor: Callable[[torch.Tensor], torch.Tensor],
    env: TorchReachEnv,
    starts: torch.Tensor,
    targets: torch.Tensor,
) -> torch.Tensor:
    """Per joint, the median end-effector speed (m per unit of normalised action) at
    the actions of `actor` (observation -> joint targets, rad) on (start, target)
    pairs: |column j of the Jacobian| x the joint's half range."""
    q = mean_action(actor, env, starts, targets).requires_grad_(True)
    with torch.enable_grad():
        p = env._fk(q)
        # each row of p depends on its own row of q only, so one backward per coordinate
        # gives that coordinate's row of every task's Jacobian
        rows = [torch.autograd.grad(p[:, c].sum(), q, retain_graph=c < 2)[0] for c in range(3)]
    col_norm = torch.stack(rows, 1).norm(dim=1)  # (N, n)
    lo, hi = env.robot.joint_limits
    half = torch.as_tensor((hi - lo) / 2, dtype=torch.float32)  # as Actor.half_range
    return (col_norm * half).median(0).values


@torch.no_grad()
def bank_distances(actor: Actor, env: TorchReachEnv) -> torch.Tensor:
    """One-shot distance (m) of the policy mean on every target of env's bank, for an
    actor that reads p_tar only (the start does not matter, so zeros stand in)."""
    tar = torch.as_tensor(env.bank.xyz, dtype=torch.float32)
    return one_shot_check(actor, env, torch.zeros(len(tar), env.dof), tar)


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
    var_y = torch.var(y)
    return float("nan") if var_y == 0 else float(1 - torch.var(y - y_pred) / var_y)


@dataclass
class PPOResult:
    actor: Actor
    layers: list[tuple[np.ndarray, np.ndarray]]
    iterations: int
    seconds: float  # wall-clock training time, summed over resumed segments
    success: float  # held-out kinematic one-shot success rate of the returned actor
    median_distance: float
    history: list[dict[str, float]] = field(default_factory=list)


LOG_FIELDS = [
    "iteration",
    "seconds",
    "samples",
    "success",
    "mean_distance",
    "median_distance",
    "rollout_success",
    "rollout_median_distance",
    "approx_kl",
    "clip_fraction",
    "explained_variance",
    "value_loss",
    "policy_loss",
    "learning_rate",
    "mean_std",
    "alpha",
    "ema_success",
    "ema_median_distance",
]


CHECKPOINT_KEYS = ("actor", "critic", "optimizer", "iteration", "seconds", "history", "K")


def load_checkpoint(path: Path) -> dict[str, Any]:
    """A run's checkpoint.pt, loaded with torch's weights-only unpickler (tensors, plain
    containers and numbers; no other object is ever built, so a shared run folder cannot
    carry code that runs on resume). Anything else is a ValueError saying so."""
    import pickle

    try:
        ck = torch.load(path, weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, EOFError, OSError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ValueError(
            f"{path} is not a STAR training checkpoint that can be loaded safely "
            f"({first[:200]}); move it away to start the run afresh"
        ) from None
    if not isinstance(ck, dict) or any(k not in ck for k in CHECKPOINT_KEYS):
        raise ValueError(
            f"{path} is not a STAR training checkpoint (it lacks "
            f"{[k for k in CHECKPOINT_KEYS if not isinstance(ck, dict) or k not in ck]}); "
            "move it away to start the run afresh"
        )
    return ck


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
    if env.num_envs != cfg.num_envs:
        raise ValueError(f"env has {env.num_envs} environments, config needs {cfg.num_envs}")
    if cfg.group_size != env.group:
        raise ValueError(
            f"group_size {cfg.group_size} needs an env built with group={cfg.group_size}"
        )
    cfg.check()
    relative = env.mapping == "relative"
    if relative and (
        cfg.actor_inputs != "all" or cfg.hard_task_share or cfg.std_feedback or cfg.group_size > 1
    ):
        raise ValueError(
            "a relative mapping reads the current joints and takes many steps per task: it "
            "needs actor_inputs 'all', no hard_task_share, no std_feedback and group_size 1"
        )
    torch.manual_seed(seed)
    if relative:  # the actor's range is the joint change per step
        step = cast(float, env.max_step)  # a relative env always has one
        lo, hi = np.full(env.dof, -step), np.full(env.dof, step)
    else:
        lo, hi = env.robot.joint_limits
    norm = measure_normaliser(env, seed=seed)
    actor = Actor(norm, K, lo, hi, cfg.init_log_std)
    critic = Critic(Normaliser(norm.mean, norm.std), cfg.critic_width)
    # a relative step depends on where the arm is, so only the absolute mapping starts
    # blind to the start
    if cfg.zero_init_nuisance and not relative:
        n_j = env.dof
        with torch.no_grad():
            for net in (actor.net, critic.net):
                first = cast(nn.Linear, net[0])
                first.weight[:, : n_j + 3] = 0.0
                first.weight[:, -1] = 0.0
    if cfg.actor_inputs == "target":
        actor.mask_to_target()
    if init_actor is not None:
        init_actor(actor)
    if cfg.std_feedback > 0:
        actor.log_std.requires_grad_(False)
    ema = copy.deepcopy(actor).requires_grad_(False) if cfg.ema_decay > 0 else None
    best: dict[str, Any] = {"success": -1.0, "median": math.inf, "state": None}
    # With task groups the advantage needs no value estimate, so the critic is neither
    # evaluated nor trained (about a third of an iteration's time at K = 48).
    uses_critic = cfg.group_size == 1
    trained = list(actor.parameters()) + (list(critic.parameters()) if uses_critic else [])
    params = [p for p in trained if p.requires_grad]
    others = [p for p in params if p is not actor.log_std]
    groups: list[dict[str, Any]] = [{"params": others, "scale": 1.0}]
    if actor.log_std.requires_grad:
        groups.append({"params": [actor.log_std], "scale": cfg.log_std_lr_scale})
    for g in groups:
        g["lr"] = cfg.learning_rate * g["scale"]
    # foreach: one fused call per step instead of a Python loop over parameters (the CPU
    # default); the same numbers, bit for bit
    opt = torch.optim.Adam(groups, lr=cfg.learning_rate, eps=1e-5, foreach=True)
    ev_start, ev_tar = held_out_tasks(env, cfg.eval_targets, seed)
    if init_actor is not None and cfg.keep_best:
        # a warm start competes too, so fine-tuning never returns a worse actor than it got
        d0 = (rollout_checks if relative else one_shot_checks)([actor], env, ev_start, ev_tar)[0]
        best = {
            "success": float((d0 <= env.cfg.tau).float().mean()),
            "median": float(d0.median()),
            "iteration": 0,
            "state": copy.deepcopy(actor.state_dict()),
        }

    start_it, seconds_before, history = 0, 0.0, []
    sens: torch.Tensor | None = None  # joint_sensitivity, for std_joint_ratio
    ckpt_path = Path(run_dir) / "checkpoint.pt" if run_dir else None
    log_path = Path(run_dir) / "log.csv" if run_dir else None
    if run_dir:
        Path(run_dir).mkdir(parents=True, exist_ok=True)
    if ckpt_path is not None and ckpt_path.is_file():
        ck = load_checkpoint(ckpt_path)
        try:
            actor.load_state_dict(ck["actor"])
            critic.load_state_dict(ck["critic"])
            opt.load_state_dict(ck["optimizer"])
        except (RuntimeError, ValueError) as exc:  # another robot, K or critic width
            raise ValueError(
                f"{ckpt_path} holds a run of another shape (K={ck.get('K')}, not {K}, or "
                f"another robot or critic width), so it cannot be continued; use an empty "
                f"run folder ({str(exc).splitlines()[0]})"
            ) from exc
        start_it, seconds_before, history = ck["iteration"], ck["seconds"], ck["history"]
        if ema is not None and ck.get("ema") is not None:
            ema.load_state_dict(ck["ema"])
        best = ck.get("best", best)
        sens = ck.get("sensitivity")
        if ck.get("bank_priority") is not None:
            env.bank.set_priority(ck["bank_priority"].numpy(), cfg.hard_task_share)
        torch.set_rng_state(ck["torch_rng"])
        env.rng.bit_generator.state = ck["env_rng"]
        env.q, env.p, env.tar, env.t = (ck["env_state"][k] for k in ("q", "p", "tar", "t"))
        next_obs = env.obs()
        if log_path is not None:  # rows logged after the checkpoint are redone: drop them
            with open(log_path, "w", newline="") as f:
                w = csv.writer(f)
                w.writerow(LOG_FIELDS)
                w.writerows([row.get(k, "") for k in LOG_FIELDS] for row in history)
    else:
        next_obs = env.reset()
        if log_path is not None:
            with open(log_path, "w", newline="") as f:
                csv.writer(f).writerow(LOG_FIELDS)

    T, N, n = cfg.num_steps, env.num_envs, env.dof
    obs_buf = torch.zeros(T, N, env.obs_dim)
    act_buf = torch.zeros(T, N, n)
    logp_buf = torch.zeros(T, N)
    rew_buf = torch.zeros(T, N)
    done_buf = torch.zeros(T, N)
    val_buf = torch.zeros(T, N)
    label = progress if isinstance(progress, str) else ""
    bar = (
        ProgressBar(cfg.max_iterations, max_seconds=cfg.max_seconds, label=label)
        if progress
        else None
    )
    t0 = time.monotonic()
    it = start_it
    success = med = float("nan")

    def save_checkpoint() -> None:
        if ckpt_path is None:
            return
        tmp = ckpt_path.with_suffix(".tmp")
        torch.save(
            {
                "actor": actor.state_dict(),
                "critic": critic.state_dict(),
                "optimizer": opt.state_dict(),
                "iteration": it,
                "seconds": seconds_before + time.monotonic() - t0,
                "history": history,
                "torch_rng": torch.get_rng_state(),
                "env_rng": env.rng.bit_generator.state,
                "env_state": {"q": env.q, "p": env.p, "tar": env.tar, "t": env.t},
                "ema": None if ema is None else ema.state_dict(),
                "best": best,
                "sensitivity": sens,
                "bank_priority": None
                if env.bank.priority is None
                else torch.from_numpy(env.bank.priority),
                "config": cfg.to_dict(),
                "K": K,
                "seed": seed,
            },
            tmp,
        )
        os.replace(tmp, ckpt_path)

    while it < cfg.max_iterations:
        if seconds_before + time.monotonic() - t0 >= cfg.max_seconds:
            break
        if cfg.alpha_adapt > 0 and history:
            env.cfg.alpha = float(
                np.clip(
                    cfg.alpha_adapt / max(history[-1][f"{cfg.alpha_stat}_distance"], 1e-6),
                    cfg.alpha_min,
                    cfg.alpha_max,
                )
            )
        if cfg.std_feedback > 0 and history:
            h = history[-1]
            step = 0.5 * math.log(
                cfg.std_feedback * h["median_distance"] / max(h["rollout_median_distance"], 1e-9)
            )
            if cfg.std_joint_ratio > 0:
                if sens is None or it % 10 == 0:
                    # the mapping moves slowly; every iteration would cost ~12% more
                    sens = joint_sensitivity(actor, env, ev_start, ev_tar)
                want = (sens.max() / sens.clamp_min(1e-12)).clamp(1.0, cfg.std_joint_ratio).log()
                with torch.no_grad():
                    cur = actor.log_std - actor.log_std.min()
                    actor.log_std.add_((step + want - cur).clamp(-0.1, 0.1))
            else:
                with torch.no_grad():
                    actor.log_std.add_(max(-0.1, min(0.1, step)))
        if cfg.hard_task_share > 0 and it % 25 == 0:
            weight = bank_distances(actor, env).double().numpy() ** cfg.hard_task_power
            env.bank.set_priority(weight, cfg.hard_task_share)
        # ---- rollout (Algorithm 2, lines 3-5) ----
        roll_d = []
        with torch.no_grad():
            for t in range(T):
                obs_buf[t] = next_obs
                mean_u = actor.forward_u(next_obs)
                std = actor.log_std.exp()
                if cfg.antithetic:
                    eps = torch.randn(N // 2, n)
                    eps = torch.cat([eps, -eps])
                else:
                    eps = torch.randn_like(mean_u)
                u = mean_u + std * eps
                logp_buf[t] = gaussian_log_prob(u, mean_u, std)
                act_buf[t] = u
                if uses_critic:
                    val_buf[t] = critic(next_obs)
                next_obs, r, term, trunc, info = env.step(actor.centre + actor.half_range * u)
                # A truncated task is bootstrapped from the state it ended in.
                if uses_critic and trunc.any():
                    r = r + cfg.gamma * trunc.float() * critic(info["final_obs"])
                rew_buf[t] = r
                done_buf[t] = (term | trunc).float()
                roll_d.append(info["distance"])
            if uses_critic:
                adv = gae_advantages(
                    rew_buf, val_buf, done_buf, critic(next_obs), cfg.gamma, cfg.gae_lambda
                )
                ret = adv + val_buf
            else:  # one-step tasks: compare each action with its group
                adv = group_advantages(rew_buf, cfg.group_size)
                ret = rew_buf
        b_obs, b_act = obs_buf.reshape(T * N, -1), act_buf.reshape(T * N, n)
        b_logp, b_adv = logp_buf.reshape(-1), adv.reshape(-1)
        b_ret, b_val = ret.reshape(-1), val_buf.reshape(-1)
        # ---- clipped update (lines 11-18) ----
        mb = (T * N) // cfg.num_minibatches
        warm = it < cfg.critic_warmup
        kls, clipfracs, vlosses, plosses = [], [], [], []
        for _epoch in range(cfg.update_epochs):
            perm = torch.randperm(T * N)
            for s in range(0, mb * cfg.num_minibatches, mb):
                idx = perm[s : s + mb]
                mean_u = actor.forward_u(b_obs[idx])
                logp = gaussian_log_prob(b_act[idx], mean_u, actor.log_std.exp())
                log_ratio = logp - b_logp[idx]
                ratio = log_ratio.exp()
                with torch.no_grad():
                    kl = ((ratio - 1) - log_ratio).mean()
                    kls.append(float(kl))
                    clipfracs.append(float(((ratio - 1).abs() > cfg.clip_coef).float().mean()))
                a = b_adv[idx]
                if cfg.norm_adv and cfg.group_size == 1:
                    a = (a - a.mean()) / (a.std() + 1e-8)
                pg_loss = torch.max(
                    -a * ratio, -a * ratio.clamp(1 - cfg.clip_coef, 1 + cfg.clip_coef)
                ).mean()
                if uses_critic:
                    v_loss = 0.5 * (critic(b_obs[idx]) - b_ret[idx]).pow(2).mean()
                else:
                    v_loss = torch.zeros(())
                loss = (0.0 if warm else pg_loss) + cfg.vf_coef * v_loss
                if cfg.ent_coef != 0:  # Table I's is 0: skip the term
                    entropy = (0.5 + 0.5 * math.log(2 * math.pi) + actor.log_std).sum()
                    loss = loss - cfg.ent_coef * entropy
                if cfg.bound_coef > 0:
                    outside = (mean_u.abs() - 1.0).clamp_min(0.0)
                    loss = loss + cfg.bound_coef * outside.pow(2).sum(-1).mean()
                opt.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(params, cfg.max_grad_norm)
                opt.step()
                vlosses.append(float(v_loss.detach()))
                plosses.append(float(pg_loss.detach()))
                if cfg.lr_schedule == "adaptive" and not warm:
                    lr = opt.param_groups[0]["lr"]
                    if kl > 2.0 * cfg.desired_kl:
                        lr = max(cfg.lr_min, lr / 1.5)
                    elif kl < cfg.desired_kl / 2.0:
                        lr = min(cfg.lr_max, lr * 1.5)
                    for g in opt.param_groups:
                        g["lr"] = lr * g["scale"]
        it += 1
        if ema is not None:
            # a shorter memory early on, so the average does not drag the initial weights
            decay = min(cfg.ema_decay, it / (it + 9.0))
            with torch.no_grad():
                for pe, p in zip(ema.parameters(), actor.parameters(), strict=True):
                    pe.mul_(decay).add_(p, alpha=1.0 - decay)
        # ---- diagnostics ----
        d_ev, *d_emas = (rollout_checks if relative else one_shot_checks)(
            [actor] if ema is None else [actor, ema], env, ev_start, ev_tar
        )
        success = float((d_ev <= env.cfg.tau).float().mean())
        med = float(d_ev.median())
        ema_success = ema_med = float("nan")
        if ema is not None:
            d_ema = d_emas[0]
            ema_success = float((d_ema <= env.cfg.tau).float().mean())
            ema_med = float(d_ema.median())
        # the actor this run would return now: the average if kept, else the iterate
        cand, cand_success, cand_med = (
            (ema, ema_success, ema_med) if ema is not None else (actor, success, med)
        )
        # better: a higher success, or as high and a smaller median distance
        if cfg.keep_best and (cand_success, -cand_med) > (best["success"], -best["median"]):
            best = {
                "success": cand_success,
                "median": cand_med,
                "iteration": it,
                "state": copy.deepcopy(cand.state_dict()),
            }
        d_roll = torch.cat(roll_d)
        row = {
            "iteration": it,
            "seconds": round(seconds_before + time.monotonic() - t0, 3),
            "samples": it * T * N,
            "success": success,
            "mean_distance": float(d_ev.mean()),
            "median_distance": med,
            "rollout_success": float((d_roll <= env.cfg.tau).float().mean()),
            "rollout_median_distance": float(d_roll.median()),
            "approx_kl": float(np.mean(kls)),
            "clip_fraction": float(np.mean(clipfracs)),
            "explained_variance": explained_variance(b_val, b_ret) if uses_critic else math.nan,
            "value_loss": float(np.mean(vlosses)) if uses_critic else math.nan,
            "policy_loss": float(np.mean(plosses)),
            "learning_rate": opt.param_groups[0]["lr"],
            "mean_std": float(actor.log_std.detach().exp().mean()),
            "alpha": env.cfg.alpha,
            "ema_success": ema_success,
            "ema_median_distance": ema_med,
        }
        history.append(row)
        if log_path is not None:
            with open(log_path, "a", newline="") as f:
                csv.writer(f).writerow([row[k] for k in LOG_FIELDS])
        if bar is not None:
            bar.update(
                it,
                f"{row['seconds']:.0f}s success {success:.3f} "
                f"median {1000 * med:.1f}mm kl {row['approx_kl']:.4f} "
                f"std {row['mean_std']:.4f}"
                + ("" if ema is None else f" ema success {ema_success:.3f}"),
            )
        if it % cfg.checkpoint_every == 0:
            save_checkpoint()
        if cand_success >= cfg.stop_success:
            break
    save_checkpoint()
    seconds = seconds_before + time.monotonic() - t0
    out, which = actor, "last iterate"
    if cfg.keep_best and best["state"] is not None:
        out = copy.deepcopy(actor)
        out.load_state_dict(best["state"])
        success, med = best["success"], best["median"]
        which = (
            f"best {'average' if ema is not None else 'iterate'} (iteration {best['iteration']})"
        )
    elif ema is not None:
        out, success, med, which = ema, ema_success, ema_med, "weight average"
    if bar is not None:
        bar.update(
            it, f"done: {which}, success {success:.3f} median {1000 * med:.1f}mm", force=True
        )
        bar.close()
    return PPOResult(out, out.export_layers(), it, seconds, success, med, history)
