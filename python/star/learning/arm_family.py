"""Which arm configuration serves a sector behind the base, where joint 1 cannot point.

Joint 1 of both arms is a base yaw with a range short of a full turn (DRV90L
+-170 degrees, Panda +-166 degrees), so the sectors straight behind the base
have no joint-1 angle that points the arm's plane at them. The arm still reaches
them, in one of two families (measured on the DRV90L, projected gradient IK on
600 targets per sector; docs/training.md, "The joint-1 wrap"):

- **side**: joint 1 at the nearer limit, the wrist reaching sideways out of the
  arm's plane. It covers 100% of a sector up to about 5 degrees beyond the limit,
  74% at 7.5 degrees, 60% straight behind.
- **back**: joint 1 pointing the other way (needed angle + pi), the shoulder
  leaning back over the top. It covers about 92% of every such sector.

An actor trained over the whole joint-1 range mixes the two and misses the
targets where they meet (0.85-0.90 kinematic at 8 KiB). Where the side family
covers the sector, holding joint 1 to its window while training makes the map
continuous: 0.964 against 0.849 on DRV90L sector 373 of 512 (FK trainer, 10,000
steps), 0.95-0.98 against 0.83-0.89 in physics over the pool's side sectors. So
only the side family gets a window: the back family alone trained to 0.84-0.88 in
physics where the mixed actors it would replace had 0.89-0.90 (sectors 376-384 of
512). The sectors straight behind need both families, near targets by the side and
far ones by the back, which one actor per sector cannot give. So those sectors get a
second actor for their near targets (`inner_band`): the side family, trained in its
window on the targets with r_xy below SPLIT_R_XY_M, while the sector's own actor keeps
the rest (the weight pool's selector picks by r_xy, star.pool.WeightPool.select). IK put
the two families, split at r_xy 0.35 m, at 0.993-0.994 of such a sector. The window is a
training constraint only; the deployed actor is clipped to the robot's limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from star.kinematics.robots import Robot

TWO_PI = 2.0 * math.pi

# How far beyond the joint-1 limit (rad) the side family still covers a sector: 4.7
# degrees covered 99.8% of DRV90L sector 376 of 512, 7.5 degrees 74% (sector 380).
SIDE_REACH_RAD = math.radians(5.0)
# Window width (rad): the side family sits at the limit and reaches no further in.
SIDE_WINDOW_RAD = math.radians(20.0)
# Where a sector straight behind the base splits (m, distance from the base's z axis):
# below it the side family reaches, above it the back family (DRV90L, 1,500 targets of
# sectors 380 and 384 of 512: experiments/scripts/arm_families.py --split).
SPLIT_R_XY_M = 0.35


@dataclass(frozen=True)
class Joint1Window:
    """Joint-1 interval (rad) of the side family (joint 1 at its nearer limit, the wrist
    reaching sideways) for a sector behind the base."""

    lo: float
    hi: float
    beyond_rad: float  # how far past the nearer limit the sector's deepest azimuth lies
    nearest_rad: float = 0.0  # and its shallowest (0: joint 1 points at part of it)

    def to_dict(self) -> dict[str, float | str]:
        return {
            "family": "side",
            "lo_rad": self.lo,
            "hi_rad": self.hi,
            "beyond_limit_rad": self.beyond_rad,
        }


def _pointing_angle(robot: Robot, phi: np.ndarray) -> np.ndarray | None:
    """Joint-1 angle (rad, in (-pi, pi]) that turns the arm's reach plane to azimuth phi:
    the zero pose's azimuth, or where the zero pose points up the z axis (an iiwa
    standing straight), the mean direction of its reach with joint 1 at 0; None where
    that reach goes forward and back alike (no sector is behind such an arm)."""
    from star.kinematics.task_space import _joint1_is_base_yaw, azimuth

    sign = _joint1_is_base_yaw(robot)
    p0 = robot.fk(np.zeros((1, robot.dof)))
    if sign != 0.0 and math.hypot(p0[0, 0], p0[0, 1]) < 0.01:
        q = robot.sample_q(4096, np.random.default_rng(0))
        q[:, 0] = 0.0
        xy = robot.fk(q)[:, :2]
        xy = xy / np.maximum(np.linalg.norm(xy, axis=1, keepdims=True), 1e-9)
        p0 = np.array([[*xy.mean(0), 0.0]])
        if math.hypot(p0[0, 0], p0[0, 1]) < 0.1:  # it reaches forward and back alike
            return None
    if sign == 0.0 or math.hypot(p0[0, 0], p0[0, 1]) < 0.01:
        raise ValueError(f"{robot.name}: joint 1 does not turn a reach with an azimuth")
    phi0 = float(azimuth(p0)[0])
    # phi = atan2(x, y) falls as the arm turns counter-clockwise about +z
    return np.remainder(sign * (phi0 - phi) + math.pi, TWO_PI) - math.pi


def front_sector(robot: Robot, P: int) -> int | None:
    """The sector the arm's reach plane points at with joint 1 in the middle of its range
    (None where joint 1 is not a base yaw or the reach has no azimuth). Only the front
    family reaches it (turning round would take joint 1 half a turn, past its limits), so
    an actor trained there stays inside joint 1's limits when turned to any sector up to
    them; partition 0's actor may mix in the back family where both reach, and turned
    towards the front that part leaves the limits (DRV90L P = 512: 24% of partition 0's
    targets by joint 1 near -90 degrees, the rest near +90; sectors 116-125 of its chain
    fell to 0.94-0.97 kinematic, 2026-12-18)."""
    from star.kinematics.task_space import _joint1_is_base_yaw, sector_bounds

    if _joint1_is_base_yaw(robot) == 0.0:
        return None
    centres = np.array([np.mean(sector_bounds(i, P)) for i in range(P)])
    q = _pointing_angle(robot, centres)
    if q is None:
        return None
    lo, hi = (float(v[0]) for v in robot.joint_limits)
    return int(np.argmin(np.abs(np.remainder(q - (lo + hi) / 2 + math.pi, TWO_PI) - math.pi)))


def _beyond(q: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Distance (rad) from angle q (or q -+ 2 pi) to the interval [lo, hi]; 0 inside."""
    out = np.full(q.shape, np.inf)
    for turn in (-TWO_PI, 0.0, TWO_PI):
        a = q + turn
        out = np.minimum(out, np.maximum(lo - a, 0.0) + np.maximum(a - hi, 0.0))
    return out


