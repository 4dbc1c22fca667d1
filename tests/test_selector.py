"""The weight selector: Python (star.kinematics.task_space) and C++ (star._core) agree exactly."""

import math

import numpy as np
import pytest

from star import _core
from star.kinematics.task_space import TWO_PI, partition_of, sector_bounds

PS = [1, 2, 3, 7, 32, 128, 512, 4096, 2**31 - 1]


def _both(xyz: np.ndarray, P: int) -> tuple[np.ndarray, np.ndarray]:
    return partition_of(xyz, P), _core.partition_of(xyz, P).astype(np.int64)


def test_agree_on_a_million_random_points():
    rng = np.random.default_rng(1)
    n = 1_000_000
    # Mix of scales: workspace-sized, tiny (near the z axis) and huge coordinates.
    scale = rng.choice([1.0, 1e-9, 1e6], size=(n, 1), p=[0.8, 0.1, 0.1])
    xyz = rng.uniform(-1.0, 1.0, size=(n, 3)) * scale
    for P in PS:
        py, cpp = _both(xyz, P)
        assert py.shape == (n,)
        assert np.array_equal(py, cpp), f"P={P}: {np.count_nonzero(py != cpp)} disagreements"
        assert py.min() >= 0 and py.max() < P


@pytest.mark.parametrize("P", PS[:-1])
def test_agree_on_sector_boundaries(P):
    k = np.arange(P, dtype=np.float64)
    phi = k * (TWO_PI / P)
    # Points exactly at, and one ulp either side of, every boundary, at several radii.
    pts = []
    for r in (1e-6, 0.3, 1.0):
        for p in (np.nextafter(phi, -np.inf), phi, np.nextafter(phi, np.inf)):
            pts.append(np.stack([r * np.sin(p), r * np.cos(p), np.full_like(p, 0.2)], axis=1))
    xyz = np.concatenate(pts)
    py, cpp = _both(xyz, P)
    assert np.array_equal(py, cpp)
    # Away from the boundary by a tenth of a sector, the answer is the sector itself.
    mid = np.stack([np.sin(phi + 0.1 * TWO_PI / P), np.cos(phi + 0.1 * TWO_PI / P), 0 * phi], 1)
    if P <= 4096:
        assert np.array_equal(partition_of(mid, P), np.arange(P))


def test_axis_origin_and_signed_zeros_go_to_sector_zero():
    pts = np.array(
        [
            [0.0, 0.0, 0.0],
            [0.0, 0.0, 1.0],
            [0.0, 0.0, -1.0],
            [-0.0, 0.0, 0.5],
            [-0.0, -0.0, 0.5],
            [0.0, -0.0, 0.5],
            [-0.0, 1.0, 0.0],
            [-1e-300, 1.0, 0.0],  # phi rounds to 2*pi, which folds to 0
        ]
    )
    for P in (1, 8, 512):
        py, cpp = _both(pts, P)
        assert np.array_equal(py, cpp)
        assert (py == 0).all()


def test_quadrants_follow_phi_from_plus_y_towards_plus_x():
    pts = np.array([[0, 1, 0], [1, 0, 0], [0, -1, 0], [-1, 0, 0]], dtype=float)
    assert partition_of(pts, 4).tolist() == [0, 1, 2, 3]
    assert _core.partition_of(pts, 4).tolist() == [0, 1, 2, 3]
    assert partition_of([1.0, 0.0, 0.3], 4) == 1  # single point gives an int
    assert sector_bounds(1, 4) == pytest.approx((math.pi / 2, math.pi))


@pytest.mark.parametrize("bad", [[math.nan, 0, 0], [0, math.inf, 0], [0, 0, -math.inf]])
def test_non_finite_targets_are_rejected(bad):
    with pytest.raises(ValueError, match="NaN or infinite"):
        partition_of(bad, 8)
    with pytest.raises(ValueError, match="not finite"):
        _core.partition_of(np.array([bad], dtype=float), 8)


@pytest.mark.parametrize("P", [0, -1])
def test_bad_partition_count(P):
    with pytest.raises(ValueError, match="P must be"):
        partition_of([1.0, 0.0, 0.0], P)
    with pytest.raises(ValueError, match="P must be"):
        _core.partition_of(np.array([[1.0, 0.0, 0.0]]), P)
    with pytest.raises(ValueError, match="integer"):
        partition_of([1.0, 0.0, 0.0], 2.5)


def test_bad_shapes():
    with pytest.raises(ValueError, match="shape"):
        partition_of(np.zeros((4, 2)), 8)
    with pytest.raises(ValueError, match="shape"):
        _core.partition_of(np.zeros((4, 2)), 8)
    with pytest.raises(ValueError, match="partition index"):
        sector_bounds(8, 8)
