"""A weight pool deployed from Python: target position (m) -> joint angles (rad).

    import star
    pol = star.PoolPolicy.load("panda-32KiB-fp32-ppo-P128")      # a name or a folder
    q = pol.predict([0.4, 0.2, 0.5])                             # (7,) rad, one inference
    q, d, n = pol.reach([0.4, 0.2, 0.5])                         # closed loop, kinematic

The input of every actor is the paper's Eq. (2) state [q_cur, p_cur, p_tar, d]
(star.learning.envs.observation); `predict` builds it from the current joints (default:
the robot's home pose), picks the target's actor (star.deploy.deployed.DeployedPool: the
weight selector, its partition's actor or that partition's inner actor), runs it at
fp32 (float64 reference arithmetic) or int16 (quantised, star._core's fixed-point
core, as deployed) and clips the result to the joint limits. No physics:
star.deploy.runtime.Controller runs the same actors with the PD servo in MuJoCo and the
accelerator's accounting.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from star.catalog import resolve_pool
from star.deploy.deployed import DeployedPool
from star.kinematics.task_space import SphericalBounds, fit_task_space
from star.learning.envs import check_start_q, check_targets, check_task_settings, observation
from star.learning.episode import rollout
from star.pool import WeightPool


def load_pool(name_or_dir: str | os.PathLike) -> WeightPool:
    """A weight pool by shipped name (`star pools`) or folder, checked against its robot."""
    return WeightPool.load(resolve_pool(name_or_dir))


class PoolPolicy:
    """STAR's inference for one pool: one actor per target, chosen by the selector
    (star.deploy.deployed.DeployedPool, which builds and keeps each actor)."""

    def __init__(self, pool: WeightPool, precision: str = "fp32") -> None:
        self.deployed = DeployedPool(pool, precision)
        self.pool, self.precision, self.robot = pool, precision, self.deployed.robot
        #: the task space the pool was trained for (shell and floor): predict and reach
        #: refuse a target outside it (UnreachableTargetError), in_task_space tells first
        ts = pool.meta.get("task_space")
        self.bounds = SphericalBounds.from_dict(ts) if ts else fit_task_space(self.robot)

    @classmethod
    def load(cls, name_or_dir: str | os.PathLike, precision: str = "fp32") -> PoolPolicy:
        return cls(load_pool(name_or_dir), precision)

    def _targets(self, xyz: Any) -> tuple[np.ndarray, bool]:
        a = check_targets(xyz)
        self.bounds.check(a)
        return np.atleast_2d(a), a.ndim == 1

    def _starts(self, q_cur: Any, n: int) -> np.ndarray:
        """(n, dof) float64 start joints (rad): q_cur broadcast, default the home pose."""
        q0 = self.robot.q_home if q_cur is None else check_start_q(self.robot, q_cur, "q_cur")
        return np.broadcast_to(q0, (n, self.robot.dof)).astype(np.float64)

    def in_task_space(self, xyz: Any) -> np.ndarray | bool:
        """Whether each target (m) lies in the pool's task space (inside the fitted shell
        and on or above its floor), where predict and reach answer."""
        a = check_targets(xyz)
        inside = self.bounds.contains(a)
        return bool(inside[0]) if a.ndim == 1 else inside

    def predict(self, xyz: Any, q_cur: Any = None) -> np.ndarray:
        """Joint angles (rad, within the limits) for target(s) xyz (m): (3,) -> (dof,),
        (N, 3) -> (N, dof). q_cur: the current joints ((dof,) or (N, dof); default the
        home pose); actors trained on p_tar alone ignore it."""
        tar, single = self._targets(xyz)
        q0 = self._starts(q_cur, len(tar))
        obs = observation(q0, self.robot.fk(q0), tar)
        part = np.atleast_1d(self.pool.select(tar))
        out = np.empty((len(tar), self.robot.dof))
        for i in np.unique(part):
            rows = part == i
            out[rows] = self.deployed.policy(int(i))(obs[rows])
        if not np.isfinite(out).all():  # never a NaN joint angle, clipped or not
            raise ValueError("the actor's output is not finite for these targets and joints")
        out = self.robot.clip_q(out)
        return out[0] if single else out

    def reach(
        self, xyz: Any, q_cur: Any = None, max_inferences: int = 15, tau: float = 0.005
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The runtime's closed loop, kinematically (star.learning.episode.rollout): infer,
        move (FK), infer again from there while farther than tau (m), at most
        max_inferences times, the first always. Returns the final joints (rad), distances
        (m) and inferences used (one row per target)."""
        tar, single = self._targets(xyz)
        if isinstance(max_inferences, bool) or not isinstance(max_inferences, (int, np.integer)):
            raise ValueError(f"max_inferences must be an integer >= 1, got {max_inferences!r}")
        if max_inferences < 1:
            raise ValueError(f"max_inferences must be >= 1, got {max_inferences}")
        check_task_settings(tau)
        q, d, used = rollout(
            lambda q, p, t: self.predict(t, q),
            self.robot.fk,
            self._starts(q_cur, len(tar)),
            tar,
            max_inferences,
            tau,
            infer_first=True,
        )
        return (q[0], d[0], used[0]) if single else (q, d, used)


__all__ = ["PoolPolicy", "load_pool"]
