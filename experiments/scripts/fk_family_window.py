"""The FK trainer on one sector with and without its arm family's joint-1 window.

    python experiments/scripts/fk_family_window.py --P 512 --sector 373 --steps 10000

Trains a K = 22 actor (the DRV90L's 8 KiB one) for the sector twice, seed 0: over joint
1's whole range, then with star.learning.arm_family's window for the sector; each is checked on
the same 4,000 held-out targets of the sector, starts uniform, one shot, clipped to the
robot's limits as deployment clips it (kinematic).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from star.kinematics.robots import load_robot
from star.kinematics.task_space import sample_targets
from star.learning.arm_family import joint1_window
from star.learning.envs import TorchReachEnv, observation
from star.learning.fk_trainer import FKConfig, train_fk
from star.learning.spec import default_reach_config
from star.pool import layers_forward


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--P", type=int, default=512)
    ap.add_argument("--sector", type=int, default=373)
    ap.add_argument("--steps", type=int, default=10_000)
    args = ap.parse_args()
    torch.set_num_threads(1)
    robot = load_robot("drv90l")
    w = joint1_window(robot, args.P, args.sector)
    rng = np.random.default_rng(99)
    tar, _ = sample_targets(robot, args.P, args.sector, 4000, rng)
    q0 = robot.sample_q(len(tar), rng)
    obs = observation(q0, robot.fk(q0), tar)
    for window in (None, None if w is None else (w.lo, w.hi)):
        env = TorchReachEnv(
            robot, args.P, args.sector, 1, default_reach_config(), joint1_window=window
        )
        t = time.time()
        res = train_fk(env, 22, FKConfig(max_steps=args.steps), seed=0, progress=False)
        q = robot.clip_q(layers_forward(res.layers, obs))
        ok = np.mean(np.linalg.norm(robot.fk(q) - tar, axis=1) <= 0.005)
        name = "whole joint-1 range" if window is None else f"{w.family} window"
        print(f"{name}: one-shot success {ok:.4f} ({time.time() - t:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
