"""A job's steps, and who runs their PPO: one run at a time, or many runs batched.

A job (star.learning.jobs) is written as a generator of its steps: it does its own work
(FK training, turning, physics measurements) and, where it needs PPO, yields a PPORun
and gets back that run's PPOResult. `drive` runs one job's steps, each PPO run by
train_ppo; `run_together` runs several jobs' steps, and PPO runs that share a config
wait for each other and train as one batched program (star.learning.ppo.batched). The
job's code is the same either way.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Generator, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

from star.learning.actor import Actor
from star.learning.envs import TorchReachEnv
from star.learning.ppo import PPOConfig, PPOResult, train_ppo
from star.learning.ppo.batched import check_batchable, train_ppo_batched

R = TypeVar("R")


@dataclass
class PPORun:
    """A PPO run a job asks for: train_ppo's arguments. label names its progress line
    ("" for none)."""

    env: TorchReachEnv
    K: int
    cfg: PPOConfig
    seed: int
    run_dir: str | None
    init_actor: Callable[[Actor], None] | None
    label: str

    def train(self) -> PPOResult:
        """This run alone, by train_ppo."""
        return train_ppo(self.env, self.K, self.cfg, seed=self.seed, run_dir=self.run_dir,
                         init_actor=self.init_actor, progress=self.label or False)  # fmt: skip

    def batchable_with(self, other: PPORun) -> bool:
        """Whether the two can train in one batch: one width, one config, a batchable one."""
        if self.K != other.K or self.cfg != other.cfg or self.env.num_envs != other.env.num_envs:
            return False
        try:
            check_batchable(self.cfg, self.env)
        except ValueError:
            return False
        return True


# a job's steps: yields the PPO runs it needs, is sent each one's result, returns its own
Steps = Generator[PPORun, PPOResult, R]


class Clock:
    """A job's own seconds: wall time, except while it waits for a yielded PPO run, which
    counts as that run's seconds (its share of a batch's time)."""

    def __init__(self) -> None:
        self.t0, self.other = time.monotonic(), 0.0

    def paused(self, run: PPORun) -> Generator[PPORun, PPOResult, PPOResult]:
        """yield from clock.paused(run): the run's result, its seconds counted."""
        t = time.monotonic()
        res = yield run
        self.other += time.monotonic() - t - res.seconds
        return res

    def seconds(self) -> float:
        return time.monotonic() - self.t0 - self.other


def drive(steps: Steps[R]) -> R:
    """One job's steps, each PPO run trained alone (train_ppo)."""
    try:
        run = next(steps)
        while True:
            run = steps.send(run.train())
    except StopIteration as done:
        return done.value


def run_together(jobs: Sequence[Steps[R]]) -> list[R]:
    """Several jobs' steps in this process: each job's own steps one job after another,
    and the PPO runs they ask for trained together, each batch of runs that can train
    together (PPORun.batchable_with) as one batched program. Results in order."""
    results: dict[int, R] = {}
    asks: dict[int, PPORun] = {}

    def advance(i: int, value: Any) -> None:
        try:
            asks[i] = jobs[i].send(value)  # (None starts a fresh generator)
        except StopIteration as done:
            results[i] = done.value

    for i in range(len(jobs)):
        advance(i, None)
    while asks:
        first = min(asks)
        group = [i for i in sorted(asks) if asks[first].batchable_with(asks[i])]
        if len(group) < 2:
            run = asks.pop(first)
            advance(first, run.train())
            continue
        runs = [asks.pop(i) for i in group]
        label = f"{len(runs)} actors, batched PPO:"
        out = train_ppo_batched(
            [r.env for r in runs],
            runs[0].K,
            runs[0].cfg,
            [r.seed for r in runs],
            [r.run_dir for r in runs],
            progress=label,
            init_actors=[r.init_actor for r in runs],
        )
        for i, res in zip(group, out, strict=True):
            advance(i, res)
    return [results[i] for i in range(len(jobs))]


__all__ = ["Clock", "PPORun", "Steps", "drive", "run_together"]
