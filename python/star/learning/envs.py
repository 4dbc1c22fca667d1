"""Reach environments: one definition of state, action and reward (paper III-C.2).

State (Eq. 2), n + 7 numbers: q_cur (n joint angles, rad), p_cur (3, m, the
end-effector position), p_tar (3, m, the target), d = |p_cur - p_tar| (m).
Action (Eq. 3): the absolute target joint configuration q_tar (n, rad); it is
clipped to the joint limits before it is applied.
Reward (Eq. 4): c if d <= tau, else exp(-alpha * d) (d in metres, alpha in 1/m).

A task (episode) starts from a joint configuration drawn uniformly inside the
joint limits, i.e. from the whole workspace (the absolute mapping must not
depend on where the arm starts), with a target drawn from the partition being
trained (star.kinematics.task_space.sample_targets). It ends when d <= tau (terminated) or
after `episode_steps` inferences (truncated). episode_steps = 1 makes every
inference a fresh one-shot task.

Two implementations share `observation` and `reward`:

* TorchReachEnv: batched, vectorised kinematic transitions for training. The
  stiff position servo is taken to reach the commanded (clipped) target, so
  the next state is FK of it; thousands of environments step at once.
* ReachEnv (Gymnasium, ids star/PandaReach-v0 and star/DRV90LReach-v0): full
  MuJoCo physics, the PD position servo settles on the commanded target; its step is
  star.learning.episode.physics_step, the one the physics episode loop repeats.
  Registered by ``import star`` (string entry points, nothing heavy imported).
"""

from __future__ import annotations

import os
import sys
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from star.learning.config_flags import cli
from star.learning.episode import physics_step

try:
    import gymnasium as gym
except ImportError:  # pragma: no cover - gymnasium is a hard dependency
    gym = None  # type: ignore[assignment]

if TYPE_CHECKING:
    import torch

    from star.kinematics.robots import Robot


@dataclass
class ReachConfig:
    """Task definition shared by both environments (metres, 1/metres)."""

    tau: float = 0.005  # success threshold, m
    c: float = field(default=1.0, metadata=cli("reward on success c", "--reward-c"))
    alpha: float = field(  # reward decay, 1/m: exp(-alpha d) when d > tau
        default=10.0, metadata=cli("reward decay 1/m (Eq. 4)")
    )
    episode_steps: int = field(default=15, metadata=cli("inferences per task at most"))

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def observation(q_cur: Any, p_cur: Any, p_tar: Any) -> Any:
    """Eq. (2): concat(q_cur (N, n), p_cur (N, 3), p_tar (N, 3), d (N, 1)); numpy or torch."""
    if isinstance(q_cur, np.ndarray):
        d = np.linalg.norm(p_cur - p_tar, axis=-1, keepdims=True)
        return np.concatenate([q_cur, p_cur, p_tar, d], axis=-1)
    import torch

    d = torch.linalg.vector_norm(p_cur - p_tar, dim=-1, keepdim=True)
    return torch.cat([q_cur, p_cur, p_tar, d], dim=-1)


def calibration_observations(robot: Robot, n: int = 512, seed: int = 12345) -> np.ndarray:
    """Eq. (2) observations from the whole task space, float32 (n, dof + 7).

    Start and target configurations uniform in the joint limits: the inputs
    int16 formats are calibrated on (star.hardware.quantize), shared by the runtime and
    the header exporter so both quantise a pool's actors identically.
    """
    rng = np.random.default_rng(seed)
    q = robot.sample_q(n, rng)
    tar = robot.fk(robot.sample_q(n, rng))
    return observation(q, robot.fk(q), tar).astype(np.float32)


def reward(d: Any, cfg: ReachConfig) -> Any:
    """Eq. (4): c where d <= tau, else exp(-alpha d); numpy, torch or float."""
    if isinstance(d, np.ndarray) or np.isscalar(d):
        arr = np.asarray(d)
        return np.where(arr <= cfg.tau, cfg.c, np.exp(-cfg.alpha * arr))
    import torch

    return torch.where(d <= cfg.tau, torch.full_like(d, cfg.c), torch.exp(-cfg.alpha * d))


