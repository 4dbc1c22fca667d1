"""Numerical IK baseline: converges on reachable targets, reports time and memory."""

import numpy as np
import pytest

from star.kinematics.ik import DLSSolver, benchmark
from star.kinematics.robots import load_robot
from star.kinematics.task_space import sample_targets


def test_dls_reaches_reachable_targets():
    robot = load_robot("panda")
    rng = np.random.default_rng(0)
    tar, q_true = sample_targets(robot, 1, 0, 8, rng)
    solver = DLSSolver(robot, restarts=3)
    res = [solver.solve(t, robot.sample_q(1, rng)[0]) for t in tar]
    assert np.mean([r.success for r in res]) >= 0.75
    for r, t in zip(res, tar, strict=True):
        d = float(np.linalg.norm(robot.fk(r.q) - t))
        assert abs(d - r.distance_m) < 1e-9  # the reported error is the FK error
        lo, hi = robot.joint_limits
        assert np.all(r.q >= lo - 1e-12) and np.all(r.q <= hi + 1e-12)


def test_unreachable_target_fails_cleanly_and_benchmark_fields():
    robot = load_robot("drv90l")
    r = DLSSolver(robot, max_iters=20).solve(np.array([3.0, 0.0, 0.5]), robot.q_home)
    assert not r.success and r.iterations == 20 and r.distance_m > 1.0
    rng = np.random.default_rng(1)
    tar, _ = sample_targets(robot, 1, 0, 3, rng)
    out = benchmark(robot, tar, robot.sample_q(3, rng), restarts=1)
    for k in ("success_kinematic", "success_physics", "mean_solve_s", "memory_bytes"):
        assert k in out
    assert 1000 < out["memory_bytes"] < 10_000_000


@pytest.mark.parametrize("name", ["panda", "drv90l"])
def test_pinocchio_solver_runs_the_same_iteration_on_pinocchio_kinematics(name):
    """Pinocchio reads our MJCF: its end-effector frame is our FK, and the DLS iteration
    on its Jacobian lands where the MuJoCo one does."""
    pytest.importorskip("pinocchio")
    from star.kinematics.ik import PinocchioSolver

    robot = load_robot(name)
    rng = np.random.default_rng(2)
    q = robot.sample_q(20, rng)
    pin_solver, mj_solver = PinocchioSolver(robot), DLSSolver(robot)
    for qi in q:
        np.testing.assert_allclose(pin_solver._pos(qi), robot.fk(qi[None])[0], atol=1e-9)
        mj_solver._pos(qi)
        np.testing.assert_allclose(pin_solver._jac(), mj_solver._jac(), atol=1e-9)
    tar, _ = sample_targets(robot, 1, 0, 6, rng)
    starts = robot.sample_q(6, rng)
    a = benchmark(robot, tar, starts, PinocchioSolver, physics=False)
    b = benchmark(robot, tar, starts, physics=False)
    assert a["solver"] == "DLS, Pinocchio" and a["memory_bytes"] is None
    assert a["success_kinematic"] == b["success_kinematic"]
    assert abs(a["median_distance_m"] - b["median_distance_m"]) < 1e-6
