"""Spherical task-space approximation and azimuth partitioning (paper III-B, III-D).

A robot's reachable space is approximated by a spherical shell around its base:
radius r (metres), elevation theta = acos(z / r) and azimuth phi = atan2(x, y)
(radians, Eq. (1)), with phi folded into [0, 2*pi). The shell is split into P
equal azimuth sectors; sector k covers [k * 2*pi/P, (k + 1) * 2*pi/P).

`partition_of` is the weight selector, and `inside_radius` its inner actors' rule: exact
integer arithmetic on the coordinates' bits, the same in cpp/include/star/selector.hpp and
the exported C header, so that every platform agrees on every point (docs/embedded.md);
tests/test_selector.py pins the three together.
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from star.kinematics.robots import Robot

TWO_PI = 2.0 * math.pi

# Joint-space samples used to fit the bounds: uniform in the joint limits, seed 0.
# 200k samples put the sampled extremes within about a millimetre of the true
# reach on both robots (see tests/test_task_space.py) and take well under a second.
DEFAULT_FIT_SAMPLES = 200_000


class UnreachableTargetError(ValueError):
    """A target lies outside the fitted spherical shell of the robot."""


def _as_points(xyz: np.ndarray | list | tuple, name: str = "xyz") -> np.ndarray:
    """(3,) or (N, 3) finite float64 array, or a ValueError naming what is wrong."""
    arr = np.asarray(xyz, dtype=np.float64)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must have shape (3,) or (N, 3), got {np.shape(xyz)}")
    bad = ~np.isfinite(arr).all(axis=1)
    if bad.any():
        rows = np.flatnonzero(bad)[:5].tolist()
        raise ValueError(f"{name} has NaN or infinite coordinates in rows {rows}")
    return arr


def _check_partitions(P: int) -> int:
    if isinstance(P, bool) or not isinstance(P, (int, np.integer)):
        raise ValueError(f"number of partitions P must be an integer, got {P!r}")
    if P < 1:
        raise ValueError(f"number of partitions P must be >= 1, got {P}")
    if P > 2**31 - 1:
        raise ValueError(f"number of partitions P must fit in int32, got {P}")
    return int(P)


def _fold(phi: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    # On the z axis atan2 depends on the zeros' signs (atan2(-0, -0) = -pi); the
    # azimuth is undefined there, so pin it to 0.
    phi = np.where((x == 0.0) & (y == 0.0), 0.0, phi)
    phi = np.where(phi < 0.0, phi + TWO_PI, phi)
    # -0.0 and values that round up to 2*pi after the shift fold back to 0.
    return np.where((phi < TWO_PI) & (phi != 0.0), phi, 0.0)


def azimuth(xyz: np.ndarray) -> np.ndarray:
    """phi = atan2(x, y) folded into [0, 2*pi), radians, for points (N, 3) metres."""
    x, y = xyz[:, 0], xyz[:, 1]
    return _fold(np.arctan2(x, y), x, y)


def to_spherical(xyz: np.ndarray | list | tuple) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(r metres, theta radians in [0, pi], phi radians in [0, 2*pi)) of each point.

    At the origin theta is 0 and phi is 0.
    """
    pts = _as_points(xyz)
    r = np.linalg.norm(pts, axis=1)
    cos_t = np.divide(pts[:, 2], r, out=np.ones_like(r), where=r > 0.0)
    theta = np.arccos(np.clip(cos_t, -1.0, 1.0))
    return r, theta, azimuth(pts)


# ---- the exact selector -------------------------------------------------------------
# Integer arithmetic on the doubles' bit patterns, the same as cpp/include/star/selector.hpp
# and the exported C header (cpp/embedded/star_engine.c): no libm and no floating-point
# rounding, so that every platform picks the same sector for every point (docs/embedded.md).

_U64 = np.uint64
_M32 = _U64(0xFFFFFFFF)
_ONE_Q62 = 1 << 62
#: round(pi / 4 * 2^62)
_PI4_Q62 = 3622009729038561421
#: Number of terms of the sine and cosine series (theta <= pi / 4: error < 2^-70).
_SERIES_TERMS = 9
#: Largest P whose boundary table partition_of keeps (beyond, computed per point).
_TABLE_MAX_P = 1 << 16


