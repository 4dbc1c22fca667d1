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
(x ent_coef), one Adam optimiser (star.learning.flat_adam), gradients clipped to
max_grad_norm.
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
import hashlib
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

from star.learning.actor import (
    Actor,
    Critic,
    Normaliser,
    bank_distances,
    held_out_tasks,
    joint_sensitivity,
    measure_normaliser,
    one_shot_checks,
    rollout_checks,
)
from star.learning.config_flags import cli
from star.learning.envs import TorchReachEnv
from star.learning.flat_adam import FlatAdam
from star.progress import ProgressBar


@dataclass
class PPOConfig:
    """PPO hyper-parameters. Table I of the paper gives the first nine."""

    learning_rate: float = field(
        default=3e-4, metadata=cli("Adam learning rate (the start, where it adapts)", "--lr")
    )
    batch_size: int = field(  # transitions per iteration = num_envs * num_steps
        default=30_720, metadata=cli("transitions per PPO iteration")
    )
    num_steps: int = field(  # rollout length per environment per iteration
        default=15, metadata=cli("rollout steps per environment per iteration")
    )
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
    desired_kl: float = field(
        default=0.01, metadata=cli("KL the adaptive lr aims at", "--target-kl")
    )
    lr_min: float = 1e-6
    lr_max: float = 1e-2
    init_log_std: float = field(  # in normalised action units (fraction of half range)
        default=-1.0, metadata=cli("initial log-std of the exploration, normalised units")
    )
    critic_width: int = 64
    # If > 0, before each rollout set the reward's alpha (1/m) to
    # alpha_adapt / (median one-shot distance of the last held-out check), within
    # [alpha_min, alpha_max], so exp(-alpha d) keeps its slope at the current error scale.
    alpha_adapt: float = field(
        default=0.0, metadata=cli("alpha = this / current median distance (0 = fixed alpha)")
    )
    alpha_stat: str = field(  # "median" or "mean" one-shot distance sets the adaptive alpha
        default="median",
        metadata=cli(
            "which one-shot distance statistic --alpha-adapt divides by",
            choices=("median", "mean"),
        ),
    )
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
    std_joint_ratio: float = field(
        default=0.0,
        metadata=cli(
            "widest joint std / narrowest, set by each joint's effect on the end effector "
            "(0 = the same std for every joint)"
        ),
    )
    # Weight of a penalty on the policy mean outside the joint limits, in normalised
    # units: bound_coef * mean(sum_j max(|u_j| - 1, 0)^2). A mean beyond a limit is
    # clipped, and so are nearly all of its samples: they earn the same reward, so the
    # policy gradient has nothing to pull it back with.
    bound_coef: float = field(
        default=0.0,
        metadata=cli("weight of the penalty on a policy mean outside the joint limits (0 = none)"),
    )
    # If > 0 (actor_inputs "target" only), this share of the training targets is drawn
    # with probability proportional to the policy mean's one-shot distance on them
    # (recomputed over the whole target bank every 25 iterations), the rest uniformly:
    # more practice where the actor still misses. Held-out checks stay uniform.
    hard_task_share: float = field(
        default=0.0,
        metadata=cli(
            "share of training targets drawn in proportion to the actor's current error "
            "on them (0 = all uniform; needs --actor-inputs target)"
        ),
    )
    # Those draws weight a target by (its one-shot distance) ** hard_task_power: above 1
    # the practice shifts from the many near-misses to the few tasks still failed.
    hard_task_power: float = field(
        default=1.0,
        metadata=cli("those draws weight a target by its error to this power (1 = in proportion)"),
    )
    # Task groups (one-shot tasks only; the env must be built with group=group_size): each
    # task is tried with group_size independent actions per rollout step, and an action's
    # advantage is its reward relative to its own group, (r - group mean) / group std, in
    # place of r - V(s) and the batch-wide normalisation (the critic is then neither
    # used nor trained; explained_variance logs NaN). Every task then pulls with the
    # same strength whatever its reward scale: a target still missed by centimetres
    # (exp(-alpha d) ~ 0 for all its actions) is not drowned by the near-misses.
    group_size: int = field(
        default=1,
        metadata=cli(
            "actions tried per one-shot task, advantages relative to the group (1 = critic)"
        ),
    )
    # Antithetic exploration (needs an even group_size): the second half of the batch
    # repeats the first half's tasks with the opposite noise (mean - std * eps), so
    # the two rewards of a pair differ by the action alone (no baseline error).
    antithetic: bool = False
    # "all": the actor reads the whole Eq. (2) state. "target": its first-layer weights on
    # q_cur, p_cur and d are held at zero, so by construction it maps p_tar alone to the
    # absolute joint target (the deployed layer 0 keeps its (K, n + 7) shape, with zeros).
    actor_inputs: str = field(
        default="all",
        metadata=cli(
            "'target': the actor's weights on q_cur, p_cur, d are held at zero",
            choices=("all", "target"),
        ),
    )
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
    ema_decay: float = field(
        default=0.0,
        metadata=cli("per-iteration decay of the actor's weight average (0 = no average)"),
    )
    # Return (and stop on) the actor with the best held-out success seen at any iteration
    # (the averaged one when ema_decay > 0) rather than the last one: early stopping on
    # a validation set; the pool's success rates are measured afterwards on other targets.
    keep_best: bool = field(
        default=False,
        metadata=cli("return the actor with the best held-out check, not the last one"),
    )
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