def obs_dim(dof: int) -> int:
    return dof + 7


#: targets farther than this from the base (m) are refused: far beyond any arm, and
#: near enough that Eq. (2)'s distance cannot overflow (1e155 m squared is inf)
MAX_TARGET_M = 1e3
# a start state may lie this far outside the joint limits (rad): the servo overshoots
Q_SLACK = 1e-3


def check_task_settings(
    tau: float | None = None,
    settle_seconds: float | None = None,
    episode_steps: int | None = None,
) -> None:
    """ValueError naming the first setting that is not a task's: tau (success distance,
    m) and settle_seconds (servo time per step, s) finite and > 0, episode_steps an
    integer >= 1. None is not checked."""
    for name, v in (("tau", tau), ("settle_seconds", settle_seconds)):
        if v is not None and not (isinstance(v, (int, float, np.number)) and 0 < v < np.inf):
            raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
    if episode_steps is not None and (
        isinstance(episode_steps, bool)
        or not isinstance(episode_steps, (int, np.integer))
        or episode_steps < 1
    ):
        raise ValueError(f"episode_steps must be an integer >= 1, got {episode_steps!r}")


def _check_env_options(
    P: Any, partition: Any, c: Any, alpha: Any, goal_conditioned: Any, width: Any, height: Any
) -> None:
    """ValueError naming the first ReachEnv option that is not one: P an integer >= 1,
    partition in [0, P), c and alpha finite, goal_conditioned a bool, width and height
    integers in [1, 8192] (pixels)."""

    def is_int(v: Any) -> bool:
        return isinstance(v, (int, np.integer)) and not isinstance(v, bool)

    if not (is_int(P) and P >= 1):
        raise ValueError(f"P must be an integer >= 1, got {P!r}")
    if not (is_int(partition) and 0 <= partition < P):
        raise ValueError(f"partition must be an integer in [0, {P}), got {partition!r}")
    for name, v in (("c", c), ("alpha", alpha)):
        if isinstance(v, bool) or not isinstance(v, (int, float, np.number)) or not np.isfinite(v):
            raise ValueError(f"{name} must be a finite number, got {v!r}")
    if not isinstance(goal_conditioned, (bool, np.bool_)):
        raise ValueError(f"goal_conditioned must be True or False, got {goal_conditioned!r}")
    for name, v in (("width", width), ("height", height)):
        if not (is_int(v) and 1 <= v <= 8192):
            raise ValueError(f"{name} must be an integer number of pixels in [1, 8192], got {v!r}")


def check_targets(xyz: Any) -> np.ndarray:
    """Targets (m) as float64 (N, 3) or (3,): finite and within MAX_TARGET_M of the
    base, else ValueError."""
    if np.iscomplexobj(xyz):
        raise ValueError("targets must be real metres, got complex numbers")
    a = np.asarray(xyz, dtype=np.float64)
    if a.ndim not in (1, 2) or a.shape[-1] != 3:
        raise ValueError(f"targets must be (3,) or (N, 3) metres, got shape {a.shape}")
    if not (np.isfinite(a).all() and (np.abs(a) <= MAX_TARGET_M).all()):
        raise ValueError(f"targets must be finite metres within {MAX_TARGET_M:g} m of the base")
    return a


def check_start_q(robot: Robot, q: Any, what: str = "q") -> np.ndarray:
    """Joint angles (rad) as float64 (..., dof) within the robot's joint limits (give or
    take Q_SLACK), else ValueError: a start state elsewhere is not one the arm can be
    in, and MuJoCo cannot simulate from 1e300 rad."""
    a = np.asarray(q, dtype=np.float64)
    if a.ndim == 0 or a.shape[-1] != robot.dof:
        raise ValueError(f"{what} must end in dof = {robot.dof} joint angles, got shape {a.shape}")
    lo, hi = robot.joint_limits
    if not (np.isfinite(a).all() and (a >= lo - Q_SLACK).all() and (a <= hi + Q_SLACK).all()):
        raise ValueError(f"{what} (rad) must be finite and within the joint limits of {robot.name}")
    return a


