"""Batched FK throughput of star.kinematics.robots (configurations per second), as a Markdown table.

For both robots: ``Robot.fk`` on torch float32 / float64 batches and on NumPy float64
batches (the NumPy path runs the same torch kernel), at each batch size, with
``torch.set_num_threads(threads)``; plus MuJoCo's own ``mj_kinematics`` in a Python loop
(one configuration per call) for comparison. Each cell is the best and the median of
``--repeats`` timed calls (wall clock), after one warm-up call.

    python bench/bench_fk.py [--threads 2] [--batches 10000 100000]
"""

from __future__ import annotations

import argparse
import functools
import os
import platform
import time

import mujoco
import numpy as np
import torch

from star.kinematics.robots import ROBOT_NAMES, load_robot


def _time(fn, repeats: int) -> np.ndarray:
    fn()
    out = np.empty(repeats)
    for i in range(repeats):
        t0 = time.perf_counter()
        fn()
        out[i] = time.perf_counter() - t0
    return out


def _mj_loop_rate(robot, n: int, repeats: int) -> np.ndarray:
    q = robot.sample_q(n, np.random.default_rng(1))
    data = mujoco.MjData(robot.model)
    model = robot.model

    def run() -> None:
        for qi in q:
            data.qpos[:] = qi
            mujoco.mj_kinematics(model, data)

    return n / _time(run, repeats)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--batches", type=int, nargs="+", default=[10_000, 100_000])
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--mj-configs", type=int, default=20_000)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    print(
        f"torch {torch.__version__}, mujoco {mujoco.__version__}, threads={args.threads}, "
        f"{platform.processor() or platform.machine()}, load average before: "
        f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}\n"
    )
    print("| robot | method | batch | best (M configs/s) | median (M configs/s) |")
    print("|---|---|---:|---:|---:|")
    for name in ROBOT_NAMES:
        robot = load_robot(name)
        rng = np.random.default_rng(0)
        for n in args.batches:
            q64 = robot.sample_q(n, rng)
            cases = [
                ("fk torch float32", torch.as_tensor(q64, dtype=torch.float32)),
                ("fk torch float64", torch.as_tensor(q64, dtype=torch.float64)),
                ("fk numpy float64", q64),
            ]
            for label, q in cases:
                # q does not require grad, so no autograd graph is recorded.
                call = functools.partial(robot.fk, q)
                rate = n / _time(call, args.repeats)
                print(
                    f"| {name} | {label} | {n} | {rate.max() / 1e6:.2f} | "
                    f"{np.median(rate) / 1e6:.2f} |"
                )
        rate = _mj_loop_rate(robot, args.mj_configs, max(3, args.repeats // 5))
        print(
            f"| {name} | mj_kinematics loop (1 thread) | 1 | {rate.max() / 1e6:.3f} | "
            f"{np.median(rate) / 1e6:.3f} |"
        )
    print(f"\nload average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
