"""Training throughput: environment samples per second of STAR's trainers and of
Stable-Baselines3's PPO, on one robot's partition 0, one thread each, in one run; then
many partitions trained one at a time against the same partitions trained at once.

    python bench/bench_training.py [--robot drv90l] [--seconds 20] [--profile]
                                   [--partitions 16] [--iterations 200]

Rows (each trains for --seconds of wall clock; samples = environment steps consumed,
updates included):

- STAR PPO: star.learning.ppo.train_ppo with `star train`'s configuration (default_ppo_config)
  on the batched kinematic torch environment (star.learning.envs.TorchReachEnv).
- STAR PPO, step by step: the same run with the rollout's num_steps steps taken one at a
  time (star.learning.ppo.rollout.collect_steps) and torch.optim.Adam + clip_grad_norm_
  instead of FlatAdam, the code before issue 16's speed-up. It computes the same numbers
  (tests pin both paths together), so the ratio of the two rows is the speed-up alone.
- STAR FK trainer: star.learning.fk_trainer.train_fk, one sample = one (start, target) task.
- SB3 PPO, kinematic: Stable-Baselines3's PPO on the same TorchReachEnv through a small
  VecEnv adapter (128 environments, rollouts and minibatches of STAR's sizes, the
  actor's 4 x K tanh layers): the same task and FK, SB3's training loop.
- SB3 PPO, MuJoCo: SB3's PPO on star/<Robot>Reach-v0, the Gymnasium environment in
  full physics (one environment; the PD servo settles on every action).

Many partitions (the second table): partitions 0 .. --partitions - 1 trained for
--iterations iterations each with `star train`'s configuration, one at a time by
train_ppo, then all at once by star.learning.ppo.batched.train_ppo_batched (one thread
both): wall time, samples per second, and each way's held-out kinematic success per
partition (the last check's), so the speed-up is read beside what it trains.

Needs stable-baselines3 (not a dependency of STAR: `pip install stable-baselines3`);
without it the SB3 rows say so. --profile adds cProfile's top functions of the STAR
PPO run (by own time), which is where docs/training.md's profile comes from.
"""

from __future__ import annotations

import argparse
import contextlib
import cProfile
import io
import platform
import pstats
import tempfile
import time
from collections.abc import Iterator
from dataclasses import replace
from typing import Any

import numpy as np
import torch

from star.hardware.sizing import max_hidden_width, parse_budget
from star.kinematics.robots import load_robot
from star.learning.fk_trainer import FKConfig, train_fk
from star.learning.jobs import ppo_env
from star.learning.ppo import loop as ppo_loop
from star.learning.ppo import train_ppo
from star.learning.ppo.batched import train_ppo_batched
from star.learning.ppo.rollout import collect_steps
from star.learning.spec import TrainSpec, default_ppo_config, default_reach_config

DESIGN = {"panda": ("32KiB", 128), "drv90l": ("8KiB", 512)}


def star_ppo(robot: Any, K: int, P: int, seconds: float) -> tuple[int, float]:
    ppo = replace(default_ppo_config(), max_seconds=seconds)
    spec = TrainSpec(robot.name, K, reach=default_reach_config(), ppo=ppo)
    env = ppo_env(spec, robot, P, 0)
    with tempfile.TemporaryDirectory() as d:
        res = train_ppo(env, K, spec.ppo, run_dir=d, progress=False)
    return int(res.history[-1]["samples"]), res.seconds


class _TorchAdam(torch.optim.Adam):
    """torch.optim.Adam with FlatAdam's constructor and clip_grad_norm_ (the row before)."""

    def __init__(self, groups: list[dict[str, Any]], eps: float) -> None:
        super().__init__(groups, eps=eps, foreach=True)

    def clip_grad_norm_(self, params: list[torch.nn.Parameter], max_norm: float) -> Any:
        return torch.nn.utils.clip_grad_norm_(params, max_norm)


@contextlib.contextmanager
def step_by_step() -> Iterator[None]:
    """train_ppo with the step loop and torch.optim.Adam while inside."""
    saved = ppo_loop.FlatAdam, ppo_loop.collect
    ppo_loop.FlatAdam, ppo_loop.collect = _TorchAdam, collect_steps
    try:
        yield
    finally:
        ppo_loop.FlatAdam, ppo_loop.collect = saved


