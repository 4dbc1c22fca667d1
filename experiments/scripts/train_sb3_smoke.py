"""Smoke check: a stock library's PPO (Stable-Baselines3) trains on star/PandaReach-v0.

Not a test (SB3 is not a dependency of STAR): `pip install stable-baselines3`, then

    python experiments/scripts/train_sb3_smoke.py --steps 4096

It checks the Gymnasium environment with SB3's own env checker, trains SB3's
PPO for --steps environment steps in full MuJoCo physics, and prints the mean
final distance of the deterministic policy before and after, in millimetres.
The run is far too short to reach the paper's precision; it shows that the
environment works with a stock trainer, nothing more.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np


def mean_distance(model, env: gym.Env, episodes: int, seed: int) -> float:
    d = []
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        act, _ = model.predict(obs, deterministic=True)
        _, _, _, _, info = env.step(act)
        d.append(info["distance"])
    return 1000.0 * float(np.mean(d))


def main() -> None:
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_checker import check_env

    import star.learning.envs  # noqa: F401  (registers the ids)

    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=4096)
    ap.add_argument("--robot", default="panda")
    ap.add_argument("--partitions", type=int, default=32)
    args = ap.parse_args()
    env_id = star.learning.envs.GYM_IDS[args.robot]
    env = gym.make(env_id, P=args.partitions, partition=0, episode_steps=1)
    check_env(env.unwrapped)
    model = PPO(
        "MlpPolicy",
        env,
        n_steps=512,
        batch_size=128,
        gamma=0.8,
        gae_lambda=0.9,
        clip_range=0.1,
        seed=0,
        verbose=0,
        device="cpu",
    )
    before = mean_distance(model, env, 50, 10_000)
    t0 = time.monotonic()
    model.learn(total_timesteps=args.steps)
    after = mean_distance(model, env, 50, 10_000)
    print(
        f"SB3 PPO on {env_id}: {args.steps} physics steps in {time.monotonic() - t0:.1f}s; "
        f"deterministic one-shot mean distance {before:.1f} mm -> {after:.1f} mm"
    )


if __name__ == "__main__":
    main()
