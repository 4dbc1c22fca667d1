"""The research options in the loop: each one a Strategy (star.learning.ppo.state) built
from its config (star.learning.ppo.config), hooked into the steps of Algorithm 2.

Before a rollout: SteerAlpha (the reward's alpha), SteerStd (the exploration std),
DrawHardTasks (the training targets). In the loss: PenaliseBounds. Which actor is
returned: AverageWeights (a moving average), KeepBest (the best held-out check). Task
groups are not a hook but the other way to estimate advantages (no critic); the core's
rollout and update read cfg.groups.
"""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np
import torch

from star.learning.actor import Actor, bank_distances, joint_sensitivity
from star.learning.ppo.config import (
    AlphaAdapt,
    BoundPenalty,
    HardTasks,
    PPOConfig,
    StdSteering,
    WeightAverage,
)
from star.learning.ppo.state import Candidate, Run, Strategy


class SteerAlpha(Strategy):
    """AlphaAdapt: alpha = scale / the last check's distance, within [lowest, highest]."""

    def __init__(self, option: AlphaAdapt) -> None:
        self.option = option

    def before_rollout(self, run: Run) -> None:
        if not run.history:
            return
        o, distance = self.option, run.history[-1][f"{self.option.stat}_distance"]
        run.env.cfg.alpha = float(np.clip(o.scale / max(distance, 1e-6), o.lowest, o.highest))


class SteerStd(Strategy):
    """StdSteering: the log-std frozen for the optimiser and moved after each iteration
    towards feedback x the current error, shaped across joints if joint_ratio is set."""

    # the mapping moves slowly: recomputing the joints' effect every iteration would
    # cost ~12% more time for nothing
    SENSITIVITY_EVERY = 10  # iterations

    def __init__(self, option: StdSteering) -> None:
        self.option = option
        self.sens: torch.Tensor | None = None  # joint_sensitivity (m per normalised unit)

    def prepare(self, actor: Actor) -> None:
        actor.log_std.requires_grad_(False)

    def before_rollout(self, run: Run) -> None:
        if not run.history:
            return
        h, log_std = run.history[-1], run.actor.log_std
        ratio = self.option.feedback * h["median_distance"]
        step = 0.5 * math.log(ratio / max(h["rollout_median_distance"], 1e-9))
        if not self.option.joint_ratio:
            with torch.no_grad():
                log_std.add_(max(-0.1, min(0.1, step)))
            return
        if self.sens is None or run.it % self.SENSITIVITY_EVERY == 0:
            self.sens = joint_sensitivity(run.actor, run.env, run.ev_start, run.ev_tar)
        sens = self.sens
        want = (sens.max() / sens.clamp_min(1e-12)).clamp(1.0, self.option.joint_ratio).log()
        with torch.no_grad():
            cur = log_std - log_std.min()
            log_std.add_((step + want - cur).clamp(-0.1, 0.1))

    def save(self) -> dict[str, Any]:
        return {"sensitivity": self.sens}

    def load(self, run: Run, ck: dict[str, Any]) -> None:
        self.sens = ck.get("sensitivity")


class DrawHardTasks(Strategy):
    """HardTasks: every 25 iterations the bank's draw weights become the policy mean's
    errors there to the power `power` (the bank's priority is saved with the env)."""

    EVERY = 25  # iterations: a pass over the whole bank costs about one iteration

    def __init__(self, option: HardTasks) -> None:
        self.option = option
        # the bank's distances when a batch of runs computed them for this one
        # (star.learning.ppo.batched), used at the next due draw instead of its own pass
        self.pending: torch.Tensor | None = None

    def due(self, run: Run) -> bool:
        return run.it % self.EVERY == 0

    def before_rollout(self, run: Run) -> None:
        if self.due(run):
            d = self.pending if self.pending is not None else bank_distances(run.actor, run.env)
            self.pending = None
            weight = d.double().numpy() ** self.option.power
            run.env.bank.set_priority(weight, self.option.share)


class PenaliseBounds(Strategy):
    """BoundPenalty: coef * mean over the minibatch of sum_j max(|u_j| - 1, 0)^2."""

    def __init__(self, option: BoundPenalty) -> None:
        self.option = option

    def loss(self, run: Run, mean_u: torch.Tensor) -> torch.Tensor:
        outside = (mean_u.abs() - 1.0).clamp_min(0.0)
        return self.option.coef * outside.pow(2).sum(-1).mean()


