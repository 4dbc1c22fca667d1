"""How far a unit of each joint's normalised action moves the end effector, per pool.

    python experiments/scripts/joint_sensitivity.py [POOL ...]

For partition 0 of each pool: star.learning.actor.joint_sensitivity of its actor (the median over
2,000 targets of the partition, starts uniform in the joint limits, seed 0) in metres per
unit of normalised action (a joint's half range), and each joint's ratio to the most
sensitive one. This is what PPOConfig.std_joint_ratio shapes the exploration std by
(docs/training.md, third round).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from star.kinematics.robots import load_robot
from star.kinematics.task_space import sample_targets
from star.learning.actor import joint_sensitivity
from star.learning.envs import ReachConfig, TorchReachEnv
from star.pool import WeightPool

# experiment pools live in the repo, outside the installed package
EXPERIMENT_POOLS = Path(__file__).resolve().parents[1] / "experiments" / "pools"
DEFAULT = ["panda-32KiB-fp32-ppo-v3", "drv90l-8KiB-fp32-ppo-v3"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("pools", nargs="*", help="pool folders (default: the two v3 PPO pools)")
    pools = ap.parse_args().pools or [str(EXPERIMENT_POOLS / p) for p in DEFAULT]
    print("| pool | per-joint sensitivity (m per normalised unit) | ratio to the largest |")
    print("|---|---|---|")
    for path in pools:
        pool = WeightPool.load(path)
        robot = load_robot(pool.robot_name)
        env = TorchReachEnv(robot, pool.P, 0, 1, ReachConfig(), seed=0, bank_size=10)
        rng = np.random.default_rng(0)
        xyz, _ = sample_targets(robot, pool.P, 0, 2000, rng)
        starts = torch.as_tensor(robot.sample_q(2000, rng), dtype=torch.float32)
        actor = pool.torch_actor(0).float()
        s = joint_sensitivity(actor, env, starts, torch.as_tensor(xyz, dtype=torch.float32))
        s = s.numpy()
        cells = " ".join(f"{x:.3f}" for x in s)
        ratios = " ".join(f"{x:.0f}" if x < 1e4 else "inf" for x in s.max() / np.maximum(s, 1e-12))
        print(f"| {path.rstrip('/').split('/')[-1]} | {cells} | {ratios} |")


if __name__ == "__main__":
    main()
