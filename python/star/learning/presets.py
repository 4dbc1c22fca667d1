"""`star train --preset`: named ways to train a pool, the source of `star train`'s
defaults. A preset gives the reach task, the PPO config and whether sectors are trained
by transfer and in arm families; `--set ppo.KEY=VALUE` / `reach.KEY=VALUE` change one
value of it (docs/training.md).

- "star" (the default): what docs/training.md measured best (v5): one-shot tasks, task
  groups of 8 and no critic, batch 3,840, target KL 0.1, a steered std shaped across
  joints, alpha from the current error, a target-only actor, hard-task draws, a penalty
  on a mean outside the limits, the best moving average of the weights; transfer
  between sectors and arm families.
- "paper": Algorithm 1 + 2 as the paper gives them: PPOConfig() (Table I), Eq. 4's
  reward on tasks of up to 15 inferences, a critic, every partition trained from
  scratch (no transfer, no arm families).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from star.learning.envs import ReachConfig
from star.learning.ppo.config import (
    AlphaAdapt,
    BoundPenalty,
    HardTasks,
    PPOConfig,
    StdSteering,
    TaskGroups,
    WeightAverage,
)


@dataclass(frozen=True)
class Preset:
    """A named way to train: its reach task (given tau, m), its PPO config, whether
    sectors are trained by transfer and in arm families, and the seeds' trainer where
    the pool's is PPO (None: PPO too)."""

    name: str
    summary: str
    reach: Callable[[float], ReachConfig]
    ppo: Callable[[], PPOConfig]
    transfer: bool
    arm_families: bool
    seed_trainer: str | None = None


def default_reach_config(tau: float = 0.005) -> ReachConfig:
    """The "star" preset's reach task: one-shot tasks (one inference each), Eq. 4's reward
    with c = 1 and alpha = 10 1/m; tau in metres."""
    return ReachConfig(tau=tau, c=1.0, alpha=10.0, episode_steps=1)


def default_ppo_config() -> PPOConfig:
    """The "star" preset's PPO: Table I except where docs/training.md measured better.

    Changed from Table I: each one-shot task tried by 8 actions whose advantages are
    taken within their group, so no critic is trained; batch 3,840 (256 environments x
    15 steps) instead of 30,720, because progress is limited by the number of updates,
    not samples; the KL-adaptive learning rate aims at 0.1; the exploration std starts
    at e^-2 and is steered to twice the current error, shaped across joints by their
    effect on the end effector (widest at most 10x the narrowest); the reward's alpha is
    3 / (current mean one-shot distance); the actor reads p_tar only; half of the
    training targets are drawn in proportion to the actor's current error on them; a
    policy mean outside the joint limits is penalised (1000); the returned actor is the
    best, on the held-out check, of a moving average of the weights (decay 0.99).
    """
    return PPOConfig(
        batch_size=3840,
        desired_kl=0.1,
        init_log_std=-2.0,
        actor_inputs="target",
        alpha=AlphaAdapt(3.0, stat="mean"),
        std=StdSteering(2.0, joint_ratio=10.0),
        groups=TaskGroups(8),
        hard_tasks=HardTasks(0.5),
        average=WeightAverage(0.99),
        keep_best=True,
        bound=BoundPenalty(1000.0),
    )


PRESETS: dict[str, Preset] = {
    "star": Preset(
        "star",
        "STAR's tuned training (docs/training.md, v5): task groups, steered std, "
        "hard-task draws, best weight average; transfer between sectors",
        default_reach_config,
        default_ppo_config,
        transfer=True,
        arm_families=True,
        # FK first, then PPO: the same success as PPO alone in about 0.6 of the time
        # (DRV90L seed 0 of 512: 0.990 in 511 s against 0.988 in 600 s; docs/training.md)
        seed_trainer="fk+ppo",
    ),
    "paper": Preset(
        "paper",
        "the paper's Algorithm 1 + 2: Table I PPO with a critic, tasks of up to 15 "
        "inferences, every partition from scratch",
        lambda tau: ReachConfig(tau=tau),
        PPOConfig,
        transfer=False,
        arm_families=False,
    ),
}

DEFAULT_PRESET = "star"

__all__ = ["DEFAULT_PRESET", "PRESETS", "Preset", "default_ppo_config", "default_reach_config"]
