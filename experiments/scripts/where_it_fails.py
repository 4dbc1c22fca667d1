"""Where partition 0 of a pool misses: kinematic one-shot success by target region.

    python experiments/scripts/where_it_fails.py models/pools/<pool> [--tasks 20000]

Draws tasks as training and `star eval` do (targets uniform over the partition's joint
samples, starts uniform in the limits; seed 7), runs the actor's mean once, and prints
the success at tau = 5 mm by polar angle theta and radius r of the target, and how
often a failed task's command sits within 2% of a joint limit.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from star.kinematics.robots import load_robot
from star.kinematics.task_space import sample_targets
from star.learning.actor import mean_action
from star.learning.envs import ReachConfig, TorchReachEnv
from star.pool import WeightPool


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("pool")
    ap.add_argument("--tasks", type=int, default=20000)
    a = ap.parse_args()
    pool = WeightPool.load(a.pool)
    robot = load_robot(pool.robot_name)
    rng = np.random.default_rng(7)
    xyz, _ = sample_targets(robot, pool.P, 0, a.tasks, rng)
    starts = torch.as_tensor(robot.sample_q(a.tasks, rng), dtype=torch.float32)
    tar = torch.as_tensor(xyz, dtype=torch.float32)
    env = TorchReachEnv(robot, pool.P, 0, 1, ReachConfig(), seed=0, bank_size=10)
    q = mean_action(pool.torch_actor(0).float(), env, starts, tar)
    d = (env._fk(q) - tar).norm(dim=1).numpy()
    fail = d > 0.005
    u = ((q - (env.lo + env.hi) / 2) / ((env.hi - env.lo) / 2)).numpy()
    near = np.abs(u) > 0.98
    med = 1e3 * np.median(d)
    print(f"{a.pool}: {a.tasks} tasks, success {1 - fail.mean():.4f}, median {med:.2f} mm")
    print(
        f"a joint within 2% of a limit: {near.any(1).mean():.4f} of all tasks, "
        f"{near[fail].any(1).mean() if fail.any() else 0:.4f} of failed ones"
    )
    r = np.linalg.norm(xyz, axis=1)
    theta = np.arccos(np.clip(xyz[:, 2] / r, -1, 1))
    print("| target region | tasks | success |")
    print("|---|---|---|")
    for name, v, edges in (
        ("theta (rad)", theta, [0, 0.5, 1.0, 1.5, 2.0, 3.2]),
        ("r (m)", r, [0, 0.3, 0.5, 0.7, 0.9, 2.0]),
    ):
        for x0, x1 in zip(edges[:-1], edges[1:], strict=True):
            m = (v >= x0) & (v < x1)
            if m.any():
                print(f"| {name} {x0}-{x1} | {m.sum()} | {1 - fail[m].mean():.3f} |")


if __name__ == "__main__":
    main()
