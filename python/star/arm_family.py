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
far ones by the back, which one actor per sector cannot give. The window is a
training constraint only; the deployed actor is clipped to the robot's limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from star.robots import Robot

TWO_PI = 2.0 * math.pi

# How far beyond the joint-1 limit (rad) the side family still covers a sector: 4.7
# degrees covered 99.8% of DRV90L sector 376 of 512, 7.5 degrees 74% (sector 380).
SIDE_REACH_RAD = math.radians(5.0)
# Window width (rad): the side family sits at the limit and reaches no further in.
SIDE_WINDOW_RAD = math.radians(20.0)


@dataclass(frozen=True)
class Joint1Window:
    """Joint-1 interval (rad) of the side family (joint 1 at its nearer limit, the wrist
    reaching sideways) for a sector behind the base."""

    lo: float
    hi: float
    beyond_rad: float  # how far past the nearer limit the sector's deepest azimuth lies

    def to_dict(self) -> dict[str, float | str]:
        return {
            "family": "side",
            "lo_rad": self.lo,
            "hi_rad": self.hi,
            "beyond_limit_rad": self.beyond_rad,
        }


def _pointing_angle(robot: Robot, phi: np.ndarray) -> np.ndarray:
    """Joint-1 angle (rad, in (-pi, pi]) that turns the arm's zero-pose plane to azimuth phi."""
    from star.task_space import _joint1_is_base_yaw, azimuth

    sign = _joint1_is_base_yaw(robot)
    p0 = robot.fk(np.zeros((1, robot.dof)))
    if sign == 0.0 or math.hypot(p0[0, 0], p0[0, 1]) < 0.01:
        raise ValueError(f"{robot.name}: joint 1 does not turn a reach with an azimuth")
    phi0 = float(azimuth(p0)[0])
    # phi = atan2(x, y) falls as the arm turns counter-clockwise about +z
    return np.remainder(sign * (phi0 - phi) + math.pi, TWO_PI) - math.pi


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


def joint1_window(
    robot: Robot, P: int, i: int, side_reach_rad: float = SIDE_REACH_RAD
) -> Joint1Window | None:
    """The side family's window for sector i of P, or None: where joint 1 can point
    at the whole sector, or where the sector lies more than side_reach_rad beyond the
    limit (the side family does not cover it; see the module docstring)."""
    from star.task_space import _joint1_is_base_yaw, sector_bounds

    if _joint1_is_base_yaw(robot) == 0.0:
        return None
    lo, hi = (float(v[0]) for v in robot.joint_limits)
    if hi - lo >= TWO_PI:
        return None
    a, b = sector_bounds(i, P)
    q = _pointing_angle(robot, np.linspace(a, b, 33))
    deepest = float(_beyond(q, lo, hi).max())
    if deepest <= 0.0 or deepest > side_reach_rad:
        return None
    pointed = _nearest_in_range(q, lo, hi)
    if np.abs(pointed - hi).min() <= np.abs(pointed - lo).min():
        w = Joint1Window(max(lo, hi - SIDE_WINDOW_RAD), hi, deepest)
    else:
        w = Joint1Window(lo, min(hi, lo + SIDE_WINDOW_RAD), deepest)
    # A window must hold the whole sector's family; a wide sector that joint 1 can
    # partly point at mixes families anyway and trains over the whole range.
    return w if np.all((pointed >= w.lo) & (pointed <= w.hi)) else None


def wrap_sectors(
    robot: Robot, P: int, side_reach_rad: float = SIDE_REACH_RAD
) -> dict[int, Joint1Window]:
    """Every sector of P that trains in a family window, with its window."""
    out = {}
    for i in range(P):
        w = joint1_window(robot, P, i, side_reach_rad)
        if w is not None:
            out[i] = w
    return out


__all__ = ["Joint1Window", "SIDE_REACH_RAD", "joint1_window", "wrap_sectors"]