class TargetBank:
    """A fixed, seeded bank of reachable targets of one partition, drawn from in batches.

    sample_targets is vectorised but not free; training draws millions of
    targets, so a bank of `size` targets (default 200k) is made once and
    sampled with replacement. Evaluation uses a differently seeded draw.
    """

    def __init__(
        self,
        robot: Robot,
        P: int,
        partition: int,
        size: int,
        seed: int,
        r_xy_max: float | None = None,
        r_xy_min: float | None = None,
    ) -> None:
        from star.kinematics.task_space import sample_targets

        rng = np.random.default_rng([seed, partition, 7919])
        self.xyz, self.q = sample_targets(robot, P, partition, size, rng, r_xy_max, r_xy_min)
        # Optional prioritised draws (star.learning.ppo.PPOConfig.hard_task_share), see
        # set_priority.
        self.priority: np.ndarray | None = None
        self.priority_share = 0.0
        self._cdf: np.ndarray | None = None

    def set_priority(self, weight: np.ndarray | None, share: float = 0.0) -> None:
        """From now on `share` of each draw picks targets with probability proportional
        to `weight` (one non-negative number per target), the rest uniformly; None
        goes back to uniform draws."""
        if weight is None:
            self.priority, self.priority_share, self._cdf = None, 0.0, None
            return
        if not 0 <= share <= 1:
            raise ValueError(f"priority share {share} must be in [0, 1]")
        weight = np.asarray(weight, dtype=np.float64)
        if weight.shape != (len(self.xyz),) or not np.all(weight >= 0) or weight.sum() <= 0:
            raise ValueError(
                f"priority needs {len(self.xyz)} non-negative weights with a positive sum"
            )
        self.priority, self.priority_share = weight / weight.sum(), float(share)
        self._cdf = np.cumsum(self.priority)

    def draw(self, n: int, rng: np.random.Generator) -> np.ndarray:
        if self._cdf is None:
            return self.xyz[rng.integers(0, len(self.xyz), size=n)]
        k = int(round(self.priority_share * n))
        # inverse-CDF sampling: O(k log size), where rng.choice(p=...) is O(size) per call
        picked = np.searchsorted(self._cdf, rng.random(k) * self._cdf[-1], side="right")
        idx = np.concatenate(
            [rng.integers(0, len(self.xyz), size=n - k), np.minimum(picked, len(self.xyz) - 1)]
        )
        return self.xyz[idx]