def _mul128(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """a b exact, as (hi, lo) uint64, for uint64 arrays."""
    a0, a1, b0, b1 = a & _M32, a >> _U64(32), b & _M32, b >> _U64(32)
    p00, p01, p10, p11 = a0 * b0, a0 * b1, a1 * b0, a1 * b1
    mid = (p00 >> _U64(32)) + (p01 & _M32) + (p10 & _M32)
    lo = (mid << _U64(32)) | (p00 & _M32)
    hi = p11 + (p01 >> _U64(32)) + (p10 >> _U64(32)) + (mid >> _U64(32))
    return hi, lo


def _mul_q62(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    hi, lo = _mul128(a, b)
    return (hi << _U64(2)) | (lo >> _U64(62))


def _cmp128(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """-1, 0, 1 per element: a < b, a = b, a > b."""
    (ah, al), (bh, bl) = a, b
    return np.where(ah != bh, np.where(ah < bh, -1, 1), np.where(al < bl, -1, (al > bl) * 1))


def sector_directions(P: int, k: np.ndarray | None = None) -> np.ndarray:
    """The sector boundaries of the exact selector: (sin, cos) of 2 pi k / P times 2^52,
    rounded, int64 (n, 2), for k (default: 0 .. P - 1). Integer arithmetic only (the
    angle reduced to an eighth of a turn, the sine and cosine series in Q2.62), the same
    as cpp/include/star/selector.hpp's sector_direction: the exported C header carries
    this table, so all three agree bit for bit."""
    P = _check_partitions(P)
    k = np.arange(P, dtype=np.int64) if k is None else np.asarray(k, dtype=np.int64)
    if k.size and (k.min() < 0 or k.max() >= P):
        raise ValueError(f"boundary index must be in [0, {P})")
    o = (8 * k) // P
    u = 8 * k - o * P
    v = np.where(o % 2 == 1, P - u, u).astype(_U64)
    Pu = _U64(P)
    q1, r1 = (v << _U64(31)) // Pu, (v << _U64(31)) % Pu
    t = (q1 << _U64(31)) | ((r1 << _U64(31)) // Pu)  # floor(v 2^62 / P)
    theta = _mul_q62(t, np.full_like(t, _PI4_Q62))
    th2 = _mul_q62(theta, theta)
    one = np.full_like(t, _ONE_Q62)
    fs, fc = one.copy(), one.copy()
    for n in range(_SERIES_TERMS, 0, -1):
        fs = one - _mul_q62(th2, fs) // _U64((2 * n) * (2 * n + 1))
        fc = one - _mul_q62(th2, fc) // _U64((2 * n - 1) * (2 * n))
    s = ((_mul_q62(theta, fs) + _U64(512)) >> _U64(10)).astype(np.int64)
    c = ((fc + _U64(512)) >> _U64(10)).astype(np.int64)
    odd = o % 2 == 1
    sg, cg = np.where(odd, c, s), np.where(odd, s, c)
    m = o // 2
    bx = np.choose(m, [sg, cg, -sg, -cg])
    by = np.choose(m, [cg, -sg, -cg, sg])
    return np.stack([bx, by], axis=1)


@functools.lru_cache(maxsize=8)
def _direction_table(P: int) -> np.ndarray:
    t = sector_directions(P)
    t.flags.writeable = False
    return t


def _split(v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """|v| = m 2^(e - 1075) of finite doubles: (m uint64 < 2^53, e int64 = max(biased
    exponent, 1), sign bit)."""
    u = np.ascontiguousarray(v, dtype=np.float64).view(_U64)
    be = ((u >> _U64(52)) & _U64(0x7FF)).astype(np.int64)
    m = (u & _U64(0xFFFFFFFFFFFFF)) | np.where(be != 0, _U64(1 << 52), _U64(0))
    return m, np.maximum(be, 1), (u >> _U64(63)).astype(bool)


def _shift(m: np.ndarray, s: np.ndarray) -> np.ndarray:
    """m 2^s truncated (the bits shifted out dropped), uint64."""
    left = m << np.clip(s, 0, 63).astype(_U64)
    right = np.where(s > -64, m >> np.clip(-s, 0, 63).astype(_U64), _U64(0))
    return np.where(s >= 0, left, right)


def _quantize_xy(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(x, y) scaled by the power of two that gives the larger 62 bits, truncated: int64."""
    mx, ex, nx = _split(x)
    my, ey, ny = _split(y)
    e = np.where((ex > ey) | ((ex == ey) & (mx > my)), ex, ey)
    X = _shift(mx, ex - e + 9).astype(np.int64)
    Y = _shift(my, ey - e + 9).astype(np.int64)
    return np.where(nx, -X, X), np.where(ny, -Y, Y)


def _cross_sign(a: np.ndarray, c: np.ndarray, b: np.ndarray, d: np.ndarray) -> np.ndarray:
    """The sign of a c - b d, exact (int64 inputs below 2^63 in magnitude)."""
    s1, s2 = np.sign(a) * np.sign(c), np.sign(b) * np.sign(d)
    mag = _cmp128(
        _mul128(np.abs(a).astype(_U64), np.abs(c).astype(_U64)),
        _mul128(np.abs(b).astype(_U64), np.abs(d).astype(_U64)),
    )
    return np.where(s1 != s2, np.sign(s1 - s2), s1 * mag)


def _at_or_past(X: np.ndarray, Y: np.ndarray, k: np.ndarray, P: int) -> np.ndarray:
    """phi >= 2 pi k / P for the quantised points (X, Y) (not both 0), k in [0, P)."""
    if P <= _TABLE_MAX_P:
        d = _direction_table(P)[k]
    else:
        d = sector_directions(P, k)
    hp = ~((X > 0) | ((X == 0) & (Y > 0)))
    hk = 2 * k >= P
    return np.where(hp != hk, hp & ~hk, _cross_sign(X, d[:, 1], Y, d[:, 0]) >= 0)


def _exact_partition(pts: np.ndarray, P: int) -> np.ndarray:
    """The exact selector's sector of each (finite) point. atan2 only proposes: every
    answer k is checked, and moved, until boundary k is at or behind the point and boundary
    k + 1 ahead of it (exactly), which makes the result independent of atan2."""
    X, Y = _quantize_xy(pts[:, 0], pts[:, 1])
    k = np.floor(azimuth(pts) / (TWO_PI / float(P)))
    k = np.clip(k, 0, P - 1).astype(np.int64)
    axis = (X == 0) & (Y == 0)
    k[axis] = 0
    todo = np.flatnonzero(~axis)
    while todo.size:
        kt = k[todo]
        down = ~_at_or_past(X[todo], Y[todo], kt, P)
        up = ~down & (kt + 1 < P)
        up[up] = _at_or_past(X[todo][up], Y[todo][up], kt[up] + 1, P)
        k[todo[down]] -= 1
        k[todo[up]] += 1
        todo = todo[down | up]
    return k


def inside_radius(xyz: np.ndarray | list | tuple, r: float) -> np.ndarray:
    """x^2 + y^2 < r^2 for each point (N, 3) (m; r > 0 m): the inner actors' rule of the
    selector, exact in 128-bit integers after truncating |x| and |y| to multiples of 2^-62
    of the power of two above r (2^-61 r at most), the same as the exported header's
    star_inside_radius. Bool (N,)."""
    pts = _as_points(xyz)
    if not (r > 0 and math.isfinite(r)):
        raise ValueError(f"radius must be a finite number > 0 m, got {r}")
    mr, er, _ = _split(np.array([r]))
    mx, ex, _ = _split(pts[:, 0])
    my, ey, _ = _split(pts[:, 1])
    near = (ex <= er) & (ey <= er)
    X, Y = _shift(mx, ex - er + 9), _shift(my, ey - er + 9)
    (xh, xl), (yh, yl) = _mul128(X, X), _mul128(Y, Y)
    lo = xl + yl
    hi = xh + yh + (lo < yl).astype(_U64)
    R = mr << _U64(9)
    return near & (_cmp128((hi, lo), _mul128(R, R)) < 0)


def partition_of(xyz: np.ndarray | list | tuple, P: int) -> np.ndarray | int:
    """Azimuth sector in [0, P) of each target (the weight selector, paper III-D).

    xyz: (3,) or (N, 3) metres. Returns an int for a single point, else an int64
    array (N,). Exact, on every platform (no libm: see sector_directions and
    docs/embedded.md): sector k holds the points at or past boundary k and before boundary
    k + 1; a point exactly on a boundary goes to the higher sector; points on the z axis
    (the origin included) go to sector 0.
    """
    P = _check_partitions(P)
    single = np.ndim(xyz) == 1
    pts = _as_points(xyz)
    k = _exact_partition(pts, P)
    return int(k[0]) if single else k


def sector_bounds(i: int, P: int) -> tuple[float, float]:
    """Azimuth interval [phi_lo, phi_hi) of sector i of P, radians."""
    P = _check_partitions(P)
    if not 0 <= i < P:
        raise ValueError(f"partition index must be in [0, {P}), got {i}")
    width = TWO_PI / P
    return i * width, (i + 1) * width


@dataclass(frozen=True)
class SphericalBounds:
    """Fitted spherical shell of a robot's reachable space (metres, radians).

    r in [r_min, r_max], theta in [theta_min, theta_max], and phi either the
    whole circle (phi_full) or the arc [phi_min, phi_max] (which may wrap past 0); with a
    floor, z >= z_min (m) too (the table the arm stands on; None: no floor).
    """

    robot: str
    r_min: float
    r_max: float
    theta_min: float
    theta_max: float
    phi_min: float
    phi_max: float
    phi_full: bool
    n_samples: int
    seed: int
    z_min: float | None = None

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> SphericalBounds:
        return cls(**d)

    def contains(self, xyz: np.ndarray | list | tuple) -> np.ndarray:
        """Boolean (N,) mask: which points lie inside the fitted shell."""
        r, theta, phi = to_spherical(xyz)
        inside = (r >= self.r_min) & (r <= self.r_max)
        inside &= (theta >= self.theta_min) & (theta <= self.theta_max)
        if self.z_min is not None:
            inside &= _as_points(xyz)[:, 2] >= self.z_min
        if not self.phi_full:
            if self.phi_min <= self.phi_max:
                inside &= (phi >= self.phi_min) & (phi <= self.phi_max)
            else:  # the arc wraps through phi = 0
                inside &= (phi >= self.phi_min) | (phi <= self.phi_max)
        return inside

    def check(self, xyz: np.ndarray | list | tuple) -> None:
        """Raise UnreachableTargetError naming the first target outside the shell."""
        pts = _as_points(xyz)
        outside = ~self.contains(pts)
        if outside.any():
            j = int(np.flatnonzero(outside)[0])
            r, theta, phi = (a[j] for a in to_spherical(pts[j]))
            raise UnreachableTargetError(
                f"target {pts[j].round(4).tolist()} m (r={r:.4f} m, theta={theta:.4f} rad, "
                f"phi={phi:.4f} rad) is outside the task space of {self.robot}: "
                f"r in [{self.r_min:.4f}, {self.r_max:.4f}] m, "
                f"theta in [{self.theta_min:.4f}, {self.theta_max:.4f}] rad"
                + ("" if self.phi_full else f", phi in [{self.phi_min:.4f}, {self.phi_max:.4f}]")
                + ("" if self.z_min is None else f", z >= {self.z_min:.4f} m (the floor)")
            )


def _phi_arc(phi: np.ndarray, n_bins: int = 3600) -> tuple[bool, float, float]:
    """Smallest arc holding all azimuths: (full circle?, phi_min, phi_max)."""
    hist, _ = np.histogram(phi, bins=n_bins, range=(0.0, TWO_PI))
    empty = hist == 0
    if not empty.any():
        return True, 0.0, TWO_PI
    # The largest run of empty bins (circularly) is the unreachable gap.
    doubled = np.concatenate([empty, empty])
    best_len, best_end, run = 0, 0, 0
    for j, e in enumerate(doubled):
        run = run + 1 if e else 0
        if run > best_len:
            best_len, best_end = min(run, n_bins), j
    if best_len < 2:  # a single empty bin is sampling noise, not a gap
        return True, 0.0, TWO_PI
    gap_lo = (best_end - best_len + 1) % n_bins
    gap_hi = best_end % n_bins
    phi_s = np.sort(phi)
    lo_edge, hi_edge = gap_lo * TWO_PI / n_bins, (gap_hi + 1) * TWO_PI / n_bins
    after = phi_s[phi_s >= hi_edge]
    before = phi_s[phi_s < lo_edge]
    phi_min = float(after[0]) if after.size else float(phi_s[0])
    phi_max = float(before[-1]) if before.size else float(phi_s[-1])
    return False, phi_min, phi_max


@functools.lru_cache(maxsize=16)
def _fit_cached(robot_ref: str, n_samples: int, seed: int) -> SphericalBounds:
    from star.kinematics.robots import load_robot

    robot = load_robot(robot_ref)
    rng = np.random.default_rng(seed)
    xyz, _ = robot.sample_reachable(n_samples, rng)
    r, theta, phi = to_spherical(xyz)
    full, phi_min, phi_max = _phi_arc(phi)
    return SphericalBounds(
        robot=robot.name,
        r_min=float(r.min()),
        r_max=float(r.max()),
        theta_min=float(theta.min()),
        theta_max=float(theta.max()),
        phi_min=phi_min,
        phi_max=phi_max,
        phi_full=full,
        n_samples=n_samples,
        seed=seed,
        z_min=robot.floor_z,
    )


def fit_task_space(
    robot: Robot | str, n_samples: int = DEFAULT_FIT_SAMPLES, seed: int = 0
) -> SphericalBounds:
    """Fit the spherical bounds of Eq. (1) by sampling the joint space through FK.

    Joint configurations are drawn uniformly inside the joint limits
    (n_samples of them, numpy seed `seed`); the bounds are the extremes of the
    resulting end-effector positions' r and theta, and the smallest azimuth arc
    that holds them all (the whole circle for both shipped robots). With the robot's
    floor, samples below it are dropped and the shell is cut there (z_min).
    """
    if n_samples < 1000:
        raise ValueError(f"n_samples must be >= 1000 for a meaningful fit, got {n_samples}")
    ref = robot if isinstance(robot, str) else robot.ref
    return _fit_cached(ref, int(n_samples), int(seed))


def _joint1_is_base_yaw(robot: Robot) -> float:
    """+1 / -1 if joint 1 turns the whole arm about the base z axis (its sign), else 0."""
    import mujoco

    m = robot.model
    j = robot._chain.joint_ids[0]
    if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
        return 0.0
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    anchor = d.xanchor[j]
    axis = d.xaxis[j]
    if abs(anchor[0]) > 1e-9 or abs(anchor[1]) > 1e-9 or abs(abs(axis[2]) - 1.0) > 1e-9:
        return 0.0
    return float(np.sign(axis[2]))


def sample_targets(
    robot: Robot,
    P: int,
    i: int,
    n: int,
    rng: np.random.Generator,
    r_xy_max: float | None = None,
    r_xy_min: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """n reachable targets (metres) in sector i of P, with joint configurations reaching them.
    With r_xy_max (m), only targets nearer than it to the z axis (a sector's inner band,
    star.learning.arm_family.inner_band); with r_xy_min (m), only those at least that far
    from it (the rest of a split sector, its own actor's): the same distribution, cut there.

    Distribution: joints 2..n uniform inside their limits; the azimuth uniform
    inside the sector, obtained by turning joint 1 (the base yaw, about the z
    axis through the origin) so the flange lands at a uniformly drawn phi; a
    draw whose joint 1 would leave its limits is redrawn. Every target is the
    FK of a configuration inside the limits, so reachable by construction.
    Robots whose joint 1 is not a base yaw fall back to rejection sampling
    from the uniform joint-space distribution.

    Returns (xyz (n, 3) float64, q (n, dof) float64).
    """
    P = _check_partitions(P)
    if not 0 <= i < P:
        raise ValueError(f"partition index must be in [0, {P}), got {i}")
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    if r_xy_max is not None and not r_xy_max > 0:
        raise ValueError(f"r_xy_max must be > 0 m, got {r_xy_max}")
    if r_xy_min is not None and not (r_xy_min >= 0 and r_xy_min < (r_xy_max or math.inf)):
        raise ValueError(f"r_xy_min must be >= 0 m and below r_xy_max, got {r_xy_min}")
    lo, hi = robot.joint_limits
    phi_lo, phi_hi = sector_bounds(i, P)
    sign = _joint1_is_base_yaw(robot)
    out_xyz: list[np.ndarray] = []
    out_q: list[np.ndarray] = []
    have, tries = 0, 0
    batch = max(256, 2 * n)
    while have < n:
        tries += 1
        if tries > 200:
            raise RuntimeError(
                f"could not draw {n} reachable targets in sector {i} of {P} for {robot.name}"
            )
        q = robot.sample_q(batch, rng)
        if sign != 0.0:
            xyz = robot.fk(q)
            phi_now = azimuth(xyz)
            phi_goal = rng.uniform(phi_lo, phi_hi, size=batch)
            # Turning joint 1 by +delta about +z turns the flange's standard azimuth
            # by +delta, which is phi = atan2(x, y) decreasing by delta.
            delta = -sign * (phi_goal - phi_now)
            delta = (delta + math.pi) % TWO_PI - math.pi
            q1 = q[:, 0] + delta
            # Try the equivalent angle one turn away when the first leaves the limits.
            q1 = np.where(q1 > hi[0], q1 - TWO_PI, q1)
            q1 = np.where(q1 < lo[0], q1 + TWO_PI, q1)
            q[:, 0] = q1
            q = q[(q1 >= lo[0]) & (q1 <= hi[0])]
        if len(q) == 0:
            continue
        xyz = robot.fk(q)
        keep = np.asarray(partition_of(xyz, P)) == i
        if robot.floor_z is not None:
            keep &= xyz[:, 2] >= robot.floor_z
        if r_xy_max is not None:
            keep &= np.hypot(xyz[:, 0], xyz[:, 1]) < r_xy_max
        if r_xy_min is not None:
            keep &= np.hypot(xyz[:, 0], xyz[:, 1]) >= r_xy_min
        out_xyz.append(xyz[keep])
        out_q.append(q[keep])
        have += int(keep.sum())
    return np.concatenate(out_xyz)[:n], np.concatenate(out_q)[:n]
