"""The actor and critic networks and their held-out checks, shared by both trainers.

Actor: observation (Eq. 2) -> 4 hidden tanh layers of K units -> n outputs, the mean
of a diagonal Gaussian over the absolute joint targets (radians); the log standard
deviation is a learned, state-independent vector. Critic: the same shape with its own
width (only the actor is deployed, so only the actor is sized). Both see the
observation through a fixed affine normalisation measured once from the environment's
initial observations, and the actor's output u maps to joint angles by
q = centre + half_range * u; `Actor.export_layers` folds both maps into the first and
last layers, so a deployed actor is exactly 5 (W, b) pairs on raw radians / metres.

The checks run the policy mean on fixed held-out (start, target) pairs, kinematically:
one shot (the absolute mapping) or up to episode_steps steps (the relative one).
star.learning.ppo trains these networks by PPO, star.learning.fk_trainer by gradient
descent through FK.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import cast

import numpy as np
import torch
from torch import nn

from star.learning.envs import TorchReachEnv
from star.learning.episode import rollout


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
    from star.learning.envs import observation

    rng = np.random.default_rng([seed, env.partition, 5])
    q = torch.as_tensor(env.sample_starts(n, rng), dtype=torch.float32)
    tar = torch.as_tensor(env.bank.draw(n, rng), dtype=torch.float32)
    obs = observation(q, env._fk(q), tar)
    return Normaliser(obs.mean(0), obs.std(0).clamp_min(1e-3))


def task_obs(env: TorchReachEnv, starts: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    """Eq. 2's observations of (start q, target) pairs (rad, m): the arm at its start."""
    p0 = env._fk(starts)
    return torch.cat([starts, p0, targets, (p0 - targets).norm(dim=-1, keepdim=True)], -1)


@torch.no_grad()
def mean_action(
    actor: Callable[[torch.Tensor], torch.Tensor],
    env: TorchReachEnv,
    starts: torch.Tensor,
    targets: torch.Tensor,
) -> torch.Tensor:
    """The policy mean's joint targets (rad), clipped to the limits as the env clips them,
    for (start q, target) pairs."""
    return env.clip(actor(task_obs(env, starts, targets)))


@torch.no_grad()
def one_shot_checks(
    actors: Sequence[nn.Module], env: TorchReachEnv, starts: torch.Tensor, targets: torch.Tensor
) -> list[torch.Tensor]:
    """one_shot_check of several actors on the same pairs, in one FK pass for all of them
    (training checks the iterate and the weight average every iteration)."""
    obs = task_obs(env, starts, targets)
    q = torch.cat([env.clip(a(obs)) for a in actors])
    d = (env._fk(q) - targets.repeat(len(actors), 1)).norm(dim=-1)
    return list(d.split(len(targets)))


@torch.no_grad()
def rollout_checks(
    actors: Sequence[nn.Module], env: TorchReachEnv, starts: torch.Tensor, targets: torch.Tensor
) -> list[torch.Tensor]:
    """Relative mapping: final distances (m) of each actor's policy mean run kinematically
    from `starts` for up to env.cfg.episode_steps steps, a task stopping once d <= tau
    (as the runtime stops it): star.learning.episode.rollout, all actors in one batch."""
    n = len(targets)
    max_step = cast(float, env.max_step)  # a relative env always has one

    def step(q: torch.Tensor, p: torch.Tensor, tar: torch.Tensor) -> torch.Tensor:
        obs = task_obs(env, q, tar)
        dq = torch.cat([a(o) for a, o in zip(actors, obs.split(n), strict=True)])
        return env.clip(q + dq.clamp(-max_step, max_step))

    k, cfg = len(actors), env.cfg
    q0, tar = starts.repeat(k, 1), targets.repeat(k, 1)
    _, d, _ = rollout(step, env._fk, q0, tar, cfg.episode_steps, cfg.tau, gather=False)
    return list(d.split(n))


def held_out_tasks(env: TorchReachEnv, n: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The (start q, target) pairs of the per-iteration held-out check (rad, metres):
    a draw of env's partition seeded apart from the training targets."""
    from star.kinematics.task_space import sample_targets

    rng = np.random.default_rng([seed, 424242])
    xyz, _ = sample_targets(env.robot, env.P, env.partition, n, rng, env.r_xy_max, env.r_xy_min)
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


__all__ = [
    "Actor",
    "Critic",
    "Normaliser",
    "bank_distances",
    "held_out_tasks",
    "joint_sensitivity",
    "mean_action",
    "measure_normaliser",
    "mlp",
    "one_shot_check",
    "one_shot_checks",
    "rollout_checks",
    "task_obs",
]