class TorchReachEnv:
    """Batched kinematic reach environment (training). All tensors (num_envs, ...) float32.

    step(action) clips the action to the joint limits, moves the arm there
    (p_cur = FK(q)), and returns (obs, reward, terminated, truncated, info);
    finished tasks restart automatically with a new start and target, and
    info["final_obs"] holds the observation they ended in (for bootstrapping
    truncated tasks); info["distance"] is d after the move, metres.

    group G (episode_steps = 1 only): environments j, j + N/G, j + 2N/G, ... (N =
    num_envs) always hold the same task, so PPO can compare G actions on one
    task (star.learning.ppo.PPOConfig.group_size, antithetic).

    mapping "absolute" (STAR): an action is the joint target itself. "relative"
    (the baselines' mapping, paper IV-B): an action is a joint change, clipped to
    +-max_step rad per joint and added to the current joints, so a task takes
    many steps; the runtime moves a relative network's arm the same way
    (star.deploy.runtime, Network.max_step).

    starts (optional): a TargetBank whose joint configurations the tasks start
    from (the conventional relative set-up of Fig. 8: starts in the training
    partition); None starts them uniformly in the joint limits (STAR).

    joint1_window (optional): (lo, hi) rad that commands hold joint 1 to, one arm
    family for a sector behind the base (star.learning.arm_family); starts still use the
    robot's limits.
    """

    def __init__(
        self,
        robot: Robot,
        P: int,
        partition: int,
        num_envs: int,
        cfg: ReachConfig | None = None,
        seed: int = 0,
        bank_size: int = 200_000,
        bank: TargetBank | None = None,
        group: int = 1,
        mapping: str = "absolute",
        max_step: float | None = None,
        starts: TargetBank | None = None,
        joint1_window: tuple[float, float] | None = None,
        r_xy_max: float | None = None,
        r_xy_min: float | None = None,
    ) -> None:
        import torch

        if mapping not in ("absolute", "relative"):
            raise ValueError(f"mapping must be 'absolute' or 'relative', got {mapping!r}")
        if mapping == "relative" and not (max_step is not None and max_step > 0):
            raise ValueError(f"a relative mapping needs max_step > 0 rad, got {max_step!r}")
        if mapping == "absolute" and max_step is not None:
            raise ValueError("max_step is the relative mapping's joint change; absolute has none")
        if group < 1 or num_envs % group:
            raise ValueError(f"group {group} must be >= 1 and divide num_envs {num_envs}")
        if group > 1 and (cfg or ReachConfig()).episode_steps != 1:
            raise ValueError(
                "task groups (group > 1) need episode_steps = 1 (every task lasts one step); "
                "use group 1 (star train --group-size 1) for multi-step tasks"
            )
        self.group = int(group)
        self.mapping = mapping
        self.max_step = None if max_step is None else float(max_step)
        self.starts = starts
        self.robot = robot
        self.cfg = cfg or ReachConfig()
        self.num_envs = int(num_envs)
        self.P, self.partition = int(P), int(partition)
        self.dof = robot.dof
        self.obs_dim = obs_dim(robot.dof)
        self.rng = np.random.default_rng([seed, partition, 1])
        # an inner band's env (star.learning.arm_family.inner_band) draws its targets nearer than
        # r_xy_max (m) to the z axis, a split sector's own actor's at least r_xy_min (m) from
        # it: training and held-out checks alike
        self.r_xy_max, self.r_xy_min = r_xy_max, r_xy_min
        self.bank = bank or TargetBank(robot, P, partition, bank_size, seed, r_xy_max, r_xy_min)
        lo, hi = robot.joint_limits
        self.lo = torch.tensor(lo, dtype=torch.float32)
        self.hi = torch.tensor(hi, dtype=torch.float32)
        if joint1_window is not None:
            w_lo, w_hi = (float(v) for v in joint1_window)
            if not lo[0] <= w_lo < w_hi <= hi[0]:
                raise ValueError(
                    f"joint-1 window [{w_lo}, {w_hi}] rad must be a non-empty part of joint "
                    f"1's limits [{lo[0]}, {hi[0]}]"
                )
            self.lo[0], self.hi[0] = w_lo, w_hi
        self.q = torch.zeros(self.num_envs, self.dof)
        self.p = torch.zeros(self.num_envs, 3)
        self.tar = torch.zeros(self.num_envs, 3)
        self.t = torch.zeros(self.num_envs, dtype=torch.long)

    def _fk(self, q: torch.Tensor) -> torch.Tensor:
        """FK in float32 (within 0.2 um of float64 on both robots), differentiable."""
        return self.robot.fk(q)

    def sample_starts(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """n start configurations (rad): uniform in the joint limits, or drawn from the
        `starts` bank's configurations when the env has one."""
        if self.starts is None:
            return self.robot.sample_q(n, rng)
        return self.starts.q[rng.integers(0, len(self.starts.q), size=n)]

    def _draw(self, m: int) -> tuple[torch.Tensor, torch.Tensor]:
        """m new tasks: (m, dof) start joints (rad) and (m, 3) targets (m), float32."""
        import torch

        q0 = torch.as_tensor(self.sample_starts(m, self.rng), dtype=torch.float32)
        return q0, torch.as_tensor(self.bank.draw(m, self.rng), dtype=torch.float32)

    def _restart(self, idx: torch.Tensor) -> None:
        n = int(idx.numel())
        if n == 0:
            return
        # With groups every task ends each step, so idx is all N environments.
        m = n // self.group
        q0, tar = self._draw(m)
        if self.group > 1:
            q0, tar = q0.repeat(self.group, 1), tar.repeat(self.group, 1)
        self.q[idx] = q0
        self.p[idx] = self._fk(q0)
        self.tar[idx] = tar
        self.t[idx] = 0

    def obs(self) -> torch.Tensor:
        return observation(self.q, self.p, self.tar)

    def reset(self) -> torch.Tensor:
        import torch

        self._restart(torch.arange(self.num_envs))
        return self.obs()

    def clip(self, q: torch.Tensor) -> torch.Tensor:
        """Joint targets (rad) clipped to the limits, as step() clips an action."""
        import torch

        return torch.maximum(torch.minimum(q, self.hi), self.lo)

    def step(self, action: torch.Tensor) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        import torch

        a = action.detach().to(torch.float32)
        if self.mapping == "relative":
            step = cast(float, self.max_step)  # a relative env always has one
            a = self.q + a.clamp(-step, step)
        q = self.clip(a)
        self.q = q
        self.p = self._fk(q)
        d = torch.linalg.vector_norm(self.p - self.tar, dim=-1)
        r = reward(d, self.cfg)
        self.t += 1
        terminated = d <= self.cfg.tau
        truncated = (~terminated) & (self.t >= self.cfg.episode_steps)
        final_obs = self.obs()
        done = torch.nonzero(terminated | truncated).flatten()
        self._restart(done)
        info = {"distance": d, "final_obs": final_obs, "success": terminated}
        return self.obs(), r, terminated, truncated, info

    # One-step tasks do not depend on the actions before them, so a trainer can take
    # many steps' tasks at once and score all their actions in one batch: the same
    # draws, in the same order, and the same numbers as step() by step().

    def one_shot_tasks(self, steps: int) -> tuple[torch.Tensor, torch.Tensor]:
        """The current task set and the next steps - 1 that step() would restart to:
        (steps, num_envs, obs_dim) observations and (steps, num_envs, 3) targets (m),
        for score(). The env moves on to the set after them (obs() gives it)."""
        import torch

        if self.cfg.episode_steps != 1 or self.mapping != "absolute":
            raise ValueError(
                "one_shot_tasks needs one-step tasks (episode_steps 1), absolute mapping"
            )
        if steps < 1:
            raise ValueError(f"steps must be >= 1, got {steps}")
        m = self.num_envs // self.group
        draws = [self._draw(m) for _ in range(steps)]  # in step()'s order
        q0, tar = torch.cat([q for q, _ in draws]), torch.cat([t for _, t in draws])
        # FK before repeating the groups: the same numbers for 1 / group of the work
        p0 = self._fk(q0)
        q0, p0, tar = (x.view(steps, m, -1).repeat(1, self.group, 1) for x in (q0, p0, tar))
        q, p, t = (torch.cat([now[None], new[:-1]]) for now, new in
                   ((self.q, q0), (self.p, p0), (self.tar, tar)))  # fmt: skip
        self.q, self.p, self.tar = q0[-1].clone(), p0[-1].clone(), tar[-1].clone()
        self.t.zero_()
        return observation(q, p, t), t

    def score(self, action: torch.Tensor, tar: torch.Tensor) -> tuple[Any, Any]:
        """Final distance d (m) and reward of one-step tasks: action (..., dof) absolute
        joint targets (rad, clipped to the limits), tar (..., 3) m. Changes nothing."""
        import torch

        q = self.clip(action.detach().to(torch.float32))
        p = self._fk(q.reshape(-1, self.dof)).view(*q.shape[:-1], 3)
        d = torch.linalg.vector_norm(p - tar, dim=-1)
        return d, reward(d, self.cfg)


# ---- Gymnasium + MuJoCo physics ---------------------------------------------------------

from star import GYM_IDS  # noqa: E402, F401  (re-exported; registered by `import star`)

if gym is not None:

    class ReachEnv(gym.Env):
        """Reach task in full MuJoCo physics with the robot's PD position servo.

        reset() places the arm at a joint configuration drawn uniformly inside
        the limits (qvel = 0) and draws a target from partition `partition` of
        P; ``reset(options={"target": xyz, "q": q0})`` sets either instead (m,
        rad). step(q_tar) clips q_tar to the limits, lets the servo settle on it
        (Robot.settle, at most `settle_seconds` simulated), and scores the
        resulting flange position with Eq. (4); ``info["is_success"]`` says
        whether it is within tau. Observations are float32 Eq. (2) vectors, or
        with ``goal_conditioned=True`` a Dict of "observation" (q_cur, p_cur),
        "achieved_goal" (p_cur) and "desired_goal" (p_tar) with
        ``compute_reward`` for HER-style relabelling. Actions are absolute joint
        angles (rad) in a Box spanning the joint limits. ``render_mode``
        "rgb_array" returns frames from MuJoCo's offscreen renderer (headless
        through EGL, see star.kinematics.scene); "human" opens MuJoCo's viewer (needs a
        display).
        """

        metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 10}

        def __init__(
            self,
            robot: str = "panda",
            P: int = 1,
            partition: int = 0,
            tau: float = 0.005,
            c: float = 1.0,
            alpha: float = 10.0,
            episode_steps: int = 15,
            settle_seconds: float = 3.0,
            render_mode: str | None = None,
            goal_conditioned: bool = False,
            width: int = 480,
            height: int = 360,
        ) -> None:
            from star.kinematics.robots import load_robot

            if render_mode not in (None, *self.metadata["render_modes"]):
                raise ValueError(
                    f"render_mode must be one of {self.metadata['render_modes']} or None, "
                    f"got {render_mode!r}"
                )
            check_task_settings(tau, settle_seconds, episode_steps)
            _check_env_options(P, partition, c, alpha, goal_conditioned, width, height)
            if render_mode == "human" and sys.platform.startswith("linux"):
                if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
                    raise ValueError("render_mode 'human' needs a display; use 'rgb_array'")
            self.robot = load_robot(robot)
            self.P, self.partition = int(P), int(partition)
            self.cfg = ReachConfig(tau=tau, c=c, alpha=alpha, episode_steps=episode_steps)
            self.settle_seconds = float(settle_seconds)
            self.render_mode, self.goal_conditioned = render_mode, bool(goal_conditioned)
            self._size = (int(width), int(height))
            self._scene: Any = None
            self._viewer: Any = None
            lo, hi = self.robot.joint_limits
            self.action_space = gym.spaces.Box(
                lo.astype(np.float32), hi.astype(np.float32), dtype=np.float32
            )
            n = self.robot.dof
            box = lambda k: gym.spaces.Box(-np.inf, np.inf, shape=(k,), dtype=np.float32)  # noqa: E731
            if self.goal_conditioned:
                self.observation_space = gym.spaces.Dict(
                    {"observation": box(n + 3), "achieved_goal": box(3), "desired_goal": box(3)}
                )
            else:
                self.observation_space = box(obs_dim(n))
            self.data = self.robot.new_data()
            self._tar = np.zeros(3)
            self._t = 0

        def _obs(self) -> Any:
            q = self.robot.joint_angles(self.data)
            p = np.asarray(self.robot.ee_pos(self.data), dtype=np.float64)
            if self.goal_conditioned:
                return {
                    "observation": np.concatenate([q, p]).astype(np.float32),
                    "achieved_goal": p.astype(np.float32),
                    "desired_goal": self._tar.astype(np.float32),
                }
            return observation(q[None], p[None], self._tar[None])[0].astype(np.float32)

        def _distance(self) -> float:
            return float(np.linalg.norm(self.robot.ee_pos(self.data) - self._tar))

        def compute_reward(
            self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any
        ) -> np.ndarray:
            """Eq. (4) for any batch of (achieved, desired) goals (m), as HER needs."""
            d = np.linalg.norm(np.asarray(achieved_goal) - np.asarray(desired_goal), axis=-1)
            return np.asarray(reward(np.asarray(d, dtype=np.float64), self.cfg))

        def reset(
            self, *, seed: int | None = None, options: dict[str, Any] | None = None
        ) -> tuple[Any, dict[str, Any]]:
            from star.kinematics.task_space import sample_targets

            super().reset(seed=seed)
            if options is not None and not isinstance(options, dict):
                raise ValueError(f"reset options must be a dict, got {type(options).__name__}")
            opts = dict(options or {})
            unknown = set(opts) - {"target", "q"}
            if unknown:
                raise ValueError(f"reset options are 'target' and 'q', got {sorted(unknown)}")
            # every option checked, and the new state built, before any is changed: a
            # refused reset leaves the environment as it was
            q0 = self.robot.sample_q(1, self.np_random)[0]
            if opts.get("q") is not None:
                q0 = check_start_q(
                    self.robot, self._vector(opts["q"], self.robot.dof, "reset option q (rad)")
                )
            if opts.get("target") is not None:
                tar = check_targets(self._vector(opts["target"], 3, "reset option target (m)"))
            else:
                tar = sample_targets(self.robot, self.P, self.partition, 1, self.np_random)[0][0]
            self.data, self._tar = self.robot.new_data(q0), tar
            self._t = 0
            d = self._distance()
            return self._obs(), {"distance": d, "is_success": d <= self.cfg.tau}

        @staticmethod
        def _vector(v: Any, n: int, what: str) -> np.ndarray:
            if np.iscomplexobj(v):
                raise ValueError(f"{what} must be {n} real numbers, got complex ones")
            a = np.asarray(v, dtype=np.float64)
            if a.shape != (n,) or not np.all(np.isfinite(a)):
                raise ValueError(f"{what} must be {n} finite numbers, got {v!r}")
            return a

        def step(self, action: np.ndarray) -> tuple[Any, float, bool, bool, dict]:
            """One inference of an outside agent: the step run_episode repeats
            (star.learning.episode.physics_step), scored by Eq. (4)."""
            # a NaN, inf or complex command is refused, not clipped into a real one
            q_tar = self._vector(action, self.robot.dof, "the action (rad)")
            sim_s, _, d = physics_step(self.robot, self.data, self._tar, q_tar, self.settle_seconds)
            self._t += 1
            obs = self._obs()
            r = float(reward(np.float64(d), self.cfg))
            terminated = d <= self.cfg.tau
            truncated = (not terminated) and self._t >= self.cfg.episode_steps
            if self.render_mode == "human":
                self.render()
            info = {"distance": d, "settle_seconds": sim_s, "is_success": terminated}
            return obs, r, terminated, truncated, info

        def render(self) -> np.ndarray | None:
            if self.render_mode == "rgb_array":
                if self._scene is None:
                    from star.kinematics.scene import Scene

                    self._scene = Scene(self.robot, *self._size)
                return self._scene.frame(self.data, self._tar)
            if self.render_mode == "human":
                if self._viewer is None:
                    import mujoco.viewer

                    self._viewer = mujoco.viewer.launch_passive(self.robot.model, self.data)
                self._viewer.sync()
            return None

        def close(self) -> None:
            if self._scene is not None:
                self._scene.close()
                self._scene = None
            if self._viewer is not None:
                self._viewer.close()
                self._viewer = None
