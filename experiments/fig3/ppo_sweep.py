"""Fig. 3, the PPO line: whole-task-space actors trained by the paper's PPO, by `star train`.

For each set-up and width K: `star train --partitions 1 --trainer ppo --hidden K` (one
partition is the whole task space, no floor) for at most --seconds of PPO, which also
measures the actor on --eval-targets held-out tasks in MuJoCo physics. The record keeps
the one-shot success (one inference, as the FK line measures it), the success within
15 inferences, the training seconds and the exact command. The dual arm has no PPO
environment (one network, two targets), so its line is the FK one only.

Resumable (a finished pool is read, not retrained). Usage, about 40 minutes of one core:

    python experiments/fig3/ppo_sweep.py --out models/fig3/ppo_sweep.json
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
from pathlib import Path

from star.hardware.sizing import actor_bytes

SETUPS = {"drv90l-5dof": 5, "drv90l": 6, "panda": 7}


def command(setup: str, K: int, seconds: float, eval_targets: int, pool: Path) -> list[str]:
    return [
        "star", "train", "--robot", setup, "--no-floor", "--budget", "4MiB",
        "--partitions", "1", "--trainer", "ppo", "--hidden", str(K), "--seed", "0",
        "--max-seconds", str(seconds), "--eval-targets", str(eval_targets), "--threads", "1",
        "--rho", "0.95", "--out", str(pool),
    ]  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="JSON file (resumable)")
    ap.add_argument("--pools", default="experiments/fig3/ppo", help="folder of the pools")
    ap.add_argument("--setups", nargs="+", default=list(SETUPS), choices=list(SETUPS))
    ap.add_argument("--widths", nargs="+", type=int, default=[64, 256])
    ap.add_argument("--seconds", type=float, default=300.0)
    ap.add_argument("--eval-targets", type=int, default=1000)
    args = ap.parse_args()
    out = Path(args.out)
    doc = {"command": "python " + shlex.join(sys.argv), "points": []}
    for setup in args.setups:
        for K in args.widths:
            pool = Path(args.pools) / f"{setup}-K{K}"
            cmd = command(setup, K, args.seconds, args.eval_targets, pool)
            if (
                not (pool / "pool.json").is_file()
                or not json.loads((pool / "pool.json").read_text())["partitions"]
            ):
                star = [sys.executable, "-m", "star", *cmd[1:]]
                subprocess.run(star, check=True)
            part = json.loads((pool / "pool.json").read_text())["partitions"]["0"]
            rec = {
                "setup": setup,
                "dof": SETUPS[setup],
                "trainer": "ppo",
                "K": K,
                "bytes_fp32": actor_bytes(SETUPS[setup], K, "fp32"),
                "success": part["success_one_shot"],
                "success_15_inferences": part["success_rate"],
                "median_distance_mm": 1000 * part["median_distance_m"],
                "train_seconds": part["train_seconds"],
                "eval_tasks": args.eval_targets,
                "measured": "MuJoCo physics",
                "pool_command": shlex.join(cmd),
            }
            doc["points"].append(rec)
            tmp = out.with_name(f".{out.name}.tmp")
            tmp.parent.mkdir(parents=True, exist_ok=True)
            tmp.write_text(json.dumps(doc, indent=1) + "\n")
            os.replace(tmp, out)
            print(f"{setup:12s} K {K:4d} one-shot {rec['success']:.3f}", flush=True)


if __name__ == "__main__":
    main()