def _nearest_in_range(q: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """The joint-1 angle in [lo, hi] nearest to q up to whole turns (rad)."""
    cands = np.stack([np.clip(q + t, lo, hi) for t in (-TWO_PI, 0.0, TWO_PI)])
    gaps = np.abs(cands - np.stack([q + t for t in (-TWO_PI, 0.0, TWO_PI)]))
    return np.take_along_axis(cands, gaps.argmin(0)[None], 0)[0]


def _side_window(robot: Robot, P: int, i: int) -> tuple[Joint1Window, np.ndarray] | None:
    """The side family's window at sector i's nearer joint-1 limit, with the in-range
    joint-1 angles nearest to pointing at the sector; None where joint 1 can point at
    the whole sector."""
    from star.kinematics.task_space import _joint1_is_base_yaw, sector_bounds

    if _joint1_is_base_yaw(robot) == 0.0:
        return None
    lo, hi = (float(v[0]) for v in robot.joint_limits)
    if hi - lo >= TWO_PI:
        return None
    a, b = sector_bounds(i, P)
    q = _pointing_angle(robot, np.linspace(a, b, 33))
    if q is None:
        return None
    gap = _beyond(q, lo, hi)
    deepest, nearest = float(gap.max()), float(gap.min())
    if deepest <= 0.0:
        return None
    pointed = _nearest_in_range(q, lo, hi)
    if np.abs(pointed - hi).min() <= np.abs(pointed - lo).min():
        return Joint1Window(max(lo, hi - SIDE_WINDOW_RAD), hi, deepest, nearest), pointed
    return Joint1Window(lo, min(hi, lo + SIDE_WINDOW_RAD), deepest, nearest), pointed


def joint1_window(
    robot: Robot, P: int, i: int, side_reach_rad: float = SIDE_REACH_RAD
) -> Joint1Window | None:
    """The side family's window for sector i of P, or None: where joint 1 can point
    at the whole sector, or where the sector lies more than side_reach_rad beyond the
    limit (the side family does not cover it; see the module docstring)."""
    side = _side_window(robot, P, i)
    if side is None or side[0].beyond_rad > side_reach_rad:
        return None
    w, pointed = side
    # A window must hold the whole sector's family; a wide sector that joint 1 can
    # partly point at mixes families anyway and trains over the whole range.
    return w if np.all((pointed >= w.lo) & (pointed <= w.hi)) else None


def wrap_sectors(
    robot: Robot, P: int, side_reach_rad: float = SIDE_REACH_RAD
) -> dict[int, Joint1Window]:
    """Every sector of P that trains in a family window, with its window."""
    windows = {i: joint1_window(robot, P, i, side_reach_rad) for i in range(P)}
    return {i: w for i, w in windows.items() if w is not None}


@dataclass(frozen=True)
class InnerBand:
    """The near targets of a sector straight behind the base (r_xy below r_xy_max, m),
    which get their own actor in the side family's joint-1 window."""

    r_xy_max: float
    window: Joint1Window


def inner_band(
    robot: Robot, P: int, i: int, side_reach_rad: float = SIDE_REACH_RAD
) -> InnerBand | None:
    """Sector i's inner band, or None: a sector wholly beyond the joint-1 limits and more
    than side_reach_rad beyond them needs the side family near the base and the back
    family further out (module docstring), so its near targets get a second actor. (A
    wide sector that joint 1 can partly point at mixes families anyway.)"""
    side = _side_window(robot, P, i)
    if side is None or side[0].beyond_rad <= side_reach_rad or side[0].nearest_rad <= 0.0:
        return None
    return InnerBand(SPLIT_R_XY_M, side[0])


def split_sectors(
    robot: Robot, P: int, side_reach_rad: float = SIDE_REACH_RAD
) -> dict[int, InnerBand]:
    """Every sector of P with an inner band, with its band."""
    bands = {i: inner_band(robot, P, i, side_reach_rad) for i in range(P)}
    return {i: b for i, b in bands.items() if b is not None}


__all__ = [
    "InnerBand",
    "Joint1Window",
    "SIDE_REACH_RAD",
    "SPLIT_R_XY_M",
    "front_sector",
    "inner_band",
    "joint1_window",
    "split_sectors",
    "wrap_sectors",
]
