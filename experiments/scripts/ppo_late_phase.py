"""Late-phase PPO variants: one `star train` default run to a base iteration, then each
variant continued from that run's checkpoint to the same final iteration.

    python experiments/scripts/ppo_late_phase.py --robot drv90l --P 512 --budget 8KiB \
        --base 5000 --to 7000 --variant C '{}' --variant P2 '{"hard_task_power": 2}' --run runs/late

Every variant starts from the same weights, optimiser state and random state, so their
differences at --to are the changes' alone (a run with no change reproduces the default
run's log row for row). Each returned actor (star train's: the best weight average on the
held-out check) is then measured on 20,000 kinematic one-shot tasks (targets uniform over
partition 0, starts uniform in the limits, seed 7). Resumable: RUN/base and RUN/<name>
hold each run's checkpoint and log; a finished run is only measured again.
Seed 0, one torch thread, partition 0, fp32 sizing.
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

import numpy as np
import torch

from star.hardware.sizing import max_hidden_width, parse_budget
from star.kinematics.robots import Robot, load_robot
from star.kinematics.task_space import sample_targets
from star.learning.actor import one_shot_check
from star.learning.envs import TorchReachEnv
from star.learning.ppo import PPOResult, train_ppo
from star.learning.spec import default_ppo_config, default_reach_config


def run(
    robot: Robot, P: int, K: int, run_dir: Path, iterations: int, over: dict
) -> tuple[PPOResult, TorchReachEnv]:
    cfg = default_ppo_config().updated(
        {
            "max_iterations": iterations,
            "max_seconds": 1e9,
            "stop_success": None,  # every variant runs to the same iteration
            **over,
        }
    )
    env = TorchReachEnv(
        robot, P, 0, cfg.num_envs, default_reach_config(0.005), seed=0, group=cfg.group_size
    )
    return train_ppo(env, K, cfg, seed=0, run_dir=run_dir, progress=True), env


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="drv90l")
    ap.add_argument("--P", type=int, default=512)
    ap.add_argument("--budget", default="8KiB")
    ap.add_argument("--base", type=int, default=5000, help="iterations of the shared run")
    ap.add_argument("--to", type=int, default=7000, help="final iteration of every variant")
    ap.add_argument(
        "--variant",
        nargs=2,
        action="append",
        metavar=("NAME", "JSON"),
        default=[],
        help="PPOConfig record keys (pool.json's train_config.ppo) to change after the "
        "base iteration, as JSON",
    )
    ap.add_argument("--run", default="runs/late")
    a = ap.parse_args()
    torch.set_num_threads(1)
    robot = load_robot(a.robot)
    K = max_hidden_width(parse_budget(a.budget), robot.dof, "fp32")
    root = Path(a.run)
    run(robot, a.P, K, root / "base", a.base, {})
    rng = np.random.default_rng(7)
    xyz, _ = sample_targets(robot, a.P, 0, 20000, rng)
    starts = torch.as_tensor(robot.sample_q(20000, rng), dtype=torch.float32)
    tar = torch.as_tensor(xyz, dtype=torch.float32)
    rows = []
    for name, over_json in a.variant:
        d = root / name
        if not (d / "checkpoint.pt").is_file():
            d.mkdir(parents=True, exist_ok=True)
            for f in ("checkpoint.pt", "log.csv"):
                shutil.copy2(root / "base" / f, d / f)
        res, env = run(robot, a.P, K, d, a.to, json.loads(over_json))
        dist = one_shot_check(res.actor, env, starts, tar)
        rows.append(
            (
                name,
                over_json,
                res.iterations,
                res.success,
                float((dist <= 0.005).float().mean()),
                1000 * float(dist.median()),
            )
        )
    print(f"\n{a.robot}, P = {a.P}, K = {K}: base {a.base} iterations, variants to {a.to}\n")
    print("| variant | change | iterations | held-out check | 20k kinematic | median mm |")
    print("|---|---|---|---|---|---|")
    for name, over_json, its, held, kin, med in rows:
        print(f"| {name} | `{over_json}` | {its} | {held:.4f} | {kin:.4f} | {med:.2f} |")


if __name__ == "__main__":
    main()