@dataclass
class _Run:
    """One training run's state: what a checkpoint holds, and what every step reads."""

    env: TorchReachEnv
    cfg: PPOConfig
    K: int
    seed: int
    actor: Actor
    critic: Critic
    ema: Actor | None  # the moving average of the actor's weights, if kept
    opt: FlatAdam
    params: list[nn.Parameter]  # what the optimiser trains (gradients clipped together)
    uses_critic: bool  # task groups need no value estimate
    relative: bool  # the baselines' joint-change mapping
    ev_start: torch.Tensor  # held-out check pairs
    ev_tar: torch.Tensor
    best: dict[str, Any]  # the best actor on the held-out check so far
    it: int = 0
    seconds_before: float = 0.0  # training time of earlier, resumed segments
    history: list[dict[str, float]] = field(default_factory=list)
    sens: torch.Tensor | None = None  # joint_sensitivity, for std_joint_ratio
    # the warm start it was given (sha256 of its state; "" without one): a checkpoint
    # continues this run only if it started from the same actor
    start_sha256: str = ""
    buffers: dict[str, torch.Tensor] = field(default_factory=dict)  # rollout storage

    def checks(self, actors: Sequence[nn.Module]) -> list[torch.Tensor]:
        """Held-out final distances (m) of each actor's policy mean."""
        check = rollout_checks if self.relative else one_shot_checks
        return check(actors, self.env, self.ev_start, self.ev_tar)


def _check_setup(env: TorchReachEnv, cfg: PPOConfig) -> None:
    if env.num_envs != cfg.num_envs:
        raise ValueError(f"env has {env.num_envs} environments, config needs {cfg.num_envs}")
    if cfg.group_size != env.group:
        raise ValueError(
            f"group_size {cfg.group_size} needs an env built with group={cfg.group_size}"
        )
    cfg.check()
    if env.mapping == "relative" and (
        cfg.actor_inputs != "all" or cfg.hard_task_share or cfg.std_feedback or cfg.group_size > 1
    ):
        raise ValueError(
            "a relative mapping reads the current joints and takes many steps per task: it "
            "needs actor_inputs 'all', no hard_task_share, no std_feedback and group_size 1"
        )


