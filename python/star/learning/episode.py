"""A reach task's closed loop, written once: infer, move, measure, and again while the
flange is farther than tau from the target, at most max_inferences times.

* `run_episode`: one task in MuJoCo physics. Each inference's motion is `physics_step`
  (the command clipped to the joint limits, the PD servo settled on it, the flange
  measured), the step star.learning.envs.ReachEnv takes for an outside agent. Used by
  star.learning.physics (training's acceptance check, `star eval`), star.deploy.runtime
  (the Controller; its accelerator accounting lives in the act it passes) and
  star.deploy.render (the motion filmed instead of settled).
* `rollout`: a batch of tasks kinematically (the arm taken to reach each command: FK),
  NumPy or torch. Used by star.deploy.policy (PoolPolicy.reach), the baselines' checks
  (star.paper.baselines.kinematic_rollout) and training's (star.learning.actor).

What an inference is (which network, which arithmetic, what it costs) is the caller's
`act` / `step`; the loop owns the order, the stopping rule and the counts.

Units: metres, radians, simulated seconds.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    import mujoco

    from star.kinematics.robots import Robot

#: act(q (dof,) rad, p (3,) m, target (3,) m) -> joint command (dof,) rad, not yet clipped
Act = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]
#: move(clipped command (dof,) rad) -> simulated seconds the arm moved (inf: not settled)
Move = Callable[[np.ndarray], float]
#: step(q (M, dof) rad, p (M, 3) m, targets (M, 3) m) -> next joints (M, dof) rad, clipped
Step = Callable[[Any, Any, Any], Any]


@dataclass
class Episode:
    """One physics task as it went: where the flange was and how long the arm moved."""

    start: np.ndarray  # flange at the start (3,), m
    start_distance: float  # its distance to the target, m
    positions: list[np.ndarray] = field(default_factory=list)  # flange after each inference
    distances: list[float] = field(default_factory=list)  # distance after each inference, m
    #: simulated seconds the servo moved, summed; a move that did not settle counts as
    #: the whole settle_seconds it was given
    sim_seconds: float = 0.0

    @property
    def inferences(self) -> int:
        return len(self.distances)

    @property
    def final_distance(self) -> float:
        """Distance (m) after the last inference (the start's if there was none)."""
        return self.distances[-1] if self.distances else self.start_distance


def physics_step(
    robot: Robot,
    data: mujoco.MjData,
    target: np.ndarray,
    q_cmd: np.ndarray,
    settle_seconds: float,
    move: Move | None = None,
) -> tuple[float, np.ndarray, float]:
    """One inference's motion: q_cmd (rad) clipped to the joint limits, the PD servo
    settled on it (Robot.settle, at most settle_seconds simulated) or `move` run on it.
    Returns (simulated seconds, math.inf if the arm was not still; the flange (3,), m;
    its distance to target, m)."""
    q = robot.clip_q(q_cmd)
    s = robot.settle(data, q, max_seconds=settle_seconds) if move is None else move(q)
    p = robot.ee_pos(data)
    return s, p, float(np.linalg.norm(p - target))


def run_episode(
    robot: Robot,
    data: mujoco.MjData,
    target: np.ndarray,
    act: Act,
    max_inferences: int,
    tau: float,
    settle_seconds: float,
    *,
    infer_first: bool = False,
    move: Move | None = None,
) -> Episode:
    """One reach task in MuJoCo physics from data's current state (data is moved).

    Each inference: act on the arm's joints, flange and the target (m), then
    physics_step; the task ends once the flange is within tau (m) of the target or after
    max_inferences. infer_first: the first inference runs even when the arm starts
    within tau (one-shot success counts it: the evaluation); else such a task is done
    with none (the runtime: nothing to do)."""
    p = robot.ee_pos(data)
    ep = Episode(start=p, start_distance=float(np.linalg.norm(p - target)))
    d = ep.start_distance
    for k in range(max_inferences):
        if d <= tau and (k > 0 or not infer_first):
            break
        q_cmd = act(robot.joint_angles(data), p, target)
        s, p, d = physics_step(robot, data, target, q_cmd, settle_seconds, move)
        ep.positions.append(p)
        ep.distances.append(d)
        ep.sim_seconds += s if math.isfinite(s) else settle_seconds
    return ep


def _distance(p: Any, tar: Any) -> Any:
    if isinstance(p, np.ndarray):
        return np.linalg.norm(p - tar, axis=1)
    return (p - tar).norm(dim=-1)


def rollout(
    step: Step,
    fk: Callable[[Any], Any],
    q0: Any,
    targets: Any,
    steps: int,
    tau: float,
    *,
    infer_first: bool = False,
    gather: bool = True,
) -> tuple[Any, Any, Any]:
    """The closed loop kinematically, for N tasks at once (NumPy float64 or torch).

    q0 (N, dof) rad start joints (not changed), targets (N, 3) m, fk: joints -> flange
    (m). At most `steps` times, the tasks still farther than tau (m) take one inference
    (`step`) and move there exactly (fk). infer_first: the first inference runs for
    every task (as run_episode's). gather: step sees only the tasks still running (their
    rows gathered); else it sees the whole batch and the finished tasks keep their joints
    (one call of fixed shape per step, as batched torch checks want). Returns (q (N,
    dof) rad, distance (N,) m, inferences (N,))."""
    q = np.array(q0, dtype=np.float64) if isinstance(q0, np.ndarray) else q0.clone()
    p = fk(q)
    d = _distance(p, targets)
    used = _counts(q)
    for k in range(steps):
        live = (d > tau) | (k == 0 and infer_first)
        if not live.any():
            break
        if gather:
            q[live] = step(q[live], p[live], targets[live])
            p[live] = fk(q[live])
        else:
            q = _where(live[:, None], step(q, p, targets), q)
            p = fk(q)
        d = _distance(p, targets)
        used += live
    return q, d, used


def _counts(q: Any) -> Any:
    # one inference count per task, in q's kind of array
    if isinstance(q, np.ndarray):
        return np.zeros(len(q), np.int64)
    import torch

    return torch.zeros(len(q), dtype=torch.long, device=q.device)


def _where(mask: Any, a: Any, b: Any) -> Any:
    if isinstance(mask, np.ndarray):
        return np.where(mask, a, b)
    import torch

    return torch.where(mask, a, b)


__all__ = ["Act", "Episode", "Move", "Step", "physics_step", "rollout", "run_episode"]
