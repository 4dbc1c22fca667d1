"""PPOConfig: the paper's PPO (Table I and our fixed choices), the research options as
small optional configs, the one place all of it is checked, and the flat record a
pool and a checkpoint store.

PPOConfig() is Algorithm 2 with Table I: every option is off. An option is switched on
by giving its config (`PPOConfig(std=StdSteering(2.0))`); what it does in the loop is
in star.learning.ppo.strategies, and `star train --preset` picks a whole set
(star.learning.presets).

The record (`to_dict` / `from_dict`) is flat and keeps the 40 keys pools have always
stored under train_config.ppo (an option that is off records its switch at its "off"
value, 0 or 1, and its other values at their defaults), so old pool.json files and
checkpoints read back, and `star train --set ppo.KEY=VALUE` names the same keys.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any, ClassVar

if TYPE_CHECKING:
    from star.learning.envs import TorchReachEnv


@dataclass(frozen=True)
class Option:
    """A research option's config. RECORD maps its fields to the record's keys, the switch
    first; the switch at OFF in a record means the option is off (None in PPOConfig)."""

    RECORD: ClassVar[dict[str, str]] = {}
    OFF: ClassVar[Any] = 0.0
    # fields that only mean something with the option on, and the refusal ({} the value)
    # of a record that sets one away from its default while the option is off
    NEEDS_ON: ClassVar[dict[str, str]] = {}

    def check(self) -> None:
        """ValueError naming the record key (and former flag) of a value that cannot work."""


@dataclass(frozen=True)
class AlphaAdapt(Option):
    """The reward's alpha set before each rollout to scale / (the last held-out check's
    `stat` one-shot distance, m), within [lowest, highest] 1/m: exp(-alpha d) keeps its
    slope at the current error scale. scale is dimensionless (alpha x distance)."""

    scale: float
    stat: str = "median"  # "median" or "mean" one-shot distance
    lowest: float = 5.0  # 1/m
    highest: float = 2000.0  # 1/m
    RECORD = {"scale": "alpha_adapt", "stat": "alpha_stat", "lowest": "alpha_min",
              "highest": "alpha_max"}  # fmt: skip

    def check(self) -> None:
        if not self.scale > 0:
            raise ValueError(f"alpha_adapt (--alpha-adapt) {self.scale}: must be > 0 (0 = off)")
        if self.stat not in ("median", "mean"):
            raise ValueError(f"alpha_stat (--alpha-stat) {self.stat!r}: 'median' or 'mean'")
        if not 0 < self.lowest <= self.highest:
            raise ValueError(
                f"alpha_min {self.lowest}, alpha_max {self.highest} (1/m): need "
                "0 < alpha_min <= alpha_max"
            )


_JOINT_RATIO = (
    "std_joint_ratio (--std-joint-ratio) {}: must be 0 (the same std for every joint) or "
    ">= 1 (widest joint std / narrowest), and needs the steered std (std_feedback > 0)"
)


@dataclass(frozen=True)
class StdSteering(Option):
    """The exploration std not learned but steered: after each iteration every joint's
    log-std moves by 0.5 log(feedback x median held-out distance of the policy mean /
    median distance of the rollout's sampled actions), at most +-0.1, so the noise stays
    at `feedback` times the current error and the update's whole KL budget goes to the
    mean. joint_ratio >= 1 also shapes it across joints: each joint's std inversely to
    how far a unit of it moves the end effector, the widest at most joint_ratio times
    the narrowest (0 = the same std for every joint)."""

    feedback: float
    joint_ratio: float = 0.0
    RECORD = {"feedback": "std_feedback", "joint_ratio": "std_joint_ratio"}
    NEEDS_ON = {"joint_ratio": _JOINT_RATIO}

    def check(self) -> None:
        if not self.feedback > 0:
            raise ValueError(f"std_feedback {self.feedback}: must be > 0 (0 = a learned std)")
        if self.joint_ratio and not self.joint_ratio >= 1:
            raise ValueError(_JOINT_RATIO.format(self.joint_ratio))


_ANTITHETIC = "antithetic exploration needs an even group_size (tasks in pairs)"


@dataclass(frozen=True)
class TaskGroups(Option):
    """Each one-shot task tried by `size` actions per rollout step; an action's advantage
    is its reward against its own group's, (r - mean) / std, in place of r - V(s): every
    task pulls as hard whatever its reward scale, and no critic is used or trained.
    antithetic: the second half of the batch repeats the first half's tasks with the
    opposite noise (mean - std eps), so a pair's rewards differ by the action alone."""

    size: int
    antithetic: bool = False
    RECORD = {"size": "group_size", "antithetic": "antithetic"}
    OFF = 1
    NEEDS_ON = {"antithetic": _ANTITHETIC}

    def check(self) -> None:
        if not (isinstance(self.size, int) and self.size >= 2):
            raise ValueError(
                f"group_size (--group-size) {self.size}: must be an integer >= 2 (1 = critic)"
            )
        if self.antithetic and self.size % 2:
            raise ValueError(_ANTITHETIC)


@dataclass(frozen=True)
class HardTasks(Option):
    """This share of the training targets drawn with probability proportional to (the
    policy mean's one-shot distance on them, m) ** power, recomputed over the whole
    target bank every 25 iterations, the rest uniformly: more practice where the actor
    still misses (power above 1: on the few tasks still failed). Needs a target-only
    actor, so that a target's error does not depend on the start."""

    share: float
    power: float = 1.0
    RECORD = {"share": "hard_task_share", "power": "hard_task_power"}

    def check(self) -> None:
        if not 0 < self.share <= 1:
            raise ValueError(f"hard_task_share (--hard-task-share) {self.share}: must be in [0, 1]")
        if not self.power > 0:
            raise ValueError(f"hard_task_power (--hard-task-power) {self.power}: must be > 0")


@dataclass(frozen=True)
class WeightAverage(Option):
    """An exponential moving average of the actor's weights, checked on the held-out
    targets too and returned instead of the last iterate (which jitters at a constant KL
    per update). decay per iteration, shorter early on: min(decay, t / (t + 9))."""

    decay: float
    RECORD = {"decay": "ema_decay"}

    def check(self) -> None:
        if not 0 < self.decay < 1:
            raise ValueError(f"ema_decay (--ema-decay) {self.decay}: must be in (0, 1)")


@dataclass(frozen=True)
class BoundPenalty(Option):
    """A loss term coef * mean(sum_j max(|u_j| - 1, 0)^2) on the policy mean u outside the
    joint limits (normalised units): beyond a limit every sample is clipped to the same
    action and earns the same reward, so the policy gradient cannot pull the mean back."""

    coef: float
    RECORD = {"coef": "bound_coef"}

    def check(self) -> None:
        if not self.coef > 0:
            raise ValueError(f"bound_coef (--bound-coef) {self.coef}: must be >= 0")


@dataclass
class PPOConfig:
    """Algorithm 2's settings; Table I gives the first nine. Units: seconds, iterations,
    transitions; log-std in normalised action units (fraction of the half range)."""

    learning_rate: float = 3e-4  # Adam's (the start, where it adapts)
    batch_size: int = 30_720  # transitions per iteration = num_envs * num_steps
    num_steps: int = 15  # rollout steps per environment per iteration
    gamma: float = 0.8
    gae_lambda: float = 0.9
    clip_coef: float = 0.1
    vf_coef: float = 0.5
    ent_coef: float = 0.0
    max_grad_norm: float = 0.5
    # the update, not given by the paper
    update_epochs: int = 5
    num_minibatches: int = 4
    norm_adv: bool = True  # batch-normalised advantages (with a critic)
    lr_schedule: str = "adaptive"  # "constant" | "adaptive" (KL-driven, as rsl_rl)
    desired_kl: float = 0.01  # the KL the adaptive learning rate aims at
    lr_min: float = 1e-6
    lr_max: float = 1e-2
    # the networks
    init_log_std: float = -1.0
    critic_width: int = 64
    # "target": the actor's first-layer weights on q_cur, p_cur and d held at zero, so it
    # maps p_tar alone to the joint targets (the deployed layer keeps its shape)
    actor_inputs: str = "all"
    # both networks start blind to q_cur, p_cur and d (the absolute mapping needs p_tar
    # only); still trained
    zero_init_nuisance: bool = True
    # Adam moves a parameter by about lr per step whatever its gradient, so the log-std
    # gets this multiple of the learning rate or it could barely shrink
    log_std_lr_scale: float = 10.0
    # a warm-started actor meets a fresh critic: the first this many iterations train the
    # critic only (the actor and the adaptive learning rate stay)
    critic_warmup: int = 0
    # stopping (whichever first) and the per-iteration held-out check
    max_iterations: int = 2000
    max_seconds: float = math.inf
    stop_success: float = math.inf  # stop once the returned actor's check reaches this
    eval_targets: int = 2048  # held-out targets of the per-iteration check
    checkpoint_every: int = 25  # iterations
    # research options, off (None / False) in PPOConfig()
    alpha: AlphaAdapt | None = None
    std: StdSteering | None = None
    groups: TaskGroups | None = None
    hard_tasks: HardTasks | None = None
    average: WeightAverage | None = None
    # return (and stop on) the actor with the best held-out check (the average's, with
    # one) rather than the last: early stopping on a validation set
    keep_best: bool = False
    bound: BoundPenalty | None = None

    @property
    def num_envs(self) -> int:
        """Parallel environments: batch_size / num_steps."""
        if self.num_steps < 1 or self.batch_size % self.num_steps:
            raise ValueError(
                f"batch_size {self.batch_size} must be a multiple of num_steps {self.num_steps}"
            )
        return self.batch_size // self.num_steps

    @property
    def group_size(self) -> int:
        """Actions tried per task (1 without task groups): the env's `group`."""
        return 1 if self.groups is None else self.groups.size

    def options(self) -> list[Option]:
        """The options switched on, in the record's order."""
        return [o for o in (getattr(self, n) for n in _OPTIONS) if o is not None]

    def check(self, env: TorchReachEnv | None = None, episode_steps: int | None = None) -> None:
        """The one place a config is checked: ValueError naming the value (its record key,
        and the former `star train` flag) that cannot work. With env (or the task's
        episode_steps, before an env exists), also what the config needs of the env."""
        _check_core(self)
        for option in self.options():
            option.check()
        _check_combinations(self)
        if env is not None:
            episode_steps = env.cfg.episode_steps
            _check_env(self, env)
        if self.groups is not None and episode_steps not in (None, 1):
            raise ValueError(
                f"group_size (--group-size) {self.groups.size} needs one-shot tasks "
                "(episode_steps 1, --episode-steps 1); group_size 1 for multi-step tasks"
            )

    def to_dict(self) -> dict[str, Any]:
        """The flat record (RECORD_KEYS, in that order); math.inf as None (JSON)."""
        d = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in _OPTIONS}
        for name, cls in _OPTIONS.items():
            d.update(_option_record(cls, getattr(self, name)))
        d["max_seconds"] = None if math.isinf(self.max_seconds) else self.max_seconds
        d["stop_success"] = None if math.isinf(self.stop_success) else self.stop_success
        return {k: d[k] for k in RECORD_KEYS}

    @classmethod
    def from_dict(cls, record: dict[str, Any]) -> PPOConfig:
        """The config of a record (to_dict's, or pool.json's train_config.ppo); a missing
        key keeps PPOConfig()'s value. Not checked: call check()."""
        unknown = sorted(set(record) - set(RECORD_KEYS))
        if unknown:
            raise ValueError(f"not PPOConfig record keys: {unknown}")
        full = {**PPOConfig().to_dict(), **record}
        core = {f.name: full[f.name] for f in fields(cls) if f.name not in _OPTIONS}
        for k in ("max_seconds", "stop_success"):
            core[k] = math.inf if core[k] is None else core[k]
        opts: dict[str, Any] = {n: _option_from_record(o, full) for n, o in _OPTIONS.items()}
        return cls(**core, **opts)

    def updated(self, changes: dict[str, Any]) -> PPOConfig:
        """A copy with these record keys changed (a switch to its off value turns the
        option off)."""
        return PPOConfig.from_dict({**self.to_dict(), **changes})