def _new_run(
    env: TorchReachEnv,
    K: int,
    cfg: PPOConfig,
    seed: int,
    init_actor: Callable[[Actor], None] | None,
) -> _Run:
    """Seeded networks, optimiser and held-out pairs (the order of draws fixes the run)."""
    torch.manual_seed(seed)
    relative = env.mapping == "relative"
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
    # torch.optim.Adam's numbers, bit for bit, in a few operations per step
    opt = FlatAdam(groups, eps=1e-5)
    ev_start, ev_tar = held_out_tasks(env, cfg.eval_targets, seed)
    best: dict[str, Any] = {"success": -1.0, "median": math.inf, "state": None}
    start = hashlib.sha256(b"".join(t.numpy().tobytes() for t in actor.state_dict().values()))
    run = _Run(
        env, cfg, K, seed, actor, critic, ema, opt, params, uses_critic, relative,
        ev_start, ev_tar, best,
    )  # fmt: skip
    run.start_sha256 = start.hexdigest() if init_actor is not None else ""
    if init_actor is not None and cfg.keep_best:
        # a warm start competes too, so fine-tuning never returns a worse actor than it got
        d0 = run.checks([actor])[0]
        run.best = {
            "success": float((d0 <= env.cfg.tau).float().mean()),
            "median": float(d0.median()),
            "iteration": 0,
            "state": copy.deepcopy(actor.state_dict()),
        }
    return run


