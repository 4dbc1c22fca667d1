"""Spherical task-space approximation and azimuth partitioning (paper III-B, III-D).

A robot's reachable space is approximated by a spherical shell around its base:
radius r (metres), elevation theta = acos(z / r) and azimuth phi = atan2(x, y)
(radians, Eq. (1)), with phi folded into [0, 2*pi). The shell is split into P
equal azimuth sectors; sector k covers [k * 2*pi/P, (k + 1) * 2*pi/P).

`partition_of` is the weight selector. The C++ core has the same arithmetic in
cpp/include/star/selector.hpp; tests/test_selector.py pins the two together.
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


_libm_atan2 = np.frompyfunc(math.atan2, 2, 1)


def _sector_coordinate(pts: np.ndarray, P: int) -> np.ndarray:
    """phi / (2*pi / P), computed exactly as cpp/include/star/selector.hpp does.

    np.arctan2's SIMD kernels may differ from the C library's atan2 (which the
    C++ core calls) by an ulp, enough to flip a point on a sector boundary. The
    fast result is kept where it is far from a boundary; near one, atan2 is
    recomputed with math.atan2, the C library's own.
    """
    width = TWO_PI / float(P)
    t = azimuth(pts) / width
    near = np.abs(t - np.rint(t)) <= 1e-12 * (1.0 + np.abs(t))
    if near.any():
        x, y = pts[near, 0], pts[near, 1]
        t[near] = _fold(_libm_atan2(x, y).astype(np.float64), x, y) / width
    return t


def to_spherical(xyz: np.ndarray | list | tuple) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(r metres, theta radians in [0, pi], phi radians in [0, 2*pi)) of each point.

    At the origin theta is 0 and phi is 0.
    """
    pts = _as_points(xyz)
    r = np.linalg.norm(pts, axis=1)
    cos_t = np.divide(pts[:, 2], r, out=np.ones_like(r), where=r > 0.0)
    theta = np.arccos(np.clip(cos_t, -1.0, 1.0))
    return r, theta, azimuth(pts)


def partition_of(xyz: np.ndarray | list | tuple, P: int) -> np.ndarray | int:
    """Azimuth sector in [0, P) of each target (the weight selector, paper III-D).

    xyz: (3,) or (N, 3) metres. Returns an int for a single point, else an int64
    array (N,). Points on the z axis (the origin included) go to sector 0; a
    point exactly on a boundary goes to the higher sector.
    """
    P = _check_partitions(P)
    single = np.ndim(xyz) == 1
    pts = _as_points(xyz)
    k = np.floor(_sector_coordinate(pts, P))
    k = np.minimum(k, float(P - 1)).astype(np.int64)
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
) -> tuple[np.ndarray, np.ndarray]:
    """n reachable targets (metres) in sector i of P, with joint configurations reaching them.
    With r_xy_max (m), only targets nearer than it to the z axis (a sector's inner band,
    star.learning.arm_family.inner_band): the same distribution, cut there.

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
        out_xyz.append(xyz[keep])
        out_q.append(q[keep])
        have += int(keep.sum())
    return np.concatenate(out_xyz)[:n], np.concatenate(out_q)[:n]
