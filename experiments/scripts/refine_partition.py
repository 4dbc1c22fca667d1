"""Fine-tune one stored partition of a pool by PPO from its own actor, keep it if better.

    python experiments/scripts/refine_partition.py --pool models/pools/drv90l-8KiB-fp32-ppo-P512 \
        --partition 0 --seconds 2400 --eval-targets 4000

`star train --retrain I` trains a partition afresh (a seed from scratch, a turned sector
from its neighbours); this goes on from the stored actor instead, with the fine-tune
settings of a transfer run (star.learning.jobs.transfer_partition: exploration std e^-5.5,
keep-best on the held-out check) and no stop below 1.0. The new actor is measured in
MuJoCo physics on --eval-targets tasks, and so is the stored one, on the same tasks; the
pool keeps the better (the stored record moves under `replaced`), and pool.json records
the command under `later_commands`. Used on the DRV90L P = 512 seed (docs/training.md).
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from dataclasses import replace

import torch

from star.files import folder_lock
from star.kinematics.robots import load_robot
from star.learning.envs import ReachConfig
from star.learning.jobs import WARM_LOG_STD, ppo_env
from star.learning.physics import evaluate_actor
from star.learning.ppo import PPOConfig, train_ppo
from star.learning.spec import TrainSpec
from star.pool import WeightPool


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pool", required=True)
    ap.add_argument("--partition", type=int, required=True)
    ap.add_argument("--seconds", type=float, default=2400.0)
    ap.add_argument("--eval-targets", type=int, default=4000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    torch.set_num_threads(1)
    pool = WeightPool.load(args.pool)
    robot = load_robot(pool.robot_name)
    i = args.partition
    cfg = pool.meta["train_config"]
    spec = TrainSpec(
        robot=robot.name,
        K=pool.K,
        seed=args.seed,
        reach=ReachConfig(**cfg["reach"]),
        ppo=PPOConfig.from_dict(cfg["ppo"]),
        bank_size=cfg.get("bank_size", 200_000),
        arm_families=cfg.get("arm_families", True),
    )
    ppo = replace(
        spec.ppo,
        init_log_std=WARM_LOG_STD,
        max_seconds=args.seconds,
        stop_success=1.0,
        keep_best=True,
    )
    env = ppo_env(spec, robot, pool.P, i)
    stored = pool.actor(i)
    t0 = time.monotonic()
    res = train_ppo(
        env,
        pool.K,
        ppo,
        seed=args.seed,
        run_dir=str(pool.path / "train" / f"partition_{i:04d}" / "refine" / "ppo"),
        init_actor=lambda actor: actor.import_layers(stored),
        progress=f"partition {i}, PPO refine:",
    )
    secs = time.monotonic() - t0

    def physics(layers):
        return evaluate_actor(
            robot,
            layers,
            pool.P,
            i,
            n_targets=args.eval_targets,
            tau=spec.reach.tau,
            seed=args.seed + 1,
        )

    new, old = physics(res.layers), physics(stored)
    print(
        f"partition {i}: refined {new['success']:.4f} vs stored {old['success']:.4f} "
        f"(physics, {args.eval_targets} tasks), {secs:.0f} s",
        file=sys.stderr,
    )
    cmd = "python " + shlex.join(["experiments/scripts/refine_partition.py", *sys.argv[1:]])
    with folder_lock(pool.path):
        pool = WeightPool.load(args.pool)
        pool.meta.setdefault("later_commands", []).append(cmd)
        info = {k: v for k, v in pool.info(i).items() if k not in ("file", "sha256")}
        info.pop("candidates", None)
        if new["success"] > old["success"]:
            pool.write_partition(
                i,
                res.layers,
                train_seconds=secs,
                success_rate=new["success"],
                success_one_shot=new["success_one_shot"],
                median_distance_m=new["median_distance_m"],
                p95_distance_m=new["p95_distance_m"],
                eval_targets=args.eval_targets,
                trainer="refined ppo",
                ppo_iterations=res.iterations,
                ppo_kinematic_success=res.success,
                stored_success_same_tasks=old["success"],
                replaced=info,
            )
        else:
            pool.save_meta()
            print("kept the stored actor", file=sys.stderr)


if __name__ == "__main__":
    main()