def _start(run: _Run, ckpt_path: Path | None, log_path: Path | None) -> torch.Tensor:
    """Continue from the checkpoint if there is one, else reset the env; the first obs."""
    env = run.env
    if ckpt_path is None or not ckpt_path.is_file():
        if log_path is not None:
            with open(log_path, "w", newline="") as f:
                csv.writer(f).writerow(LOG_FIELDS)
        return env.reset()
    ck = load_checkpoint(ckpt_path)
    if not _continues(ck, run):
        _set_aside(ckpt_path, log_path)
        return _start(run, ckpt_path, log_path)
    try:
        run.actor.load_state_dict(ck["actor"])
        run.critic.load_state_dict(ck["critic"])
        run.opt.load_state_dict(ck["optimizer"])
    except (RuntimeError, ValueError) as exc:  # another robot, K or critic width
        raise ValueError(
            f"{ckpt_path} holds a run of another shape (K={ck.get('K')}, not {run.K}, or "
            f"another robot or critic width), so it cannot be continued; use an empty "
            f"run folder ({str(exc).splitlines()[0]})"
        ) from exc
    run.it, run.seconds_before, run.history = ck["iteration"], ck["seconds"], ck["history"]
    if run.ema is not None and ck.get("ema") is not None:
        run.ema.load_state_dict(ck["ema"])
    run.best = ck.get("best", run.best)
    run.sens = ck.get("sensitivity")
    if ck.get("bank_priority") is not None:
        env.bank.set_priority(ck["bank_priority"].numpy(), run.cfg.hard_task_share)
    torch.set_rng_state(ck["torch_rng"])
    env.rng.bit_generator.state = ck["env_rng"]
    env.q, env.p, env.tar, env.t = (ck["env_state"][k] for k in ("q", "p", "tar", "t"))
    if log_path is not None:  # rows logged after the checkpoint are redone: drop them
        with open(log_path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(LOG_FIELDS)
            w.writerows([row.get(k, "") for k in LOG_FIELDS] for row in run.history)
    return env.obs()


# PPOConfig fields a continued run may change: how long it runs and how often it saves.
_CONTINUE_MAY_CHANGE = ("max_iterations", "max_seconds", "stop_success", "checkpoint_every")


def _continues(ck: dict[str, Any], run: _Run) -> bool:
    """Whether checkpoint ck is this run's, stopped. A run given no warm start continues
    any checkpoint of its shape; a warm-started one only its own: the same starting actor
    (checkpoints from before that was recorded: the same config but for the run length)."""
    if not run.start_sha256:
        return True
    if "start_sha256" in ck:
        return ck["start_sha256"] == run.start_sha256
    mine, theirs = run.cfg.to_dict(), dict(ck.get("config") or {})
    for k in _CONTINUE_MAY_CHANGE:
        mine.pop(k, None)
        theirs.pop(k, None)
    return not theirs or theirs == mine


def _set_aside(ckpt_path: Path, log_path: Path | None) -> None:
    """Another run's checkpoint (say, a fine-tune the folder held before this partition
    was trained another way): renamed, not deleted, and this run starts afresh."""
    import sys

    for path in (ckpt_path, log_path):
        if path is not None and path.is_file():
            os.replace(path, path.with_name(path.stem + ".superseded" + path.suffix))
    print(
        f"star: {ckpt_path} is another run's (another start or settings): kept as "
        f"{ckpt_path.stem}.superseded{ckpt_path.suffix}, this run starts afresh",
        file=sys.stderr,
    )


def _save_checkpoint(run: _Run, ckpt_path: Path | None, seconds: float) -> None:
    if ckpt_path is None:
        return
    env = run.env
    tmp = ckpt_path.with_suffix(".tmp")
    torch.save(
        {
            "actor": run.actor.state_dict(),
            "critic": run.critic.state_dict(),
            "optimizer": run.opt.state_dict(),
            "iteration": run.it,
            "seconds": seconds,
            "history": run.history,
            "torch_rng": torch.get_rng_state(),
            "env_rng": env.rng.bit_generator.state,
            "env_state": {"q": env.q, "p": env.p, "tar": env.tar, "t": env.t},
            "ema": None if run.ema is None else run.ema.state_dict(),
            "best": run.best,
            "sensitivity": run.sens,
            "bank_priority": None
            if env.bank.priority is None
            else torch.from_numpy(env.bank.priority),
            "config": run.cfg.to_dict(),
            "K": run.K,
            "seed": run.seed,
            "start_sha256": run.start_sha256,
        },
        tmp,
    )
    os.replace(tmp, ckpt_path)


def _steer(run: _Run) -> None:
    """Before a rollout: the reward's alpha, the exploration std and the hard-task draws,
    each from the last iteration's held-out check (options off in PPOConfig())."""
    cfg, env, actor, history = run.cfg, run.env, run.actor, run.history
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
            if run.sens is None or run.it % 10 == 0:
                # the mapping moves slowly; every iteration would cost ~12% more
                run.sens = joint_sensitivity(actor, env, run.ev_start, run.ev_tar)
            sens = run.sens
            want = (sens.max() / sens.clamp_min(1e-12)).clamp(1.0, cfg.std_joint_ratio).log()
            with torch.no_grad():
                cur = actor.log_std - actor.log_std.min()
                actor.log_std.add_((step + want - cur).clamp(-0.1, 0.1))
        else:
            with torch.no_grad():
                actor.log_std.add_(max(-0.1, min(0.1, step)))
    if cfg.hard_task_share > 0 and run.it % 25 == 0:
        weight = bank_distances(actor, env).double().numpy() ** cfg.hard_task_power
        env.bank.set_priority(weight, cfg.hard_task_share)


@dataclass
class _Batch:
    """One rollout, flattened over (step, environment) for the update."""

    obs: torch.Tensor
    act: torch.Tensor
    logp: torch.Tensor
    adv: torch.Tensor
    ret: torch.Tensor
    val: torch.Tensor
    distances: torch.Tensor  # every step's final distance (m), for the log


def _noise(cfg: PPOConfig, N: int, n: int) -> torch.Tensor:
    """One step's exploration noise eps ~ N(0, 1), (N, n)."""
    if cfg.antithetic:
        eps = torch.randn(N // 2, n)
        return torch.cat([eps, -eps])
    return torch.randn(N, n)


def _collect(run: _Run, next_obs: torch.Tensor) -> tuple[_Batch, torch.Tensor]:
    """Algorithm 2, lines 3-5: num_steps steps of every environment, with advantages;
    the batch and the next observation."""
    if not run.uses_critic and run.env.cfg.episode_steps == 1 and not run.relative:
        return _collect_one_shot(run)
    return _collect_steps(run, next_obs)


@torch.no_grad()
def _collect_steps(run: _Run, next_obs: torch.Tensor) -> tuple[_Batch, torch.Tensor]:
    """_collect step by step (tasks of several steps, or a critic)."""
    cfg, env, actor, critic = run.cfg, run.env, run.actor, run.critic
    T, N, n = cfg.num_steps, env.num_envs, env.dof
    if not run.buffers:  # allocated once; every step overwrites its slice
        run.buffers = {
            "obs": torch.zeros(T, N, env.obs_dim),
            "act": torch.zeros(T, N, n),
            **{k: torch.zeros(T, N) for k in ("logp", "rew", "done", "val")},
        }
    bufs = run.buffers
    obs_buf, act_buf, logp_buf = bufs["obs"], bufs["act"], bufs["logp"]
    rew_buf, done_buf, val_buf = bufs["rew"], bufs["done"], bufs["val"]
    roll_d = []
    for t in range(T):
        obs_buf[t] = next_obs
        mean_u = actor.forward_u(next_obs)
        std = actor.log_std.exp()
        u = mean_u + std * _noise(cfg, N, n)
        logp_buf[t] = gaussian_log_prob(u, mean_u, std)
        act_buf[t] = u
        if run.uses_critic:
            val_buf[t] = critic(next_obs)
        next_obs, r, term, trunc, info = env.step(actor.centre + actor.half_range * u)
        # A truncated task is bootstrapped from the state it ended in.
        if run.uses_critic and trunc.any():
            r = r + cfg.gamma * trunc.float() * critic(info["final_obs"])
        rew_buf[t] = r
        done_buf[t] = (term | trunc).float()
        roll_d.append(info["distance"])
    if run.uses_critic:
        adv = gae_advantages(
            rew_buf, val_buf, done_buf, critic(next_obs), cfg.gamma, cfg.gae_lambda
        )
        ret = adv + val_buf
    else:  # one-step tasks: compare each action with its group
        adv = group_advantages(rew_buf, cfg.group_size)
        ret = rew_buf
    batch = _Batch(
        obs_buf.reshape(T * N, -1),
        act_buf.reshape(T * N, n),
        logp_buf.reshape(-1),
        adv.reshape(-1),
        ret.reshape(-1),
        val_buf.reshape(-1),
        torch.cat(roll_d),
    )
    return batch, next_obs


@torch.no_grad()
def _collect_one_shot(run: _Run) -> tuple[_Batch, torch.Tensor]:
    """_collect for one-step tasks compared within their groups (`star train`'s default):
    no action changes a later task, so the num_steps steps run as one batch, with the
    same draws and the same numbers as step by step, in about a fifth of the time."""
    cfg, env, actor = run.cfg, run.env, run.actor
    T, N, n = cfg.num_steps, env.num_envs, env.dof
    obs, tar = env.one_shot_tasks(T)
    mean_u = actor.forward_u(obs.view(T * N, -1)).view(T, N, n)
    std = actor.log_std.exp()
    u = mean_u + std * torch.stack([_noise(cfg, N, n) for _ in range(T)])
    d, r = env.score(actor.centre + actor.half_range * u, tar)
    batch = _Batch(
        obs.view(T * N, -1),
        u.view(T * N, n),
        gaussian_log_prob(u, mean_u, std).view(-1),
        group_advantages(r, cfg.group_size).reshape(-1),
        r.reshape(-1),
        torch.zeros(T * N),
        d.reshape(-1),
    )
    return batch, env.obs()


def _update(run: _Run, b: _Batch) -> dict[str, float]:
    """Algorithm 2, lines 11-18: the clipped update over shuffled minibatches; its
    mean KL, clip fraction and losses."""
    cfg, actor, critic, opt = run.cfg, run.actor, run.critic, run.opt
    n_samples = len(b.logp)
    mb = n_samples // cfg.num_minibatches
    warm = run.it < cfg.critic_warmup
    kls, clipfracs, vlosses, plosses = [], [], [], []
    for _epoch in range(cfg.update_epochs):
        perm = torch.randperm(n_samples)
        for s in range(0, mb * cfg.num_minibatches, mb):
            idx = perm[s : s + mb]
            # index_select: the same rows as b.obs[idx], a third of the time
            mean_u = actor.forward_u(b.obs.index_select(0, idx))
            logp = gaussian_log_prob(b.act.index_select(0, idx), mean_u, actor.log_std.exp())
            log_ratio = logp - b.logp.index_select(0, idx)
            ratio = log_ratio.exp()
            with torch.no_grad():
                kl = ((ratio - 1) - log_ratio).mean()
                kls.append(float(kl))
                clipfracs.append(float(((ratio - 1).abs() > cfg.clip_coef).float().mean()))
            a = b.adv.index_select(0, idx)
            if cfg.norm_adv and cfg.group_size == 1:
                a = (a - a.mean()) / (a.std() + 1e-8)
            pg_loss = torch.max(
                -a * ratio, -a * ratio.clamp(1 - cfg.clip_coef, 1 + cfg.clip_coef)
            ).mean()
            if run.uses_critic:
                obs, ret = b.obs.index_select(0, idx), b.ret.index_select(0, idx)
                v_loss = 0.5 * (critic(obs) - ret).pow(2).mean()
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
            opt.clip_grad_norm_(run.params, cfg.max_grad_norm)
            opt.step()
            vlosses.append(float(v_loss.detach()))
            plosses.append(float(pg_loss.detach()))
            if cfg.lr_schedule == "adaptive" and not warm:
                _adapt_lr(opt, kl, cfg)
    return {
        "approx_kl": float(np.mean(kls)),
        "clip_fraction": float(np.mean(clipfracs)),
        "value_loss": float(np.mean(vlosses)) if run.uses_critic else math.nan,
        "policy_loss": float(np.mean(plosses)),
    }


def _adapt_lr(opt: FlatAdam, kl: torch.Tensor, cfg: PPOConfig) -> None:
    """The KL-adaptive learning rate: down 1.5x above 2 desired_kl, up below half."""
    lr = opt.param_groups[0]["lr"]
    if kl > 2.0 * cfg.desired_kl:
        lr = max(cfg.lr_min, lr / 1.5)
    elif kl < cfg.desired_kl / 2.0:
        lr = min(cfg.lr_max, lr * 1.5)
    for g in opt.param_groups:
        g["lr"] = lr * g["scale"]


def _average(run: _Run) -> None:
    if run.ema is None:
        return
    # a shorter memory early on, so the average does not drag the initial weights
    decay = min(run.cfg.ema_decay, run.it / (run.it + 9.0))
    with torch.no_grad():
        for pe, p in zip(run.ema.parameters(), run.actor.parameters(), strict=True):
            pe.mul_(decay).add_(p, alpha=1.0 - decay)


def _check(
    run: _Run, b: _Batch, stats: dict[str, float], seconds: float
) -> tuple[dict[str, float], float]:
    """The held-out check of the iterate (and the average), the best actor so far: this
    iteration's log row, and the success of the actor the run would return now."""
    env, cfg, actor, ema = run.env, run.cfg, run.actor, run.ema
    d_ev, *d_emas = run.checks([actor] if ema is None else [actor, ema])
    tau = env.cfg.tau
    success, med = float((d_ev <= tau).float().mean()), float(d_ev.median())
    ema_success = ema_med = float("nan")
    if ema is not None:
        ema_success, ema_med = float((d_emas[0] <= tau).float().mean()), float(d_emas[0].median())
    # the actor this run would return now: the average if kept, else the iterate
    cand, cand_success, cand_med = (
        (ema, ema_success, ema_med) if ema is not None else (actor, success, med)
    )
    # better: a higher success, or as high and a smaller median distance
    if cfg.keep_best and (cand_success, -cand_med) > (run.best["success"], -run.best["median"]):
        run.best = {
            "success": cand_success,
            "median": cand_med,
            "iteration": run.it,
            "state": copy.deepcopy(cand.state_dict()),
        }
    row = {
        "iteration": run.it,
        "seconds": round(seconds, 3),
        "samples": run.it * len(b.logp),
        "success": success,
        "mean_distance": float(d_ev.mean()),
        "median_distance": med,
        "rollout_success": float((b.distances <= tau).float().mean()),
        "rollout_median_distance": float(b.distances.median()),
        "approx_kl": stats["approx_kl"],
        "clip_fraction": stats["clip_fraction"],
        "explained_variance": explained_variance(b.val, b.ret) if run.uses_critic else math.nan,
        "value_loss": stats["value_loss"],
        "policy_loss": stats["policy_loss"],
        "learning_rate": run.opt.param_groups[0]["lr"],
        "mean_std": float(actor.log_std.detach().exp().mean()),
        "alpha": env.cfg.alpha,
        "ema_success": ema_success,
        "ema_median_distance": ema_med,
    }
    return row, cand_success


def _returned(run: _Run) -> tuple[Actor, float, float, str]:
    """The actor the run returns (best, average or last iterate), its check, and which."""
    h = run.history[-1] if run.history else {}
    success, med = h.get("success", math.nan), h.get("median_distance", math.nan)
    if run.cfg.keep_best and run.best["state"] is not None:
        out = copy.deepcopy(run.actor)
        out.load_state_dict(run.best["state"])
        kind = "average" if run.ema is not None else "iterate"
        return (
            out,
            run.best["success"],
            run.best["median"],
            (f"best {kind} (iteration {run.best['iteration']})"),
        )
    if run.ema is not None:
        ema_s, ema_m = h.get("ema_success", math.nan), h.get("ema_median_distance", math.nan)
        return run.ema, ema_s, ema_m, "weight average"
    return run.actor, success, med, "last iterate"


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
    _check_setup(env, cfg)
    run = _new_run(env, K, cfg, seed, init_actor)
    ckpt_path = Path(run_dir) / "checkpoint.pt" if run_dir else None
    log_path = Path(run_dir) / "log.csv" if run_dir else None
    if run_dir:
        Path(run_dir).mkdir(parents=True, exist_ok=True)
    next_obs = _start(run, ckpt_path, log_path)
    label = progress if isinstance(progress, str) else ""
    bar = (
        ProgressBar(cfg.max_iterations, max_seconds=cfg.max_seconds, label=label)
        if progress
        else None
    )
    t0 = time.monotonic()

    def elapsed() -> float:
        return run.seconds_before + time.monotonic() - t0

    while run.it < cfg.max_iterations and elapsed() < cfg.max_seconds:
        _steer(run)
        batch, next_obs = _collect(run, next_obs)
        stats = _update(run, batch)
        run.it += 1
        _average(run)
        row, returned_success = _check(run, batch, stats, elapsed())
        run.history.append(row)
        if log_path is not None:
            with open(log_path, "a", newline="") as f:
                csv.writer(f).writerow([row[k] for k in LOG_FIELDS])
        if bar is not None:
            bar.update(
                run.it,
                f"{row['seconds']:.0f}s success {row['success']:.3f} "
                f"median {1000 * row['median_distance']:.1f}mm kl {row['approx_kl']:.4f} "
                f"std {row['mean_std']:.4f}"
                + ("" if run.ema is None else f" ema success {row['ema_success']:.3f}"),
            )
        if run.it % cfg.checkpoint_every == 0:
            _save_checkpoint(run, ckpt_path, elapsed())
        if returned_success >= cfg.stop_success:
            break
    _save_checkpoint(run, ckpt_path, elapsed())
    seconds = elapsed()
    out, success, med, which = _returned(run)
    if bar is not None:
        bar.update(
            run.it, f"done: {which}, success {success:.3f} median {1000 * med:.1f}mm", force=True
        )
        bar.close()
    return PPOResult(out, out.export_layers(), run.it, seconds, success, med, run.history)
