"""Spherical task space: fitted bounds, target sampler, reachability errors."""

import math

import numpy as np
import pytest

from star.kinematics.robots import load_robot
from star.kinematics.task_space import (
    UnreachableTargetError,
    fit_task_space,
    partition_of,
    sample_targets,
    sector_bounds,
    to_spherical,
)


@pytest.fixture(scope="module", params=["panda", "drv90l"])
def robot(request):
    return load_robot(request.param)


def test_to_spherical_matches_eq1():
    rng = np.random.default_rng(0)
    xyz = rng.normal(size=(1000, 3))
    r, theta, phi = to_spherical(xyz)
    # Eq. (1): x = r sin(theta) sin(phi), y = r sin(theta) cos(phi), z = r cos(theta).
    back = np.stack(
        [r * np.sin(theta) * np.sin(phi), r * np.sin(theta) * np.cos(phi), r * np.cos(theta)], 1
    )
    np.testing.assert_allclose(back, xyz, atol=1e-12)
    assert (phi >= 0).all() and (phi < 2 * math.pi).all()
    r0, t0, p0 = to_spherical([0.0, 0.0, 0.0])
    assert r0[0] == 0.0 and t0[0] == 0.0 and p0[0] == 0.0


def test_fitted_bounds_hold_the_reach(robot):
    b = fit_task_space(robot)
    # Arms facing +x reach in every direction around the base.
    assert b.phi_full
    assert 0.0 <= b.r_min < b.r_max
    assert 0.0 <= b.theta_min < b.theta_max <= math.pi
    # A fresh, larger sample exceeds the fitted r_max by at most a few millimetres.
    xyz = robot.fk(robot.sample_q(400_000, np.random.default_rng(123)))
    r, theta, _ = to_spherical(xyz)
    assert r.max() <= b.r_max + 0.005
    assert r.min() >= b.r_min - 0.005
    inside = b.contains(xyz).mean()
    assert inside > 0.999
    # The zero pose (robots.md check values) lies inside the shell.
    home = robot.fk(np.zeros(robot.dof))
    assert b.contains(home).all()


def test_fit_is_deterministic_and_cached(robot):
    assert fit_task_space(robot) == fit_task_space(robot.name)
    assert fit_task_space(robot, n_samples=5000, seed=1) == fit_task_space(robot, 5000, 1)
    with pytest.raises(ValueError, match="n_samples"):
        fit_task_space(robot, n_samples=10)


def test_outside_the_shell_is_a_clear_error(robot):
    b = fit_task_space(robot)
    with pytest.raises(UnreachableTargetError, match="outside the task space"):
        b.check([b.r_max + 0.1, 0.0, 0.3])
    with pytest.raises(ValueError, match="NaN"):
        b.check([math.nan, 0.0, 0.3])
    b.check(robot.fk(robot.sample_q(100, np.random.default_rng(5))))


@pytest.mark.parametrize("P", [1, 8, 128, 512])
def test_sampled_targets_are_reachable_and_in_their_sector(robot, P):
    rng = np.random.default_rng(P)
    for i in sorted({0, P // 3, P - 1}):
        xyz, q = sample_targets(robot, P, i, 500, rng)
        assert xyz.shape == (500, 3) and q.shape == (500, robot.dof)
        lo, hi = robot.joint_limits
        assert (q >= lo).all() and (q <= hi).all()
        np.testing.assert_allclose(robot.fk(q), xyz, atol=1e-12)
        assert (partition_of(xyz, P) == i).all()
        # The azimuth is spread over the whole sector, not bunched at one edge.
        _, _, phi = to_spherical(xyz)
        lo_phi, hi_phi = sector_bounds(i, P)
        assert phi.min() < lo_phi + 0.2 * (hi_phi - lo_phi)
        assert phi.max() > hi_phi - 0.2 * (hi_phi - lo_phi)


def test_sampler_rejects_bad_arguments(robot):
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="partition index"):
        sample_targets(robot, 8, 8, 10, rng)
    with pytest.raises(ValueError, match="P must be"):
        sample_targets(robot, 0, 0, 10, rng)