# PPOConfig's option fields and their configs, in the record's order of switches
_OPTIONS: dict[str, type[Option]] = {
    "alpha": AlphaAdapt,
    "std": StdSteering,
    "groups": TaskGroups,
    "hard_tasks": HardTasks,
    "average": WeightAverage,
    "bound": BoundPenalty,
}

#: the record's keys, in the order pools have always stored them
RECORD_KEYS: tuple[str, ...] = (
    "learning_rate", "batch_size", "num_steps", "gamma", "gae_lambda", "clip_coef",
    "vf_coef", "ent_coef", "max_grad_norm", "update_epochs", "num_minibatches", "norm_adv",
    "lr_schedule", "desired_kl", "lr_min", "lr_max", "init_log_std", "critic_width",
    "alpha_adapt", "alpha_stat", "alpha_min", "std_feedback", "std_joint_ratio",
    "bound_coef", "hard_task_share", "hard_task_power", "group_size", "antithetic",
    "actor_inputs", "zero_init_nuisance", "log_std_lr_scale", "alpha_max", "ema_decay",
    "keep_best", "critic_warmup", "max_iterations", "max_seconds", "stop_success",
    "eval_targets", "checkpoint_every",
)  # fmt: skip


def record_types() -> dict[str, type]:
    """Each record key's value type (bool, int, float or str), for command-line values."""
    names = {"bool": bool, "int": int, "float": float, "str": str}
    out = {f.name: names[str(f.type)] for f in fields(PPOConfig) if str(f.type) in names}
    for ocls in _OPTIONS.values():
        for f in fields(ocls):
            out[ocls.RECORD[f.name]] = names[str(f.type)]
    return {k: out[k] for k in RECORD_KEYS}


