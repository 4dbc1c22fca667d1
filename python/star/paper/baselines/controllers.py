"""The baselines' controllers: the relative networks run by star.deploy.runtime.Controller, one
network for the memory-rich baseline and one per partition for the heuristic, their sizes,
and the kinematic rollout their checks share (see star.paper.baselines)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from star.deploy.runtime import RELATIVE, Controller, Network
from star.hardware.sizing import DESIGN_BYTES, layer_sizes, max_hidden_width
from star.kinematics.task_space import partition_of
from star.layers import Layers
from star.learning.envs import observation
from star.learning.episode import rollout
from star.learning.physics import core_network
from star.learning.transfer import turn_actor

if TYPE_CHECKING:
    from star.kinematics.robots import Robot

MEMORY_RICH_BYTES = 1024 * 1024  # the paper's "up to 1 MB" network (read as 1 MiB)
RELATIVE_MAX_STEP = 0.25  # rad, the largest joint change per inference of every relative net
RELATIVE_STEPS = 50  # inferences per task of every relative net, in training and at run time


def partition_network(robot: Robot, layers: Layers, i: int, P: int) -> Layers:
    """The heuristic's relative network of partition i of P: the partition-0 network
    turned into sector i (star.learning.transfer; a joint change needs no output shift). Valid
    where `layers` was trained with starts in partition 0 of P' <= P, P' dividing P
    (the turned start region then covers partition i)."""
    if P == 1 or i == 0:
        return layers
    return turn_actor(robot, layers, 0, i, P, relative=True)


def kinematic_rollout(
    robot: Robot,
    layers: Layers,
    max_step: float,
    q0: np.ndarray,
    tar: np.ndarray,
    steps: int,
    tau: float = 0.005,
    partitions: int = 1,
) -> np.ndarray:
    """Final distances (m) of a relative network run kinematically for up to `steps`
    (star.learning.episode.rollout), in the float32 arithmetic the runtime deploys.

    partitions > 1: the heuristic's switching; `layers` is the network of partition 0
    and each step runs the network of the partition the end effector is in
    (`partition_network`)."""
    nets: dict[int, Any] = {}

    def net(i: int) -> Any:
        if i not in nets:
            nets[i] = core_network(partition_network(robot, layers, i, partitions), "fp32")
        return nets[i]

    def step(q: np.ndarray, p: np.ndarray, t: np.ndarray) -> np.ndarray:
        part = np.zeros(len(q), np.int64) if partitions == 1 else partition_of(p, partitions)
        out = np.empty_like(q)
        for i in np.unique(part):
            rows = part == i
            dq = net(int(i)).forward(observation(q[rows], p[rows], t[rows]).astype(np.float32))
            out[rows] = robot.clip_q(q[rows] + np.clip(dq, -max_step, max_step))
        return out

    return rollout(step, robot.fk, q0, tar, steps, tau)[1]


def memory_rich_shape(
    dof: int, precision: str, budget: int = MEMORY_RICH_BYTES
) -> list[tuple[int, int]]:
    """Layer sizes of the largest 4 x [K] tanh network within `budget` bytes."""
    return layer_sizes(dof, max_hidden_width(budget, dof, precision))


def heuristic_bytes(P: int, floor_bytes: int, total: int = MEMORY_RICH_BYTES) -> int:
    """Per-network budget of the heuristic at P partitions: total / P, never below
    `floor_bytes` (STAR's per-actor size at the design point), so the sizes fall
    from total / 8 to the floor as P grows (paper IV-B: 128 KB -> 8 KB, DRV90L)."""
    return max(total // int(P), int(floor_bytes))


def heuristic_width(robot: Robot, P: int, precision: str = "fp32") -> int:
    """K of the heuristic's networks at P partitions (heuristic_bytes with STAR's
    design-point size as the floor)."""
    floor = DESIGN_BYTES.get(robot.name, {}).get(precision, 0)
    return max_hidden_width(heuristic_bytes(P, floor), robot.dof, precision)


def memory_rich_controller(
    robot: Robot,
    layers: Layers,
    meta: dict[str, Any],
    precision: str = "fp32",
    accelerator: Any = None,
    budget: int = MEMORY_RICH_BYTES,
    max_inferences: int = RELATIVE_STEPS,
    **kw: Any,
) -> Controller:
    """One relative network for every step; charged as the full `budget`-byte network."""
    shape = memory_rich_shape(robot.dof, precision, budget)
    net = Network(
        key=f"memrich/{precision}",
        layers=layers,
        precision=precision,
        mapping=RELATIVE,
        accounting_sizes=shape,
        max_step=float(meta["max_step"]),
        note=(
            "accuracy and accounting from the same network"
            if int(meta["K"]) == shape[1][0]
            else f"accuracy from a K={meta['K']} stand-in; accounting for K={shape[1][0]}"
        ),
    )

    def chooser(target: np.ndarray, current: np.ndarray) -> tuple[Network, int]:
        return net, 0

    return Controller(
        robot,
        chooser,
        kw.pop("P", 1),
        accelerator=accelerator,
        max_inferences=max_inferences,
        name="memory-rich",
        **kw,
    )


def heuristic_controller(
    robot: Robot,
    layers: Layers,
    meta: dict[str, Any],
    P: int,
    precision: str = "fp32",
    accelerator: Any = None,
    max_inferences: int = RELATIVE_STEPS,
    **kw: Any,
) -> Controller:
    """P relative networks, its own: the current partition's drives each step (Fig. 2b).

    `layers` is the stored partition-0 network (``--kind heuristic-ppo``, trained at
    meta["partitions"], which must divide P); partition i's is it turned into sector i
    (``partition_network``), loaded over SPI each time the end effector enters i.
    """
    trained_at = int(meta.get("partitions", 0))
    if trained_at < 1 or P % trained_at:
        raise ValueError(
            f"a heuristic network trained at P = {trained_at} cannot serve P = {P} "
            "(its turned start region covers a partition only where its P divides P)"
        )
    nets: dict[int, Network] = {}

    def chooser(target: np.ndarray, current: np.ndarray) -> tuple[Network, int]:
        i = int(partition_of(current, P))
        net = nets.get(i)
        if net is None:
            net = nets[i] = Network(
                key=f"heuristic-P{P}/p{i}/{precision}",
                layers=partition_network(robot, layers, i, P),
                precision=precision,
                mapping=RELATIVE,
                max_step=float(meta["max_step"]),
            )
        return net, i

    return Controller(
        robot,
        chooser,
        P,
        accelerator=accelerator,
        max_inferences=max_inferences,
        name=f"heuristic-P{P}",
        **kw,
    )


def relative_controller(
    robot: Robot,
    layers: Layers,
    meta: dict[str, Any],
    P: int,
    precision: str = "fp32",
    accelerator: Any = None,
    max_inferences: int = RELATIVE_STEPS,
    **kw: Any,
) -> Controller:
    """A single relative network charged at its own size (Fig. 8's relative mapping)."""
    net = Network(
        key=f"relative/{precision}",
        layers=layers,
        precision=precision,
        mapping=RELATIVE,
        max_step=float(meta["max_step"]),
    )

    def chooser(target: np.ndarray, current: np.ndarray) -> tuple[Network, int]:
        return net, 0

    return Controller(
        robot,
        chooser,
        P,
        accelerator=accelerator,
        max_inferences=max_inferences,
        name="relative",
        **kw,
    )
