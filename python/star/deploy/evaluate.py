"""Evaluation of a weight pool in full MuJoCo physics (used by `star eval`).

One partition's actor on the targets the selector sends it (its sector, less the inner band
where it has an inner actor; an inner actor on that band), or the whole
task space: targets drawn from uniform joint configurations, the weight selector
(pool.select) picking each task's actor. The tasks, the actors' arithmetic (fp32 or
int16) and what is reported are star.learning.physics's: training accepts a partition
by the same check, and each task is the episode loop the runtime runs
(star.learning.episode.run_episode); the whole-space actors are a DeployedPool's.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from star.deploy.deployed import DeployedPool
from star.learning.physics import check_eval_size, evaluate_actor, run_tasks
from star.pool import WeightPool

if TYPE_CHECKING:
    from star.kinematics.robots import Robot


def evaluate_pool(
    pool: WeightPool,
    robot: Robot,
    partition: int | None = None,
    n_targets: int = 2000,
    max_inferences: int = 15,
    tau: float = 0.005,
    seed: int = 2024,
    settle_seconds: float = 3.0,
    precision: str = "fp32",
) -> dict[str, Any]:
    """Evaluate one partition's actor of `pool` (on its sector, or beyond the inner band
    where the sector has an inner actor; a key P + i: partition i's inner actor, on its
    inner band), or (partition None) the whole task space, with the actors deployed at
    `precision` ("fp32" or "int16").

    The whole-space evaluation draws targets from uniform joint configurations
    and lets the weight selector (pool.select) pick each task's actor; it needs
    a complete pool; its actors are the DeployedPool's.
    """
    deployed = DeployedPool(pool, precision, robot)
    check_eval_size(n_targets, robot.dof)
    head = {
        "robot": robot.name,
        "pool": str(pool.path),
        "K": pool.K,
        "trainer": pool.meta.get("trainer"),
    }
    if partition is not None:
        band = pool.info(partition)["r_xy_max_m"] if partition >= pool.P else None
        # a sector with an inner actor: its own actor serves the targets beyond that band
        outer = None if band is not None else pool.inner_radii().get(partition)
        return {
            **head,
            **evaluate_actor(
                robot,
                pool.actor(partition),
                pool.P,
                partition % pool.P,
                n_targets,
                max_inferences,
                tau,
                seed,
                settle_seconds,
                precision,
                r_xy_max=band,
                r_xy_min=outer,
            ),
            **({"inner_actor_of": partition - pool.P} if band is not None else {}),
            **({"r_xy_min_m": outer} if outer is not None else {}),
        }
    if not pool.is_complete():
        raise ValueError(
            f"pool {pool.path} has {len(pool.finished())} of {pool.P} partitions; "
            "evaluate one with --partition I or finish training"
        )
    rng = np.random.default_rng([seed, 98])
    tar, _ = robot.sample_reachable(n_targets, rng)  # above the pool's floor, if it has one
    part = np.asarray(pool.select(tar))
    starts = robot.sample_q(n_targets, rng)
    acts = [deployed.policy(int(k)) for k in part]
    res = run_tasks(robot, tar, starts, acts, max_inferences, tau, settle_seconds)
    return {**head, "P": pool.P, "partition": None, "seed": seed, "precision": precision, **res}


__all__ = ["evaluate_pool"]
