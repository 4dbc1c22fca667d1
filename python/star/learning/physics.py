"""An actor's success in full MuJoCo physics: the check by which training accepts a
partition (star.learning.search) and on which star.deploy.evaluate (`star eval`)
measures a pool.

A task: the arm starts at a joint configuration drawn uniformly inside the
limits (the whole workspace, at rest), the target is a reachable point drawn
with star.kinematics.task_space.sample_targets (from one partition; star.deploy.evaluate
draws from the whole task space with the weight selector picking the partition).
Inference k feeds the Eq. (2) observation to the actor (`policy`: float, or int16 on
the fixed-point core), the PD servo settles on the clipped output (Robot.settle), and
the task succeeds as soon as the flange is within tau of the target. At most
`max_inferences` per task (15 by default); "one-shot" success counts tasks done after
the first.

Reported (`run_tasks`): success rates (one-shot and within max_inferences), median and
95th-percentile final distance (after the last inference performed), the
median one-shot distance, mean inferences, and mean simulated seconds per task.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from star.learning.envs import calibration_observations, check_task_settings, observation
from star.pool import layers_forward

PRECISIONS = ("fp32", "int16")

# Memory an evaluation's per-task arrays may take (bytes): targets, starts and results
# are drawn and kept for every task at once.
MAX_EVAL_BYTES = 1 << 30


def check_eval_size(n_targets: int, dof: int) -> None:
    """ValueError, with the estimate and the limit, if n_targets tasks' arrays (target,
    start joints, the draw's candidates and the results, float64) would not fit in
    MAX_EVAL_BYTES."""
    per_task = 8 * (4 * (3 + dof) + 6)
    if n_targets * per_task > MAX_EVAL_BYTES:
        top = MAX_EVAL_BYTES // per_task
        raise ValueError(
            f"--targets {n_targets}: must be 1 to {top} (about "
            f"{n_targets * per_task / 1e9:.1f} GB of task arrays, over the limit of "
            f"{MAX_EVAL_BYTES / 1e9:.1f} GB); run several evaluations with other --seed values"
        )


def policy(robot: Any, layers: list[tuple[np.ndarray, np.ndarray]], precision: str) -> Any:
    """obs (1, n + 7) -> joint targets (1, n) rad: the float actor ("fp32", float64
    reference arithmetic), or ("int16") the actor quantised on the runtime's calibration
    observations and run by star._core's fixed-point core, as it is deployed."""
    if precision == "fp32":
        return lambda obs: layers_forward(layers, obs)
    if precision == "int16":
        from star.hardware.quantize import quantize

        net = quantize(layers, calibration_observations(robot)).to_core()
        return lambda obs: np.asarray(net.forward(obs.astype(np.float32)), dtype=np.float64)
    raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")


def evaluate_actor(
    robot: Any,
    layers: list[tuple[np.ndarray, np.ndarray]],
    P: int,
    partition: int,
    n_targets: int = 2000,
    max_inferences: int = 15,
    tau: float = 0.005,
    seed: int = 2024,
    settle_seconds: float = 3.0,
    precision: str = "fp32",
    r_xy_max: float | None = None,
) -> dict[str, Any]:
    """Success and distances of one partition's actor on n_targets physics tasks (metres);
    with r_xy_max (m), on the partition's inner band only."""
    from star.kinematics.task_space import sample_targets

    check_eval_size(n_targets, robot.dof)
    act = policy(robot, layers, precision)
    rng = np.random.default_rng([seed, 99])
    tar, _ = sample_targets(robot, P, partition, n_targets, rng, r_xy_max)
    starts = robot.sample_q(n_targets, rng)
    res = run_tasks(robot, tar, starts, [act] * n_targets, max_inferences, tau, settle_seconds)
    return {"P": P, "partition": partition, "seed": seed, "precision": precision, **res}


def run_tasks(
    robot: Any,
    tar: np.ndarray,
    starts: np.ndarray,
    policies: list[Any],
    max_inferences: int,
    tau: float,
    settle_seconds: float,
) -> dict[str, Any]:
    """Run each task (start q, target, policy: obs -> joint targets) in MuJoCo physics;
    aggregate the results."""
    if max_inferences < 1:
        raise ValueError(f"max_inferences must be >= 1, got {max_inferences}")
    check_task_settings(tau, settle_seconds)
    n = len(tar)
    one_shot = np.zeros(n)
    final = np.zeros(n)
    n_inf = np.zeros(n, dtype=np.int64)
    sim_s = np.zeros(n)
    t0 = time.monotonic()
    for j in range(n):
        data = robot.new_data(starts[j])
        act = policies[j]
        for k in range(max_inferences):
            q = np.asarray(data.qpos[: robot.dof], dtype=np.float64)
            p = robot.ee_pos(data)
            obs = observation(q[None], p[None], tar[j][None])
            q_cmd = robot.clip_q(act(obs)[0])
            s = robot.settle(data, q_cmd, max_seconds=settle_seconds)
            sim_s[j] += s if np.isfinite(s) else settle_seconds
            d = float(np.linalg.norm(robot.ee_pos(data) - tar[j]))
            if k == 0:
                one_shot[j] = d
            n_inf[j] = k + 1
            final[j] = d
            if d <= tau:
                break
    return {
        "targets": n,
        "tau_m": tau,
        "max_inferences": max_inferences,
        "success_one_shot": float(np.mean(one_shot <= tau)),
        "success": float(np.mean(final <= tau)),
        "median_distance_m": float(np.median(final)),
        "p95_distance_m": float(np.percentile(final, 95)),
        "median_one_shot_distance_m": float(np.median(one_shot)),
        "mean_inferences": float(n_inf.mean()),
        "mean_sim_seconds_per_task": float(sim_s.mean()),
        "wall_seconds": time.monotonic() - t0,
        "physics": "mujoco",
    }


__all__ = [
    "MAX_EVAL_BYTES",
    "PRECISIONS",
    "check_eval_size",
    "evaluate_actor",
    "policy",
    "run_tasks",
]
