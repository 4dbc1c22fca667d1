"""A weight pool deployed at one precision, and the networks deployment runs.

`DeployedPool(pool, precision)` is the one place that picks the actor of a target (the
weight selector, WeightPool.select: a partition's actor, or its inner actor), refuses a
partition a partial pool has not trained (MissingPartitionError), builds that actor at
fp32 or int16 and keeps it: as a :class:`Network` for the accelerator
(star.deploy.runtime.Controller) and as the host's obs -> joint targets function
(star.learning.physics.policy: `star eval`, star.deploy.policy, star.deploy.render).

A :class:`Network` is one network as the accelerator runs it: its layers, precision,
mapping (absolute joint targets, STAR; relative joint changes, the baselines) and the
star._core network that computes it and the one the accelerator is charged for.

Units: metres, radians, bytes.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from star import _core
from star.hardware.sizing import check_precision
from star.layers import Layers
from star.learning.envs import calibration_observations
from star.learning.physics import Policy, core_network, policy
from star.pool import WeightPool

if TYPE_CHECKING:
    from star.kinematics.robots import Robot

ABSOLUTE = "absolute"
RELATIVE = "relative"


class MissingPartitionError(LookupError):
    """A target falls in a partition a partial weight pool has not trained."""


def check_pool_robot(pool: WeightPool, robot: Robot) -> None:
    """PoolError (a ValueError) unless `robot` is the arm `pool` was made for
    (WeightPool.robot: the same file or name, end effector, locks and DoF): the actors of
    another arm would fail far from the cause, or answer nonsense."""
    pool.robot(robot, check_model=False)


def _placeholder(sizes: Sequence[tuple[int, int]], precision: str, tag: str) -> Any:
    """A core network of the given (in, out) layer shape with zero weights.

    It is only ever charged (``Accelerator.load`` / ``account``), never asked for
    outputs: the accelerator's costs depend on the shape and precision alone.
    """
    if precision == "int16":
        z = [(np.zeros((o, i), np.int16), np.zeros(o, np.int16)) for i, o in sizes]
        n = len(z)
        hidden = int(_core.HIDDEN_FRAC)
        return _core.Int16Network(z, [hidden] * n, [hidden] * n, hidden, hidden, tag)
    z32 = [(np.zeros((o, i), np.float32), np.zeros(o, np.float32)) for i, o in sizes]
    return _core.Fp32Network(z32, tag)


@dataclass(eq=False)
class Network:
    """One deployable network.

    layers: the weights that compute the outputs, [(W (out, in), b (out,))].
    mapping: ``"absolute"`` (outputs are target joint angles, STAR) or
      ``"relative"`` (outputs are joint changes added to the current joints).
    accounting_sizes: (in, out) per layer charged to the accelerator. None means
      the shape of ``layers``. A baseline whose full-size network was not trained
      (the memory-rich 1 MiB one) computes with a smaller stand-in and is charged
      for the full shape, on a zero-weight core network of that shape; ``note``
      says so.
    max_step: for relative networks, the largest joint change per step (rad),
      applied by clipping each output.

    :meth:`compute_net` is the core network that computes the outputs
    (star.learning.physics.core_network: an ``Fp32Network``, or for int16 the actor
    quantised on ``calib``); :meth:`charged_net` the one the accelerator charges and
    keeps resident (the same object unless the network is a stand-in). Both are built
    once: the accelerator tracks residency by the core network's id.
    """

    key: str
    layers: Layers
    precision: str = "fp32"
    mapping: str = ABSOLUTE
    accounting_sizes: list[tuple[int, int]] | None = None
    max_step: float | None = None
    note: str = ""
    #: observations (N, in) that calibrate the int16 input / output formats
    #: (star.hardware.quantize.quantize); the Controller fills it from the robot if None.
    calib: np.ndarray | None = field(default=None, repr=False)
    _compute: Any = field(default=None, repr=False)
    _charged: Any = field(default=None, repr=False)

    def __post_init__(self) -> None:
        check_precision(self.precision)
        if self.mapping not in (ABSOLUTE, RELATIVE):
            raise ValueError(f"mapping must be absolute or relative, got {self.mapping!r}")
        if not self.layers:
            raise ValueError("a network needs at least one layer")

    @property
    def stand_in(self) -> bool:
        return self.accounting_sizes is not None

    @property
    def sizes(self) -> list[tuple[int, int]]:
        """(in, out) per layer as charged (accounting_sizes, else the layers' shape)."""
        if self.accounting_sizes is not None:
            return [(int(i), int(o)) for i, o in self.accounting_sizes]
        return [(int(W.shape[1]), int(W.shape[0])) for W, _ in self.layers]

    @property
    def input_dim(self) -> int:
        return int(self.layers[0][0].shape[1])

    def compute_net(self) -> Any:
        """The core network that computes this network's outputs."""
        if self._compute is None:
            if self.precision == "int16" and self.calib is None:
                raise ValueError(
                    f"network {self.key}: int16 needs calibration observations (calib)"
                )
            self._compute = core_network(self.layers, self.precision, self.calib, self.key)
        return self._compute

    def charged_net(self) -> Any:
        """The core network the accelerator is charged for (and keeps resident)."""
        if self._charged is None:
            if self.stand_in:
                self._charged = _placeholder(self.sizes, self.precision, self.key)
            else:
                self._charged = self.compute_net()
        return self._charged

    def _shape_net(self) -> Any:
        # A network of the charged shape and precision, for the size properties: the
        # charged one, or (an int16 network not calibrated yet) a zero-weight one.
        if self._charged is None and self.precision == "int16" and self.calib is None:
            return _placeholder(self.sizes, self.precision, self.key)
        return self.charged_net()

    @property
    def params(self) -> int:
        return int(self._shape_net().num_params)

    @property
    def nbytes(self) -> int:
        """Bytes the accelerator must hold: weights + biases at the deployed precision."""
        return int(self._shape_net().param_bytes)

    @property
    def macs(self) -> int:
        return int(self._shape_net().macs)

    @property
    def activations(self) -> int:
        return int(self._shape_net().activations)


class DeployedPool:
    """`pool`'s actors at `precision` ("fp32" or "int16"; default the pool's own),
    each chosen by the weight selector, built on first use and kept.

    robot: the arm to run them on, checked against the pool (check_pool_robot); default
    the pool's own (WeightPool.robot).
    """

    def __init__(
        self, pool: WeightPool, precision: str | None = None, robot: Robot | None = None
    ) -> None:
        self.precision = check_precision(precision or pool.precision)
        if robot is None:
            robot = pool.robot()
        else:
            check_pool_robot(pool, robot)
        self.pool, self.robot, self.P = pool, robot, pool.P
        self._layers: dict[int, Layers] = {}
        self._networks: dict[int, Network] = {}
        self._policies: dict[int, Policy] = {}
        self._calib: np.ndarray | None = None

    def key(self, xyz: np.ndarray) -> int:
        """The actor key of one target (m): its partition i, or P + i for the inner
        actor (WeightPool.select); MissingPartitionError where i is not trained."""
        key = int(self.pool.select(xyz))
        self._check_trained(key)
        return key

    def _check_trained(self, key: int) -> None:
        i = key % self.P
        if str(i) not in self.pool.meta["partitions"]:
            raise MissingPartitionError(
                f"partition {i} of {self.P} is not trained in pool {self.pool.path} "
                f"({len(self.pool.finished())} of {self.P} finished)"
            )

    def layers(self, key: int) -> Layers:
        """The float actor of key, [(W, b)] (read from the pool once)."""
        if key not in self._layers:
            self._check_trained(key)
            self._layers[key] = self.pool.actor(key)
        return self._layers[key]

    def network(self, key: int) -> Network:
        """The actor of key as the accelerator runs it (named pool/p<i>[.inner]/precision;
        int16 quantised on the runtime's calibration observations)."""
        if key not in self._networks:
            i = key % self.P
            name = f"p{i}" if key < self.P else f"p{i}.inner"
            self._networks[key] = Network(
                key=f"{self.pool.path.name}/{name}/{self.precision}",
                layers=self.layers(key),
                precision=self.precision,
                calib=self._calibration() if self.precision == "int16" else None,
            )
        return self._networks[key]

    def policy(self, key: int) -> Policy:
        """The actor of key as the host runs it, obs (N, n + 7) -> joint targets (N, n)
        rad: float64 reference arithmetic (fp32) or the fixed-point core (int16)."""
        if key not in self._policies:
            self._policies[key] = policy(self.robot, self.layers(key), self.precision)
        return self._policies[key]

    def _calibration(self) -> np.ndarray:
        # the observations every int16 actor of the runtime is quantised on
        if self._calib is None:
            self._calib = calibration_observations(self.robot)
        return self._calib


__all__ = [
    "ABSOLUTE",
    "RELATIVE",
    "DeployedPool",
    "MissingPartitionError",
    "Network",
    "check_pool_robot",
]