def star_ppo_steps(robot: Any, K: int, P: int, seconds: float) -> tuple[int, float]:
    with step_by_step():
        return star_ppo(robot, K, P, seconds)


def star_fk(robot: Any, K: int, P: int, seconds: float) -> tuple[int, float]:
    spec = TrainSpec(robot.name, K, reach=default_reach_config())
    env = ppo_env(spec, robot, P, 0)
    cfg = FKConfig(max_steps=10**9, max_seconds=seconds)
    res = train_fk(env, K, cfg, progress=False)
    return res.steps * cfg.batch_size, res.seconds


def _kinematic_vec_env(robot: Any, P: int, n: int) -> Any:
    import gymnasium as gym
    from stable_baselines3.common.vec_env import VecEnv

    from star.learning.envs import TorchReachEnv

    class KinematicVecEnv(VecEnv):
        """SB3's VecEnv over star's batched TorchReachEnv (absolute joint targets)."""

        render_mode = None

        def __init__(self) -> None:
            self.env = TorchReachEnv(robot, P, 0, n, default_reach_config())
            lo, hi = (np.asarray(v, np.float32) for v in robot.joint_limits)
            obs = gym.spaces.Box(-np.inf, np.inf, (self.env.obs_dim,), np.float32)
            super().__init__(n, obs, gym.spaces.Box(lo, hi, dtype=np.float32))

        def reset(self) -> np.ndarray:
            return self.env.reset().numpy()

        def step_async(self, actions: np.ndarray) -> None:
            self._a = torch.as_tensor(actions)

        def step_wait(self) -> Any:
            obs, r, term, trunc, info = self.env.step(self._a)
            done = (term | trunc).numpy()
            infos: list[dict] = [{} for _ in range(n)]
            for i in np.flatnonzero(done):
                infos[i]["terminal_observation"] = info["final_obs"][i].numpy()
            return obs.numpy(), r.numpy(), done, infos

        def close(self) -> None:
            pass

        def get_attr(self, name: str, indices: Any = None) -> list:
            return [getattr(self, name)] * n

        def set_attr(self, name: str, value: Any, indices: Any = None) -> None:
            setattr(self, name, value)

        def env_method(self, *args: Any, **kw: Any) -> list:
            return [None] * n

        def env_is_wrapped(self, wrapper: Any, indices: Any = None) -> list[bool]:
            return [False] * n

    return KinematicVecEnv()


def sb3_ppo(robot: Any, K: int, P: int, seconds: float, physics: bool) -> tuple[int, float]:
    import gymnasium as gym
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback

    import star

    cfg = default_ppo_config()

    class Clock(BaseCallback):
        def _on_training_start(self) -> None:
            self.t0 = time.perf_counter()

        def _on_step(self) -> bool:
            return time.perf_counter() - self.t0 < seconds

    if physics:
        env: Any = gym.make(star.GYM_IDS[robot.name], P=P, partition=0, episode_steps=1)
        n_steps, batch = 256, 64
    else:
        n = 128
        env = _kinematic_vec_env(robot, P, n)
        n_steps, batch = cfg.batch_size // n, cfg.batch_size // cfg.num_minibatches
    arch = {"net_arch": {"pi": [K] * 4, "vf": [K] * 4}, "activation_fn": torch.nn.Tanh}
    model = PPO(
        "MlpPolicy",
        env,
        n_steps=n_steps,
        batch_size=batch,
        n_epochs=cfg.update_epochs,
        gamma=cfg.gamma,
        gae_lambda=cfg.gae_lambda,
        clip_range=cfg.clip_coef,
        policy_kwargs=arch,
        seed=0,
        device="cpu",
        verbose=0,
    )
    clock = Clock()
    t0 = time.perf_counter()
    model.learn(total_timesteps=10**9, callback=clock)
    return int(model.num_timesteps), time.perf_counter() - t0


