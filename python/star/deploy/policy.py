"""A weight pool deployed from Python: target position (m) -> joint angles (rad).

    import star
    pol = star.PoolPolicy.load("panda-32KiB-fp32-ppo-P128")      # a name or a folder
    q = pol.predict([0.4, 0.2, 0.5])                             # (7,) rad, one inference
    q, d, n = pol.reach([0.4, 0.2, 0.5])                         # closed loop, kinematic

The input of every actor is the paper's Eq. (2) state [q_cur, p_cur, p_tar, d]
(star.learning.envs.observation); `predict` builds it from the current joints (default:
the robot's home pose), picks the target's actor (the weight selector,
WeightPool.select: its partition's, or that partition's inner actor), runs it at
fp32 (float64 reference arithmetic) or int16 (quantised, star._core's fixed-point
core, as deployed) and clips the result to the joint limits. No physics:
star.deploy.runtime.Controller runs the same actors with the PD servo in MuJoCo and the
accelerator's accounting.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

import numpy as np

from star.kinematics.task_space import SphericalBounds, fit_task_space
from star.pool import WeightPool


def load_pool(name_or_dir: str | os.PathLike) -> WeightPool:
    """A weight pool by shipped name (`star pools`) or folder, checked against its robot."""
    from star.catalog import resolve_pool

    return WeightPool.load(resolve_pool(name_or_dir))


class PoolPolicy:
    """STAR's inference for one pool: one actor per target, chosen by the selector."""

    def __init__(self, pool: WeightPool, precision: str = "fp32") -> None:
        if precision not in ("fp32", "int16"):
            raise ValueError(f"precision must be 'fp32' or 'int16', got {precision!r}")
        self.pool, self.precision = pool, precision
        self.robot = pool.robot()
        #: the task space the pool was trained for (shell and floor): predict and reach
        #: refuse a target outside it (UnreachableTargetError), in_task_space tells first
        ts = pool.meta.get("task_space")
        self.bounds = SphericalBounds.from_dict(ts) if ts else fit_task_space(self.robot)
        self._nets: dict[int, Callable[[np.ndarray], np.ndarray]] = {}

    @classmethod
    def load(cls, name_or_dir: str | os.PathLike, precision: str = "fp32") -> PoolPolicy:
        return cls(load_pool(name_or_dir), precision)

    def _net(self, key: int) -> Callable[[np.ndarray], np.ndarray]:
        from star.deploy.runtime import MissingPartitionError
        from star.learning.physics import policy

        if key not in self._nets:
            i = key % self.pool.P
            if str(i) not in self.pool.meta["partitions"]:
                raise MissingPartitionError(
                    f"partition {i} of {self.pool.P} is not trained in pool {self.pool.path}"
                )
            self._nets[key] = policy(self.robot, self.pool.actor(key), self.precision)
        return self._nets[key]

    def _targets(self, xyz: Any) -> tuple[np.ndarray, bool]:
        from star.learning.envs import check_targets

        a = check_targets(xyz)
        self.bounds.check(a)
        return np.atleast_2d(a), a.ndim == 1

    def in_task_space(self, xyz: Any) -> np.ndarray | bool:
        """Whether each target (m) lies in the pool's task space (inside the fitted shell
        and on or above its floor), where predict and reach answer."""
        from star.learning.envs import check_targets

        a = check_targets(xyz)
        inside = self.bounds.contains(a)
        return bool(inside[0]) if a.ndim == 1 else inside

    def predict(self, xyz: Any, q_cur: Any = None) -> np.ndarray:
        """Joint angles (rad, within the limits) for target(s) xyz (m): (3,) -> (dof,),
        (N, 3) -> (N, dof). q_cur: the current joints ((dof,) or (N, dof); default the
        home pose); actors trained on p_tar alone ignore it."""
        from star.learning.envs import check_start_q, observation

        tar, single = self._targets(xyz)
        n, dof = len(tar), self.robot.dof
        q0 = self.robot.q_home if q_cur is None else check_start_q(self.robot, q_cur, "q_cur")
        q0 = np.broadcast_to(q0, (n, dof)).astype(np.float64)
        obs = observation(q0, self.robot.fk(q0), tar)
        part = np.atleast_1d(self.pool.select(tar))
        out = np.empty((n, dof))
        for i in np.unique(part):
            rows = part == i
            out[rows] = self._net(int(i))(obs[rows])
        if not np.isfinite(out).all():  # never a NaN joint angle, clipped or not
            raise ValueError("the actor's output is not finite for these targets and joints")
        out = self.robot.clip_q(out)
        return out[0] if single else out

    def reach(
        self, xyz: Any, q_cur: Any = None, max_inferences: int = 15, tau: float = 0.005
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The runtime's closed loop, kinematically: infer, move (FK), infer again from
        there while farther than tau (m), at most max_inferences times. Returns the final
        joints (rad), distances (m) and inferences used (one row per target)."""
        from star.learning.envs import check_task_settings

        tar, single = self._targets(xyz)
        if isinstance(max_inferences, bool) or not isinstance(max_inferences, (int, np.integer)):
            raise ValueError(f"max_inferences must be an integer >= 1, got {max_inferences!r}")
        if max_inferences < 1:
            raise ValueError(f"max_inferences must be >= 1, got {max_inferences}")
        check_task_settings(tau)
        q = self.predict(tar, q_cur)
        d = np.linalg.norm(self.robot.fk(q) - tar, axis=1)
        used = np.ones(len(tar), dtype=np.int64)
        for _ in range(max_inferences - 1):
            again = d > tau
            if not again.any():
                break
            q[again] = self.predict(tar[again], q[again])
            d[again] = np.linalg.norm(self.robot.fk(q[again]) - tar[again], axis=1)
            used[again] += 1
        return (q[0], d[0], used[0]) if single else (q, d, used)


__all__ = ["PoolPolicy", "load_pool"]
