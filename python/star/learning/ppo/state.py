"""What one PPO run holds while it trains (Run), a rollout (Batch), an actor it may
return (Candidate), and the interface of a research option in the loop (Strategy)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import torch
from torch import nn

from star.learning.actor import Actor, Critic, one_shot_checks, rollout_checks
from star.learning.envs import TorchReachEnv
from star.learning.flat_adam import FlatAdam
from star.learning.ppo.config import PPOConfig


@dataclass
class Candidate:
    """An actor the run may return, its held-out check (success fraction, median
    distance in m) and what it is ("last iterate", "weight average", ...)."""

    actor: Actor
    success: float
    median: float
    label: str


class Strategy:
    """A research option in the loop. The core calls each hook at its step of Algorithm 2,
    in the order of PPOConfig's options; the defaults do nothing."""

    def prepare(self, actor: Actor) -> None:
        """The actor is built (and warm-started), the optimiser not yet: a parameter
        frozen here is not trained."""

    def begin(self, run: Run) -> None:
        """The run is set up, before a checkpoint is read."""

    def before_rollout(self, run: Run) -> None:
        """Before Algorithm 2's rollout (line 3), from the last iteration's check."""

    def loss(self, run: Run, mean_u: torch.Tensor) -> torch.Tensor | None:
        """A term added to a minibatch's loss, given its policy means (normalised)."""
        return None

    def after_update(self, run: Run) -> None:
        """After the update (line 18); run.it already counts this iteration."""

    def checked_actor(self) -> Actor | None:
        """Another actor to put through the held-out check beside the iterate."""
        return None

    def after_check(
        self, run: Run, row: dict[str, float], d: torch.Tensor | None, current: Candidate
    ) -> Candidate:
        """After the held-out check: d are checked_actor's final distances (m); row is the
        log row, to fill in. Returns the actor the run would return now (the stopping
        criterion reads its success)."""
        return current

    def returned(self, run: Run, row: dict[str, float], current: Candidate) -> Candidate:
        """At the end: the actor the run returns, given the last log row."""
        return current

    def save(self) -> dict[str, Any]:
        """The checkpoint entries of this option's state."""
        return {}

    def load(self, run: Run, ck: dict[str, Any]) -> None:
        """Continue from a checkpoint's entries (absent in one saved without the option)."""


@dataclass
class Batch:
    """One rollout, flattened over (step, environment) for the update."""

    obs: torch.Tensor
    act: torch.Tensor
    logp: torch.Tensor
    adv: torch.Tensor
    ret: torch.Tensor
    val: torch.Tensor
    distances: torch.Tensor  # every step's final distance (m), for the log


@dataclass
class Run:
    """One training run's state: what a checkpoint holds, and what every step reads."""

    env: TorchReachEnv
    cfg: PPOConfig
    K: int
    seed: int
    actor: Actor
    critic: Critic
    opt: FlatAdam
    params: list[nn.Parameter]  # what the optimiser trains (gradients clipped together)
    parts: list[Strategy]  # the research options switched on
    ev_start: torch.Tensor  # held-out check pairs (rad, m)
    ev_tar: torch.Tensor
    it: int = 0
    seconds_before: float = 0.0  # training time of earlier, resumed segments
    history: list[dict[str, float]] = field(default_factory=list)
    # the warm start it was given (sha256 of its state; "" without one): a checkpoint
    # continues this run only if it started from the same actor
    start_sha256: str = ""
    buffers: dict[str, torch.Tensor] = field(default_factory=dict)  # rollout storage

    @property
    def uses_critic(self) -> bool:
        """Task groups need no value estimate: the critic is then neither run nor trained."""
        return self.cfg.groups is None

    @property
    def relative(self) -> bool:
        """The baselines' joint-change mapping."""
        return self.env.mapping == "relative"

    def checks(self, actors: Sequence[nn.Module]) -> list[torch.Tensor]:
        """Held-out final distances (m) of each actor's policy mean."""
        check = rollout_checks if self.relative else one_shot_checks
        return check(actors, self.env, self.ev_start, self.ev_tar)


__all__ = ["Batch", "Candidate", "Run", "Strategy"]
