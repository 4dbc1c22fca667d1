"""Turning an actor from one azimuth sector to another (issue 12).

Both shipped arms' first joint is a yaw about the z axis through the centre of
the task-space sphere, so sector i is sector j turned about z: a point x in
sector i, turned by R = R_z(Delta) with Delta = (i - j) * 2 pi / P (standard,
counter-clockwise sense; phi = atan2(x, y) then falls by Delta), lies in
sector j. If actor_j reaches R x with joints q, joint 1 turned by beta (with
s * beta = -Delta mod 2 pi, s the sign of joint 1's axis) reaches x itself.

So actor_i(obs) = actor_j(A obs + c) + beta e_0, where A turns p_cur and p_tar
by R and c shifts q_cur[0] by -beta (the arm turned back into sector j): all
affine in the input and output, folded exactly into W0, b0 and b4. The turned
actor has the same shape and bytes. It is exact wherever joint 1 + beta stays
inside its limits; beta and beta -+ 2 pi reach the same azimuth, and
`joint_shifts` lists both so a caller can keep the one that works.

A relative (joint-change) actor turns the same way without the output shift
(`shift_output=False`): a change of joint 1 is the same change in any sector.

`widen_layers` carries a trained network over to a wider one of the same depth
(new hidden units read the old ones, nothing old reads them), so the wider
network starts computing exactly what the narrow one did (Net2Net's
function-preserving widening, Chen, Goodfellow and Shlens, ICLR 2016).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from star.layers import Layers

if TYPE_CHECKING:
    from star.kinematics.robots import Robot

TWO_PI = 2.0 * math.pi


def joint1_yaw_sign(robot: Robot) -> float:
    """+1 / -1: joint 1 turns the arm about +z / -z through the base; ValueError otherwise."""
    from star.kinematics.task_space import _joint1_is_base_yaw

    sign = _joint1_is_base_yaw(robot)
    if sign == 0.0:
        raise ValueError(
            f"{robot.name}'s joint 1 is not a yaw about the z axis through the base, so its "
            "azimuth sectors are not rotations of each other and actors cannot be turned"
        )
    return sign


def sector_angle(src: int, dst: int, P: int) -> float:
    """Delta (rad): the counter-clockwise turn about z taking sector dst onto sector src."""
    if not (isinstance(P, int) and P >= 1 and 0 <= src < P and 0 <= dst < P):
        raise ValueError(f"sectors must be in [0, P) with P >= 1, got src {src}, dst {dst}, P {P}")
    return (dst - src) * TWO_PI / P


def joint_shifts(robot: Robot, src: int, dst: int, P: int) -> list[float]:
    """Joint-1 shifts beta (rad) that turn sector src's reach onto sector dst, nearest
    first: the one in (-pi, pi] and the one a turn away (the same azimuth, the other
    way round past the joint-1 limits). Only shifts smaller than joint 1's range are
    listed (a larger one takes every in-range angle out of range)."""
    sign = joint1_yaw_sign(robot)
    beta = -sign * sector_angle(src, dst, P)
    beta = math.remainder(beta, TWO_PI)  # (-pi, pi]
    lo, hi = robot.joint_limits
    width = float(hi[0] - lo[0])
    out = [beta]
    other = beta - math.copysign(TWO_PI, beta) if beta != 0.0 else None
    if other is not None and abs(other) < width:
        out.append(other)
    return out


def turn_layers(
    layers: Layers, dof: int, delta: float, beta: float, shift_output: bool = True
) -> Layers:
    """The actor of `layers` turned by delta (rad, counter-clockwise about z) with
    joint 1 shifted by beta (rad): a float64 fold into W0, b0 and b4, stored float32.

    layers: [(W (out, in), b (out,))] x 5 on raw Eq. (2) observations
    [q_cur (dof), p_cur (3), p_tar (3), d]. Returns new arrays; `layers` is untouched.
    """
    n_in = dof + 7
    W0 = np.asarray(layers[0][0], dtype=np.float64)
    if W0.shape[1] != n_in:
        raise ValueError(f"layer 0 takes {W0.shape[1]} inputs, a {dof}-joint actor takes {n_in}")
    c, s = math.cos(delta), math.sin(delta)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    A = np.eye(n_in)
    for start in (dof, dof + 3):  # p_cur, p_tar
        A[start : start + 3, start : start + 3] = rot
    offset = np.zeros(n_in)
    offset[0] = -beta  # q_cur[0] turned back into the source sector
    b0 = np.asarray(layers[0][1], dtype=np.float64)
    out = [(W0 @ A, b0 + W0 @ offset)]
    out += [(np.asarray(W, np.float64), np.asarray(b, np.float64)) for W, b in layers[1:]]
    if shift_output:
        W4, b4 = out[-1]
        b4 = b4.copy()
        b4[0] += beta
        out[-1] = (W4, b4)
    return [(W.astype(np.float32), b.astype(np.float32)) for W, b in out]


def turn_actor(
    robot: Robot,
    layers: Layers,
    src: int,
    dst: int,
    P: int,
    beta: float | None = None,
    relative: bool = False,
) -> Layers:
    """Sector src's actor turned into an actor for sector dst (same shape).

    beta: the joint-1 shift, one of joint_shifts(robot, src, dst, P) (default the
    nearest). relative: a joint-change actor (its output is not shifted).
    """
    shifts = joint_shifts(robot, src, dst, P)
    if beta is None:
        beta = shifts[0]
    elif not any(abs(beta - b) < 1e-9 for b in shifts):
        raise ValueError(f"beta {beta} does not turn sector {src} onto {dst}; use one of {shifts}")
    return turn_layers(
        layers, robot.dof, sector_angle(src, dst, P), beta, shift_output=not relative
    )


def widen_layers(layers: Layers, wide: Layers) -> Layers:
    """`wide` (a freshly initialised network, same depth and in / out sizes, hidden
    layers at least as wide) with `layers` written into its leading block: old
    units keep their weights, no old unit or output reads a new unit (those weights
    are zero), new units keep `wide`'s weights. The result computes `layers`'
    function exactly; training then moves the new units' outgoing weights off zero.
    Returns new float32 arrays."""
    if len(layers) != len(wide):
        raise ValueError(f"depth differs: {len(layers)} layers against {len(wide)}")
    out: Layers = []
    for li, ((W, b), (Ww, bw)) in enumerate(zip(layers, wide, strict=True)):
        W, b = np.asarray(W, np.float32), np.asarray(b, np.float32)
        Wn, bn = np.array(Ww, np.float32), np.array(bw, np.float32)
        o, i = W.shape
        last = li == len(layers) - 1
        if Wn.shape[0] < o or Wn.shape[1] < i or (li == 0 and Wn.shape[1] != i):
            raise ValueError(f"layer {li}: {W.shape} does not widen into {Wn.shape}")
        if last and Wn.shape[0] != o:
            raise ValueError(f"the output layer has {o} outputs, the wide one {Wn.shape[0]}")
        Wn[:o, :i] = W
        Wn[:o, i:] = 0.0  # old units and outputs ignore the new units
        bn[:o] = b
        out.append((Wn, bn))
    return out


def ring_distance(i: int, seeds: list[int], P: int) -> int:
    """Steps around the ring of P sectors from sector i to the nearest seed."""
    return min(min((i - s) % P, (s - i) % P) for s in seeds)


def wave_parents(P: int, seeds: list[int]) -> dict[int, list[int]]:
    """For every sector that is not a seed, the neighbours it starts from: those one
    step nearer a seed (one, or two where waves from both sides meet). A sector's
    start then depends on the seeds alone, not on which worker finished first."""
    if not seeds or any(not 0 <= s < P for s in seeds):
        raise ValueError(f"seed partitions must be in [0, {P}), got {seeds}")
    parents: dict[int, list[int]] = {}
    for i in range(P):
        g = ring_distance(i, seeds, P)
        if g == 0:
            continue
        near = {(i - 1) % P, (i + 1) % P}
        parents[i] = sorted(n for n in near if ring_distance(n, seeds, P) == g - 1)
    return parents


def turned_scores(
    robot: Robot, layers: Layers, src: int, P: int, n: int = 256, tau: float = 0.005, seed: int = 0
) -> np.ndarray:
    """Kinematic one-shot success (share within tau) of sector src's actor turned into
    every sector (the better of its joint-1 shifts), on n targets per sector: where the
    actor carries over and where the arm needs another configuration."""
    from star.kinematics.task_space import sample_targets
    from star.learning.envs import observation
    from star.pool import layers_forward

    out = np.zeros(P)
    for i in range(P):
        rng = np.random.default_rng([seed, i, 31])
        tar, _ = sample_targets(robot, P, i, n, rng)
        q0 = robot.sample_q(n, rng)
        obs = observation(q0, robot.fk(q0), tar)
        for beta in joint_shifts(robot, src, i, P):
            turned = turn_layers(layers, robot.dof, sector_angle(src, i, P), beta)
            q = robot.clip_q(layers_forward(turned, obs))
            ok = float(np.mean(np.linalg.norm(robot.fk(q) - tar, axis=1) <= tau))
            out[i] = max(out[i], ok)
    return out


__all__ = [
    "joint1_yaw_sign",
    "joint_shifts",
    "ring_distance",
    "sector_angle",
    "turn_actor",
    "turn_layers",
    "turned_scores",
    "wave_parents",
    "widen_layers",
]