def _option_record(cls: type[Option], option: Option | None) -> dict[str, Any]:
    """An option's record entries: its values, or its switch off and the defaults."""
    if option is not None:
        return {key: getattr(option, name) for name, key in cls.RECORD.items()}
    switch = next(iter(cls.RECORD))
    return {cls.RECORD[f.name]: cls.OFF if f.name == switch else f.default for f in fields(cls)}


def _option_from_record(cls: type[Option], record: dict[str, Any]) -> Option | None:
    """The option a record describes, None where its switch is off."""
    values = {name: record[key] for name, key in cls.RECORD.items()}
    switch = next(iter(cls.RECORD))
    if values[switch] == cls.OFF:
        defaults = {f.name: f.default for f in fields(cls)}
        for name, refusal in cls.NEEDS_ON.items():
            if values[name] != defaults[name]:
                raise ValueError(refusal.format(values[name]))
        return None
    return cls(**values)


def _check_core(cfg: PPOConfig) -> None:
    for name in ("batch_size", "num_steps", "update_epochs", "num_minibatches",
                 "critic_width", "eval_targets", "checkpoint_every"):  # fmt: skip
        if not getattr(cfg, name) >= 1:
            raise ValueError(f"{name} {getattr(cfg, name)}: must be >= 1")
    cfg.num_envs  # noqa: B018 - raises where batch_size is no multiple of num_steps
    # the float settings (a --set value is finite, so these bounds are all they need)
    for name, ok, must in (
        ("learning_rate", cfg.learning_rate > 0, "> 0"),
        ("gamma", 0 <= cfg.gamma <= 1, "in [0, 1]"),
        ("gae_lambda", 0 <= cfg.gae_lambda <= 1, "in [0, 1]"),
        ("clip_coef", cfg.clip_coef > 0, "> 0"),
        ("vf_coef", cfg.vf_coef >= 0, ">= 0"),
        ("ent_coef", cfg.ent_coef >= 0, ">= 0"),
        ("max_grad_norm", cfg.max_grad_norm > 0, "> 0"),
        ("desired_kl", cfg.desired_kl > 0, "> 0"),
        ("log_std_lr_scale", cfg.log_std_lr_scale > 0, "> 0"),
    ):
        if not ok:
            raise ValueError(f"{name} {getattr(cfg, name)}: must be {must}")
    if cfg.num_minibatches > cfg.batch_size:
        raise ValueError(
            f"num_minibatches {cfg.num_minibatches}: at most batch_size {cfg.batch_size} "
            "(a minibatch holds one transition at least)"
        )
    if not 0 < cfg.lr_min <= cfg.lr_max:
        raise ValueError(f"lr_min {cfg.lr_min}, lr_max {cfg.lr_max}: need 0 < lr_min <= lr_max")
    if cfg.critic_warmup < 0:
        raise ValueError(f"critic_warmup must be >= 0, got {cfg.critic_warmup}")
    if cfg.actor_inputs not in ("all", "target"):
        raise ValueError(
            f"actor_inputs (--actor-inputs) must be 'all' or 'target', got {cfg.actor_inputs!r}"
        )
    if cfg.lr_schedule not in ("constant", "adaptive"):
        raise ValueError(f"lr_schedule {cfg.lr_schedule!r}: 'constant' or 'adaptive'")