def many_partitions(robot: Any, K: int, P: int, n: int, iterations: int) -> list[dict]:
    """n partitions trained one at a time and batched: a row per way."""
    ppo = replace(default_ppo_config(), max_iterations=iterations)
    spec = TrainSpec(robot.name, K, reach=default_reach_config(), ppo=ppo)
    rows = []
    for way in ("one at a time", "batched"):
        envs = [ppo_env(spec, robot, P, i) for i in range(n)]  # banks made before the clock
        t0 = time.perf_counter()
        if way == "batched":
            res = train_ppo_batched(envs, K, ppo, [0] * n, progress=False)
        else:
            res = [train_ppo(e, K, ppo, seed=0, progress=False) for e in envs]
        s = time.perf_counter() - t0
        success = np.array([r.history[-1]["success"] for r in res])
        samples = sum(int(r.history[-1]["samples"]) for r in res)
        rows.append({"way": way, "seconds": s, "samples": samples, "success": success})
    return rows


def profile_ppo(robot: Any, K: int, P: int, seconds: float, top: int = 18) -> str:
    prof = cProfile.Profile()
    prof.enable()
    star_ppo(robot, K, P, seconds)
    prof.disable()
    buf = io.StringIO()
    pstats.Stats(prof, stream=buf).sort_stats("tottime").print_stats(top)
    return buf.getvalue()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="drv90l", choices=sorted(DESIGN))
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--profile", action="store_true")
    ap.add_argument("--partitions", type=int, default=16, help="for the second table")
    ap.add_argument("--iterations", type=int, default=200, help="each, second table")
    args = ap.parse_args()
    torch.set_num_threads(1)
    robot = load_robot(args.robot)
    budget, P = DESIGN[args.robot]
    K = max_hidden_width(parse_budget(budget), robot.dof, "fp32")
    runs: list[tuple[str, Any]] = [
        (
            "STAR PPO (one partition, batched kinematic env)",
            lambda: star_ppo(robot, K, P, args.seconds),
        ),
        ("STAR PPO, step by step + torch Adam", lambda: star_ppo_steps(robot, K, P, args.seconds)),
        ("STAR FK trainer", lambda: star_fk(robot, K, P, args.seconds)),
    ]
    try:
        import stable_baselines3

        ver = stable_baselines3.__version__
        runs += [
            (
                f"SB3 {ver} PPO, same kinematic env (VecEnv, 128)",
                lambda: sb3_ppo(robot, K, P, args.seconds, False),
            ),
            (
                f"SB3 {ver} PPO, MuJoCo Gymnasium env (1)",
                lambda: sb3_ppo(robot, K, P, args.seconds, True),
            ),
        ]
    except ImportError:
        print("(no SB3 rows: pip install stable-baselines3)")
    print(
        f"{robot.name}, partition 0 of P = {P}, K = {K} ({budget} fp32), one thread, "
        f"{args.seconds:g} s each; {platform.processor() or platform.machine()}, torch "
        f"{torch.__version__}\n"
    )
    rates = {}
    print("| trainer | samples | seconds | samples/s | vs STAR PPO |\n|---|---|---|---|---|")
    for name, fn in runs:
        n, s = fn()
        rates[name] = n / s
        ref = rates[runs[0][0]]
        print(f"| {name} | {n} | {s:.1f} | {n / s:,.0f} | {n / s / ref:.3g}x |", flush=True)
    print(
        f"\n{args.partitions} partitions (0-{args.partitions - 1}), {args.iterations} "
        "iterations each; held-out kinematic success at the last check\n\n"
        "| way | seconds | samples/s | vs one at a time | success mean | min | max |\n"
        "|---|---|---|---|---|---|---|"
    )
    base = None
    for row in many_partitions(robot, K, P, args.partitions, args.iterations):
        rate = row["samples"] / row["seconds"]
        base = base or rate
        su = row["success"]
        print(f"| {row['way']} | {row['seconds']:.1f} | {rate:,.0f} | {rate / base:.2f}x | "
              f"{su.mean():.3f} | {su.min():.3f} | {su.max():.3f} |", flush=True)  # fmt: skip
    if args.profile:
        print("\ncProfile of the STAR PPO run (by own time):\n")
        print(profile_ppo(robot, K, P, args.seconds))


if __name__ == "__main__":
    main()
