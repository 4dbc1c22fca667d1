"""An actor's success in full MuJoCo physics: the check by which training accepts a
partition (star.learning.search) and on which star.deploy.evaluate (`star eval`)
measures a pool.

A task: the arm starts at a joint configuration drawn uniformly inside the
limits (the whole workspace, at rest), the target is a reachable point drawn
with star.kinematics.task_space.sample_targets (from one partition; star.deploy.evaluate
draws from the whole task space with the weight selector picking the partition).
Inference k feeds the Eq. (2) observation to the actor (`policy`: float, or int16 on
the fixed-point core), the PD servo settles on the clipped output (Robot.settle), and
the task succeeds as soon as the flange is within tau of the target: the episode loop
star.learning.episode.run_episode, the one the runtime runs. At most `max_inferences`
per task (15 by default), the first always run; "one-shot" success counts tasks done
after the first.

Reported (`run_tasks`): success rates (one-shot and within max_inferences), median and
95th-percentile final distance (after the last inference performed), the
median one-shot distance, mean inferences, and mean simulated seconds per task.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from star import _core
from star.hardware.quantize import quantize
from star.hardware.sizing import PRECISIONS, check_precision
from star.kinematics.task_space import sample_targets
from star.layers import Layers
from star.learning.envs import calibration_observations, check_task_settings, observation
from star.learning.episode import Act, run_episode
from star.pool import layers_forward

if TYPE_CHECKING:
    from star.kinematics.robots import Robot

#: obs (1, n + 7) -> joint targets (1, n) rad: an actor as the host runs it (`policy`)
Policy = Callable[[np.ndarray], np.ndarray]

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


def core_network(
    layers: Layers, precision: str, calib: np.ndarray | None = None, tag: str = ""
) -> Any:
    """The actor as star._core runs it: an Fp32Network (float32), or ("int16") the actor
    quantised on the observations `calib` (N, n + 7) by star.hardware.quantize, as an
    Int16Network. tag names it in the core's reports."""
    check_precision(precision)
    if precision == "fp32":
        return _core.Fp32Network(layers, tag)
    if calib is None:
        raise ValueError("an int16 network needs calibration observations (calib)")
    return quantize(layers, calib).to_core(tag)


def policy(robot: Robot, layers: Layers, precision: str) -> Policy:
    """obs (1, n + 7) -> joint targets (1, n) rad: the float actor ("fp32", float64
    reference arithmetic), or ("int16") the actor quantised on the runtime's calibration
    observations and run by star._core's fixed-point core, as it is deployed."""
    check_precision(precision)
    if precision == "fp32":
        return lambda obs: layers_forward(layers, obs)
    net = core_network(layers, "int16", calibration_observations(robot))
    return lambda obs: np.asarray(net.forward(obs.astype(np.float32)), dtype=np.float64)


def evaluate_actor(
    robot: Robot,
    layers: Layers,
    P: int,
    partition: int,
    n_targets: int = 2000,
    max_inferences: int = 15,
    tau: float = 0.005,
    seed: int = 2024,
    settle_seconds: float = 3.0,
    precision: str = "fp32",
    r_xy_max: float | None = None,
    r_xy_min: float | None = None,
) -> dict[str, Any]:
    """Success and distances of one partition's actor on n_targets physics tasks (metres);
    with r_xy_max (m), on the partition's inner band only; with r_xy_min (m), on the rest."""
    check_eval_size(n_targets, robot.dof)
    act = policy(robot, layers, precision)
    rng = np.random.default_rng([seed, 99])
    tar, _ = sample_targets(robot, P, partition, n_targets, rng, r_xy_max, r_xy_min)
    starts = robot.sample_q(n_targets, rng)
    res = run_tasks(robot, tar, starts, [act] * n_targets, max_inferences, tau, settle_seconds)
    return {"P": P, "partition": partition, "seed": seed, "precision": precision, **res}


def host_act(pol: Policy) -> Act:
    """A policy on Eq. (2) observations as run_episode's act (q, p, target -> command)."""
    return lambda q, p, tar: pol(observation(q[None], p[None], tar[None]))[0]


def run_tasks(
    robot: Robot,
    tar: np.ndarray,
    starts: np.ndarray,
    policies: list[Policy],
    max_inferences: int,
    tau: float,
    settle_seconds: float,
) -> dict[str, Any]:
    """Run each task (start q, target, policy: obs -> joint targets) in MuJoCo physics
    (star.learning.episode.run_episode, the first inference always run); aggregate the
    results."""
    if max_inferences < 1:
        raise ValueError(f"max_inferences must be >= 1, got {max_inferences}")
    check_task_settings(tau, settle_seconds)
    n = len(tar)
    one_shot, final, sim_s = np.zeros(n), np.zeros(n), np.zeros(n)
    n_inf = np.zeros(n, dtype=np.int64)
    t0 = time.monotonic()
    data = None
    for j in range(n):
        data = robot.new_data(starts[j], reuse=data)
        ep = run_episode(
            robot,
            data,
            tar[j],
            host_act(policies[j]),
            max_inferences,
            tau,
            settle_seconds,
            infer_first=True,
        )
        one_shot[j], final[j] = ep.distances[0], ep.final_distance
        n_inf[j], sim_s[j] = ep.inferences, ep.sim_seconds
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
    "Policy",
    "check_eval_size",
    "core_network",
    "evaluate_actor",
    "host_act",
    "policy",
    "run_tasks",
]