def _check_combinations(cfg: PPOConfig) -> None:
    if cfg.hard_tasks is not None and cfg.actor_inputs != "target":
        raise ValueError(
            "hard_task_share (--hard-task-share) needs actor_inputs 'target' "
            "(--actor-inputs target), so that a target's error does not depend on the start"
        )
    if cfg.groups is not None and cfg.num_envs % cfg.groups.size:
        raise ValueError(
            f"group_size (--group-size) {cfg.groups.size} must divide the {cfg.num_envs} "
            f"environments (batch_size {cfg.batch_size} / num_steps {cfg.num_steps})"
        )


def _check_env(cfg: PPOConfig, env: TorchReachEnv) -> None:
    if env.num_envs != cfg.num_envs:
        raise ValueError(f"env has {env.num_envs} environments, config needs {cfg.num_envs}")
    if cfg.group_size != env.group:
        raise ValueError(
            f"group_size {cfg.group_size} needs an env built with group={cfg.group_size}"
        )
    if env.mapping == "relative" and (
        cfg.actor_inputs != "all" or cfg.hard_tasks or cfg.std or cfg.groups
    ):
        raise ValueError(
            "a relative mapping reads the current joints and takes many steps per task: it "
            "needs actor_inputs 'all', no hard_task_share, no std_feedback and group_size 1"
        )


__all__ = [
    "RECORD_KEYS",
    "AlphaAdapt",
    "BoundPenalty",
    "HardTasks",
    "Option",
    "PPOConfig",
    "StdSteering",
    "TaskGroups",
    "WeightAverage",
    "record_types",
]
