"""PD position servo in MuJoCo physics (gravity on): settle time and residual ee error.

For each robot: ``--n`` random (start, target) pairs drawn uniformly inside the joint
limits; the arm starts at rest at ``start`` (``Robot.new_data``), ``Robot.settle`` drives
it to ``target`` until every |qvel| < ``--qvel-tol`` rad/s (held for 10 ms) or
``--max-seconds``; the residual is |ee_pos(data) - fk(target)|. Also reported: the first
simulated time at which the ee came within 0.5 mm of fk(target). Prints a Markdown table.

The host's cost: the same settles by ``Robot.settle`` (steps in chunks through
mujoco.rollout) and by ``Robot.settle_by_steps`` (one mj_step and one velocity check per
Python call), back to back per pair, in microseconds of wall time per simulated step;
the two must end in the same state, bit for bit, or the script stops.

    python bench/servo_settle.py [--n 200] [--seed 0]
"""

from __future__ import annotations

import argparse
import math
import time

import mujoco
import numpy as np

from star.kinematics.robots import ROBOT_NAMES, load_robot


def _time_to_within(robot, q_start, q_target, tol_m: float, max_seconds: float) -> float:
    """First simulated time (s) at which the ee is within tol_m of fk(q_target)."""
    data = robot.new_data(q_start)
    data.ctrl[:] = robot.clip_q(q_target)
    goal = robot.fk(q_target)
    site = robot.model.site(robot.ee_site).id
    dt = robot.model.opt.timestep
    for step in range(1, math.ceil(max_seconds / dt) + 1):
        mujoco.mj_step(robot.model, data)
        mujoco.mj_kinematics(robot.model, data)
        if np.linalg.norm(data.site_xpos[site] - goal) < tol_m:
            return step * dt
    return math.inf


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-seconds", type=float, default=3.0)
    ap.add_argument("--qvel-tol", type=float, default=1e-4)
    args = ap.parse_args()

    print(
        f"mujoco {mujoco.__version__}; {args.n} random (start, target) pairs per robot, "
        f"seed {args.seed}, gravity on, qvel_tol {args.qvel_tol} rad/s, "
        f"max {args.max_seconds} s\n"
    )
    print(
        "| robot | dt (s) | settled | settle median (s) | p95 (s) | max (s) | "
        "err median (mm) | p95 (mm) | max (mm) | within 0.5 mm median (s) | p95 (s) | "
        "host us/step: settle | by steps | ratio |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for name in ROBOT_NAMES:
        robot = load_robot(name)
        assert robot.model.opt.gravity[2] < 0
        rng = np.random.default_rng(args.seed)
        pairs = robot.sample_q(2 * args.n, rng).reshape(args.n, 2, robot.dof)
        t_settle = np.empty(args.n)
        err_mm = np.empty(args.n)
        t_within = np.empty(args.n)
        host = np.zeros(2)  # seconds in settle, in settle_by_steps
        steps = 0
        for i, (q_start, q_target) in enumerate(pairs):
            ends = []
            for k, way in enumerate((robot.settle, robot.settle_by_steps)):
                data = robot.new_data(q_start)
                t0 = time.perf_counter()
                s = way(data, q_target, max_seconds=args.max_seconds, qvel_tol=args.qvel_tol)
                host[k] += time.perf_counter() - t0
                ends.append((s, data.qpos.copy(), data.qvel.copy(), data.qacc_warmstart.copy()))
            (s, *state), (s2, *state2) = ends
            if s != s2 or not all(map(np.array_equal, state, state2)):
                raise SystemExit(f"{name}, pair {i}: settle and settle_by_steps differ")
            t_settle[i] = s
            steps += round(min(s, args.max_seconds) / robot.model.opt.timestep)
            err_mm[i] = 1e3 * np.linalg.norm(robot.ee_pos(data) - robot.fk(q_target))
        us = 1e6 * host / steps
        for i, (q_start, q_target) in enumerate(pairs):
            t_within[i] = _time_to_within(robot, q_start, q_target, 0.5e-3, args.max_seconds)
        ok = np.isfinite(t_settle)
        ts = t_settle[ok] if ok.any() else np.array([math.nan])
        print(
            f"| {name} | {robot.model.opt.timestep:g} | {ok.sum()}/{args.n} | "
            f"{np.median(ts):.3f} | {np.percentile(ts, 95):.3f} | {ts.max():.3f} | "
            f"{np.median(err_mm):.2e} | {np.percentile(err_mm, 95):.2e} | {err_mm.max():.2e} | "
            f"{np.median(t_within):.3f} | {np.percentile(t_within, 95):.3f} | "
            f"{us[0]:.2f} | {us[1]:.2f} | {us[1] / us[0]:.2f}x |"
        )


if __name__ == "__main__":
    main()
