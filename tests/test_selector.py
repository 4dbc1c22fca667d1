"""The weight selector: Python (star.kinematics.task_space) and C++ (star._core) agree exactly.

Both are the exact integer selector (docs/embedded.md), which the exported C header has
too (tests/test_export.py, tests/test_embedded.py run it against these)."""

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
        m = n if P < 2**24 else n // 20  # beyond 2^20 the core computes boundaries per point
        py, cpp = _both(xyz[:m], P)
        assert py.shape == (m,)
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


@pytest.mark.parametrize("P", [1, 2, 3, 4, 7, 8, 12, 128, 512, 4096, 100003])
def test_boundaries_are_one_table_within_half_a_unit(P):
    """Python's and C++'s boundary directions are the same integers, within 2^-53 (about
    half a unit of 2^-52) of the true (sin, cos)(2 pi k / P), exact on the axes."""
    from star.kinematics.task_space import sector_directions

    d = sector_directions(P)
    assert np.array_equal(d, _core.sector_directions(P))
    assert d.dtype == np.int64 and d.shape == (P, 2)
    a = 2 * np.pi * np.arange(P) / P
    ref = np.stack([np.sin(a), np.cos(a)], 1) * 2.0**52
    assert np.abs(d - ref).max() < 8  # float sin / cos of a rounded angle: a few units
    mpmath = pytest.importorskip("mpmath")
    mpmath.mp.prec = 160
    for k in np.linspace(0, P - 1, 64).astype(int):
        a = 2 * mpmath.pi * int(k) / P
        for got, true in ((d[k, 0], mpmath.sin(a)), (d[k, 1], mpmath.cos(a))):
            assert abs(float(int(got) - true * 2**52)) < 0.51, (P, k)
    quarter = [k for k in range(P) if (4 * k) % P == 0]
    axes = {0: (0, 1), 1: (1, 0), 2: (0, -1), 3: (-1, 0)}
    for k in quarter:
        assert tuple(d[k] // 2**52) == axes[4 * k // P] and 0 in d[k]
    big = sector_directions(2**31 - 1, np.array([0, 1, 2**30, 2**31 - 2]))
    assert big[0].tolist() == [0, 2**52] and big[1, 0] > 0 and big[3, 0] < 0


@pytest.mark.parametrize("P", [3, 8, 512])
def test_points_exactly_on_a_boundary_go_to_the_higher_sector(P):
    """A point on boundary k (its direction, scaled by powers of two and not) is in sector
    k, one ulp before it in sector k - 1 (or k: the ulp may not cross), the same in both."""
    from star.kinematics.task_space import sector_directions

    d = sector_directions(P).astype(np.float64) / 2.0**52
    for scale in (1.0, 0.25, 3.0, 1e-12, 1e12):
        on = np.c_[d * scale, np.zeros(P)]
        py, cpp = _both(on, P)
        assert np.array_equal(py, cpp)
        if scale in (1.0, 0.25):  # exact multiples: exactly on the boundary
            assert np.array_equal(py, np.arange(P))
    before = np.c_[np.nextafter(d[:, 0], d[:, 0] - d[:, 1]), d[:, 1], np.zeros(P)]
    py, cpp = _both(before, P)
    assert np.array_equal(py, cpp)


def test_inside_radius_is_exact_and_agrees():
    """x^2 + y^2 < r^2 in Python and C++ alike, on the circle and off it; exact for
    coordinates of few bits (where the rule is plain arithmetic)."""
    from star.kinematics.task_space import inside_radius

    rng = np.random.default_rng(3)
    for r in (0.35, 0.2, 1.0, 1e-3):
        u = rng.normal(size=(20000, 2))
        xy = r * u / np.hypot(u[:, :1], u[:, 1:])
        pts = np.c_[xy, np.zeros(len(xy))]
        pts = np.concatenate([pts, np.nextafter(pts, 0), np.nextafter(pts, 1), pts * 3])
        py = inside_radius(pts, r)
        assert np.array_equal(py, _core.inside_radius(pts, r))
        assert not py[-20000:].any()
    # 3-4-5: exactly on the circle is outside; a hair inside is inside
    pts = np.array([[0.3, 0.4, 0], [0.375, 0.5, 0], [0.75, 0.0, 0], [0.0, -0.5, 0]])
    assert inside_radius(pts, 0.625).tolist() == [True, False, False, True]
    assert inside_radius(np.array([[3.0, 4.0, 0], [3.0, 3.999999, 0]]), 5.0).tolist() == [
        False,
        True,
    ]
    assert _core.inside_radius(np.array([[3.0, 4.0, 0]]), 5.0).tolist() == [False]
    with pytest.raises(ValueError, match="radius"):
        inside_radius(pts, 0.0)


def test_exact_selector_matches_the_atan2_one_away_from_boundaries():
    """The integer selector gives what floor(atan2 / width) gives except within a few ulp
    of a boundary: none of 200k random targets in the arms' box changes sector."""
    from star.kinematics.task_space import azimuth

    rng = np.random.default_rng(11)
    xyz = rng.uniform(-1.2, 1.2, (200000, 3))
    for P in (8, 128, 512):
        old = np.minimum(np.floor(azimuth(xyz) / (TWO_PI / P)), P - 1).astype(np.int64)
        assert np.array_equal(partition_of(xyz, P), old)
