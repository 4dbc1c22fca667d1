"""What a training run is asked for: TrainSpec (one partition's actor, seed included),
TransferSpec (a pool trained by transfer between sectors) and the defaults of `star train`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from star.learning.envs import ReachConfig
from star.learning.fk_trainer import FKConfig
from star.learning.ppo import PPOConfig

# the defaults of `star train` are its "star" preset's (re-exported here)
from star.learning.presets import default_ppo_config, default_reach_config

TRAINERS = ("ppo", "fk", "fk+ppo")


@dataclass
class TrainSpec:
    """Everything that determines one partition's actor (seed included)."""

    robot: str  # the robot's ref (star.kinematics.robots.Robot.ref): name or file, options
    K: int  # hidden units per layer
    trainer: str = "ppo"
    seed: int = 0
    reach: ReachConfig = field(default_factory=ReachConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    fk: FKConfig = field(default_factory=FKConfig)
    eval_targets: int = 1000  # MuJoCo-physics held-out tasks per partition
    max_inferences: int = 15
    threads: int = 1  # torch threads of the process that trains it
    bank_size: int = 200_000  # training targets per partition
    # hold joint 1 to one arm family in sectors it cannot point at (star.learning.arm_family)
    arm_families: bool = True
    # a split sector's own actor (m): trained and measured on its targets at least this far
    # from the z axis, the rest being its inner actor's (star.learning.plan; None: all)
    r_xy_min: float | None = None

    def to_dict(self) -> dict[str, Any]:
        band = {} if self.r_xy_min is None else {"r_xy_min": self.r_xy_min}
        return {
            "robot": self.robot,
            "K": self.K,
            "trainer": self.trainer,
            "seed": self.seed,
            "reach": self.reach.to_dict(),
            "ppo": self.ppo.to_dict(),
            "fk": self.fk.to_dict(),
            "eval_targets": self.eval_targets,
            "max_inferences": self.max_inferences,
            "bank_size": self.bank_size,
            "arm_families": self.arm_families,
            **band,
        }


@dataclass
class TransferSpec:
    """Pool training by transfer: seed partitions trained in full, every other one started
    from its neighbours' turned actors (star.learning.transfer) and fine-tuned only below rho."""

    seeds: list[int] | None = None  # None: partition 0, plus the sector it serves worst
    fine_tune_seconds: float = 30.0
    # trainer of the seeds not yet trained (None: the pool's); recorded per partition
    seed_trainer: str | None = None
    # a sector joint 1 cannot point at (star.learning.arm_family) trains from scratch in its
    # family's window: this many FK steps (a step count, not seconds, so that the
    # learning rate anneals fully and a rerun is the same), then PPO for at most
    # fine_tune_seconds. 8,000 steps and 60 s: 0.982 and 0.989 in physics for DRV90L
    # sector 373 of 512 and 384's inner actor, 108 s each, against 0.984-0.995 in 189 s
    # for 12,000 and 120 s; most of PPO's gain comes in its first 10-20 s
    # (docs/training.md, "One command from nothing")
    family_fk_steps: int = 8_000

    def to_dict(self) -> dict[str, Any]:
        seeds = "auto" if self.seeds is None else sorted(set(self.seeds))
        return {
            "seeds": seeds,
            "fine_tune_seconds": self.fine_tune_seconds,
            "family_fk_steps": self.family_fk_steps,
        }


__all__ = ["TRAINERS", "TrainSpec", "TransferSpec", "default_ppo_config", "default_reach_config"]
