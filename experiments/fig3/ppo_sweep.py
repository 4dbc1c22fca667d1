"""Fig. 3, the PPO line: whole-task-space actors trained by the paper's PPO, by `star train`.

For each set-up and width K: `star train --partitions 1 --trainer ppo --hidden K` (one
partition is the whole task space, no floor) for at most --seconds of PPO, which also
measures the actor on --eval-targets held-out tasks in MuJoCo physics. The record keeps
the one-shot success (one inference, as the FK line measures it), the success within
15 inferences, the training seconds and the exact command. The dual arm has no PPO
environment (one network, two targets), so its line is the FK one only.

Resumable (a finished pool is read, not retrained). Usage, about 40 minutes of one core:

    python experiments/fig3/ppo_sweep.py --out models/fig3/ppo_sweep.json

`--backend ray [--address HEAD:PORT]`: each point's `star train` runs with `--backend ray`
on that cluster (a local instance without --address, started here and shared), as many
points at once as the cluster has CPUs; each `star train` writes its pool here, and the
record of each point is written as it finishes (in the grid's order, as without Ray).
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import time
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


def record(setup: str, K: int, eval_targets: int, pool: Path, cmd: list[str]) -> dict:
    """A point's record, from its finished pool."""
    part = json.loads((pool / "pool.json").read_text())["partitions"]["0"]
    return {
        "setup": setup,
        "dof": SETUPS[setup],
        "trainer": "ppo",
        "K": K,
        "bytes_fp32": actor_bytes(SETUPS[setup], K, "fp32"),
        "success": part["success_one_shot"],
        "success_15_inferences": part["success_rate"],
        "median_distance_mm": 1000 * part["median_distance_m"],
        "train_seconds": part["train_seconds"],
        "eval_tasks": eval_targets,
        "measured": "MuJoCo physics",
        "pool_command": shlex.join(cmd),
    }


def finished(pool: Path) -> bool:
    f = pool / "pool.json"
    return f.is_file() and bool(json.loads(f.read_text())["partitions"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="JSON file (resumable)")
    ap.add_argument("--pools", default="experiments/fig3/ppo", help="folder of the pools")
    ap.add_argument("--setups", nargs="+", default=list(SETUPS), choices=list(SETUPS))
    ap.add_argument("--widths", nargs="+", type=int, default=[64, 256])
    ap.add_argument("--seconds", type=float, default=300.0)
    ap.add_argument("--eval-targets", type=int, default=1000)
    ap.add_argument("--backend", choices=("process", "ray"), default="process")
    ap.add_argument("--address", default=None, help="--backend ray: the cluster's HEAD:PORT")
    args = ap.parse_args()
    if args.address is not None and args.backend != "ray":
        ap.error("--address is for --backend ray")
    out = Path(args.out)
    doc: dict = {"command": "python " + shlex.join(sys.argv), "points": []}
    grid = [(setup, K) for setup in args.setups for K in args.widths]
    pools = {(setup, K): Path(args.pools) / f"{setup}-K{K}" for setup, K in grid}
    cmds = {pt: command(pt[0], pt[1], args.seconds, args.eval_targets, pools[pt]) for pt in grid}
    done: dict[tuple[str, int], dict] = {}

    def store(pt: tuple[str, int]) -> None:
        done[pt] = record(pt[0], pt[1], args.eval_targets, pools[pt], cmds[pt])
        doc["points"] = [done[p] for p in grid if p in done]
        tmp = out.with_name(f".{out.name}.tmp")
        tmp.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(json.dumps(doc, indent=1) + "\n")
        os.replace(tmp, out)
        print(f"{pt[0]:12s} K {pt[1]:4d} one-shot {done[pt]['success']:.3f}", flush=True)

    if args.backend == "ray":
        on_ray(grid, pools, cmds, args.address, store)
        return
    for pt in grid:
        if not finished(pools[pt]):
            star = [sys.executable, "-m", "star", *cmds[pt][1:]]
            subprocess.run(star, check=True)
        store(pt)


def on_ray(grid, pools, cmds, address, store) -> None:
    """Each unfinished point's `star train --backend ray --address A`, as many at once as
    the cluster has CPUs (one each: --threads 1); store each as it finishes."""
    from star.learning.ray_backend import cluster_cpus, ray_init

    ray, started = ray_init(address)
    running: dict[tuple[str, int], subprocess.Popen] = {}
    try:
        address = ray.get_runtime_context().gcs_address
        slots = cluster_cpus(ray)
        waiting = [pt for pt in grid if not finished(pools[pt])]
        for pt in grid:
            if pt not in waiting:
                store(pt)
        failed = []
        while waiting or running:
            while waiting and len(running) < slots:
                pt = waiting.pop(0)
                star = [sys.executable, "-m", "star", *cmds[pt][1:]]
                running[pt] = subprocess.Popen([*star, "--backend", "ray", "--address", address])
            for pt, proc in list(running.items()):
                if proc.poll() is not None:
                    del running[pt]
                    if proc.returncode == 0 and finished(pools[pt]):
                        store(pt)
                    else:
                        failed.append(pt)
            time.sleep(0.5)
    finally:
        for proc in running.values():  # stopped early: end the points still training
            proc.kill()
            proc.wait()
        if started:
            ray.shutdown()
    if failed:
        raise SystemExit(f"failed: {failed}; run the same command again")


if __name__ == "__main__":
    main()
