"""The alternative to a neural controller: numerical IK on the host CPU.

Damped least squares (Levenberg-Marquardt style) on MuJoCo's positional
Jacobian of the end-effector site (``mj_jacSite``)::

    e  = p_tar - p(q)
    dq = J^T (J J^T + lambda^2 I)^-1 e,   |dq|_inf clipped to max_step
    q <- clip(q + dq, joint limits)

until |e| <= tol or max_iters. Only the position (3 rows) is solved, as
STAR's task is. The solver's working memory is MuJoCo's: the compiled
MjModel (``model.nbuffer``) and one MjData (``data.nbuffer + data.narena``),
reported by :func:`solver_memory_bytes` (model buffer + data buffer + the
arena actually used).

:class:`PinocchioSolver` runs the same iteration with Pinocchio's kinematics
(the optional ``pin`` package, ``pip install "star[bench]"``), which reads the
robot's MJCF itself: the same algorithm on a real robotics library's FK and
Jacobian, for star-bench's IK table.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np

if TYPE_CHECKING:
    from star.kinematics.robots import Robot


@dataclass
class IKResult:
    q: np.ndarray  # (dof,) rad
    success: bool  # |FK(q) - target| <= tau
    distance_m: float
    iterations: int
    seconds: float  # host wall time of the solve


class DLSSolver:
    """Damped-least-squares IK for one robot; reuses one MjData across solves."""

    def __init__(
        self,
        robot: Robot,
        damping: float = 0.05,
        max_step: float = 0.3,
        tol: float = 1e-4,
        max_iters: int = 200,
        tau: float = 0.005,
        restarts: int = 0,
        seed: int = 0,
    ) -> None:
        self.robot = robot
        self.model = robot.model
        self.data = mujoco.MjData(self.model)
        self.damping, self.max_step, self.tol = float(damping), float(max_step), float(tol)
        self.max_iters, self.tau, self.restarts = int(max_iters), float(tau), int(restarts)
        self.rng = np.random.default_rng(seed)
        m = self.model
        self.qadr = np.array([int(m.joint(n).qposadr[0]) for n in robot.joint_names])
        self.vadr = np.array([int(m.joint(n).dofadr[0]) for n in robot.joint_names])
        self.site = int(m.site(robot.ee_site).id)
        self.jacp = np.zeros((3, m.nv))
        self.lo, self.hi = robot.joint_limits

    name = "DLS, mj_jacSite"

    def _pos(self, q: np.ndarray) -> np.ndarray:
        self.data.qpos[self.qadr] = q
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_comPos(self.model, self.data)
        return self.data.site_xpos[self.site].copy()

    def _jac(self) -> np.ndarray:
        """The positional Jacobian (3, dof) at the q of the last _pos call."""
        mujoco.mj_jacSite(self.model, self.data, self.jacp, None, self.site)
        return self.jacp[:, self.vadr]

    def _descend(
        self, q: np.ndarray, tar: np.ndarray, budget: int
    ) -> tuple[np.ndarray, float, int]:
        lam2 = self.damping**2
        it = 0
        p = self._pos(q)
        e = tar - p
        err = float(np.linalg.norm(e))
        while err > self.tol and it < budget:
            J = self._jac()
            dq = J.T @ np.linalg.solve(J @ J.T + lam2 * np.eye(3), e)
            m = float(np.max(np.abs(dq)))
            if m > self.max_step:
                dq *= self.max_step / m
            q = np.clip(q + dq, self.lo, self.hi)
            p = self._pos(q)
            e = tar - p
            err = float(np.linalg.norm(e))
            it += 1
        return q, err, it

    def solve(self, target: np.ndarray, q0: np.ndarray) -> IKResult:
        """Solve for `target` (m) starting from q0 (rad); random restarts if configured."""
        t0 = time.perf_counter()
        tar = np.asarray(target, dtype=np.float64).reshape(3)
        q, err, it = self._descend(
            np.clip(np.asarray(q0, dtype=np.float64), self.lo, self.hi), tar, self.max_iters
        )
        for _ in range(self.restarts):
            if err <= self.tau:
                break
            q2, e2, i2 = self._descend(self.robot.sample_q(1, self.rng)[0], tar, self.max_iters)
            it += i2
            if e2 < err:
                q, err = q2, e2
        return IKResult(
            q=q,
            success=err <= self.tau,
            distance_m=err,
            iterations=it,
            seconds=time.perf_counter() - t0,
        )


class PinocchioSolver(DLSSolver):
    """DLSSolver's iteration on Pinocchio's FK and frame Jacobian (the model built from
    the robot's MJCF by pinocchio.buildModelFromMJCF; the end-effector site is a frame
    of the same name). Needs the optional ``pin`` package."""

    name = "DLS, Pinocchio"

    def __init__(self, robot: Robot, **kw: Any) -> None:
        super().__init__(robot, **kw)
        try:
            import pinocchio as pin
        except ImportError:
            raise ImportError(
                "PinocchioSolver needs the pin package: pip install pin (or star[bench])"
            ) from None
        self.pin = pin
        self.pmodel = pin.buildModelFromMJCF(str(robot.model_path))
        self.pdata = self.pmodel.createData()
        names = [self.pmodel.names[j] for j in range(1, self.pmodel.njoints)]
        if names != list(robot.joint_names) or self.pmodel.nq != robot.dof:
            raise ValueError(f"Pinocchio's joints {names} are not {robot.name}'s")
        if not self.pmodel.existFrame(robot.ee_site):
            raise ValueError(f"Pinocchio's model of {robot.name} has no frame {robot.ee_site}")
        self.frame = self.pmodel.getFrameId(robot.ee_site)
        self._q = np.zeros(robot.dof)

    def _pos(self, q: np.ndarray) -> np.ndarray:
        pin = self.pin
        self._q = q
        pin.forwardKinematics(self.pmodel, self.pdata, q)
        return pin.updateFramePlacement(self.pmodel, self.pdata, self.frame).translation.copy()

    def _jac(self) -> np.ndarray:
        pin = self.pin
        frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        return pin.computeFrameJacobian(self.pmodel, self.pdata, self._q, self.frame, frame)[:3]


def solver_memory_bytes(solver: DLSSolver) -> int:
    """Bytes the solver needs: the MjModel buffer, the MjData buffer, and the part of
    MjData's arena actually used so far (``maxuse_arena``; MuJoCo reserves far more)."""
    d = solver.data
    return int(solver.model.nbuffer) + int(d.nbuffer) + int(d.maxuse_arena)