class AverageWeights(Strategy):
    """WeightAverage: the average is updated after each update, checked beside the
    iterate, and is the actor the run returns (unless KeepBest picks an earlier one)."""

    def __init__(self, option: WeightAverage) -> None:
        self.option = option
        self.ema: Actor | None = None

    def prepare(self, actor: Actor) -> None:
        self.ema = copy.deepcopy(actor).requires_grad_(False)

    def _average(self) -> Actor:
        assert self.ema is not None, "prepare() builds the average"
        return self.ema

    def after_update(self, run: Run) -> None:
        # a shorter memory early on, so the average does not drag the initial weights
        decay = min(self.option.decay, run.it / (run.it + 9.0))
        with torch.no_grad():
            for pe, p in zip(self._average().parameters(), run.actor.parameters(), strict=True):
                pe.mul_(decay).add_(p, alpha=1.0 - decay)

    def checked_actor(self) -> Actor:
        return self._average()

    def after_check(
        self, run: Run, row: dict[str, float], d: torch.Tensor | None, current: Candidate
    ) -> Candidate:
        assert d is not None, "the core checks checked_actor()"
        row["ema_success"] = float((d <= run.env.cfg.tau).float().mean())
        row["ema_median_distance"] = float(d.median())
        return self.returned(run, row, current)

    def returned(self, run: Run, row: dict[str, float], current: Candidate) -> Candidate:
        success = row.get("ema_success", math.nan)
        return Candidate(
            self._average(), success, row.get("ema_median_distance", math.nan), "weight average"
        )

    def save(self) -> dict[str, Any]:
        return {"ema": self._average().state_dict()}

    def load(self, run: Run, ck: dict[str, Any]) -> None:
        if ck.get("ema") is not None:
            self._average().load_state_dict(ck["ema"])


class KeepBest(Strategy):
    """keep_best: the best candidate of any check (a higher success, or as high and a
    smaller median distance) is kept and returned; a warm start competes too, so a
    fine-tune never returns a worse actor than it was given."""

    def __init__(self) -> None:
        self.best: dict[str, Any] = {"success": -1.0, "median": math.inf, "state": None}

    def begin(self, run: Run) -> None:
        if run.start_sha256:  # a warm start
            d0 = run.checks([run.actor])[0]
            success, median = float((d0 <= run.env.cfg.tau).float().mean()), float(d0.median())
            self._keep(Candidate(run.actor, success, median, "warm start"), 0)

    def after_check(
        self, run: Run, row: dict[str, float], d: torch.Tensor | None, current: Candidate
    ) -> Candidate:
        if (current.success, -current.median) > (self.best["success"], -self.best["median"]):
            self._keep(current, run.it)
        return current  # stopping reads the current candidate, not the best so far

    def _keep(self, cand: Candidate, iteration: int) -> None:
        state = copy.deepcopy(cand.actor.state_dict())
        self.best = {"success": cand.success, "median": cand.median, "iteration": iteration,
                     "state": state}  # fmt: skip

    def returned(self, run: Run, row: dict[str, float], current: Candidate) -> Candidate:
        if self.best["state"] is None:
            return current
        out = copy.deepcopy(run.actor)
        out.load_state_dict(self.best["state"])
        kind = "average" if current.label == "weight average" else "iterate"
        label = f"best {kind} (iteration {self.best['iteration']})"
        return Candidate(out, self.best["success"], self.best["median"], label)

    def save(self) -> dict[str, Any]:
        return {"best": self.best}

    def load(self, run: Run, ck: dict[str, Any]) -> None:
        self.best = ck.get("best", self.best)


def build_strategies(cfg: PPOConfig) -> list[Strategy]:
    """The strategies of cfg's options, in the order the loop calls them: the steering
    before a rollout as it always ran (alpha, std, targets), the average before KeepBest
    (which keeps the best average)."""
    parts: list[Strategy] = []
    if cfg.alpha is not None:
        parts.append(SteerAlpha(cfg.alpha))
    if cfg.std is not None:
        parts.append(SteerStd(cfg.std))
    if cfg.hard_tasks is not None:
        parts.append(DrawHardTasks(cfg.hard_tasks))
    if cfg.bound is not None:
        parts.append(PenaliseBounds(cfg.bound))
    if cfg.average is not None:
        parts.append(AverageWeights(cfg.average))
    if cfg.keep_best:
        parts.append(KeepBest())
    return parts


__all__ = [
    "AverageWeights",
    "DrawHardTasks",
    "KeepBest",
    "PenaliseBounds",
    "SteerAlpha",
    "SteerStd",
    "build_strategies",
]