def benchmark(
    robot: Robot,
    targets: np.ndarray,
    starts: np.ndarray,
    solver_cls: type[DLSSolver] = DLSSolver,
    **kw: Any,
) -> dict[str, Any]:
    """Solve every (start, target) with solver_cls; success at tau, time per solve, memory
    (MuJoCo's, for DLSSolver; None for another library's solver).

    Success is kinematic, checked with the robot's own FK (star.kinematics.robots.Robot.fk) for
    every solver; with ``physics=True`` (default) the PD servo also settles on each
    solution in MuJoCo and the physical distance is scored too.
    """
    physics = kw.pop("physics", True)
    solver = solver_cls(robot, **kw)
    res = [solver.solve(t, s) for t, s in zip(targets, starts, strict=True)]
    q = np.array([r.q for r in res]).reshape(len(res), robot.dof)
    dist = np.linalg.norm(robot.fk(q) - np.asarray(targets).reshape(-1, 3), axis=1)
    out = {
        "solver": solver.name,
        "damping": solver.damping,
        "max_iters": solver.max_iters,
        "restarts": solver.restarts,
        "tasks": len(res),
        "success_kinematic": float(np.mean(dist <= solver.tau)),
        "median_distance_m": float(np.median(dist)),
        "mean_iterations": float(np.mean([r.iterations for r in res])),
        "mean_solve_s": float(np.mean([r.seconds for r in res])),
        "median_solve_s": float(np.median([r.seconds for r in res])),
        "max_solve_s": float(np.max([r.seconds for r in res])),
        "memory_bytes": solver_memory_bytes(solver) if solver_cls is DLSSolver else None,
    }
    if physics:
        ok = []
        for r, t, s in zip(res, targets, starts, strict=True):
            data = robot.new_data(s)
            robot.settle(data, r.q)
            ok.append(float(np.linalg.norm(robot.ee_pos(data) - t)) <= solver.tau)
        out["success_physics"] = float(np.mean(ok))
    return out
