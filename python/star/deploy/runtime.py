"""The online phase of STAR (paper Fig. 4, steps 1-4; III-D): the control loop.

For a target (x, y, z), metres:

1. validate it against the fitted spherical task space (UnreachableTargetError);
2. pick the network (STAR: the weight selector on the *target*, ``WeightPool.select``);
3. load it into the emulated accelerator's SRAM unless it is already resident;
4. infer on the Eq. (2) observation (``star.learning.envs.observation``), fp32 or int16;
5. drive the PD position servo in MuJoCo physics until the arm settles
   (``Robot.settle``), observe, and infer again, until d <= tau or
   ``max_inferences``.

The same loop runs the two baselines (``star.paper.baselines``): a *relative*
network outputs a joint change added to the current joints; the memory-rich
one is a single network chosen for every step; the heuristic one picks the
network of the partition the end effector is *in* (Fig. 2b), so crossing
partitions loads a new network.

Every task returns a :class:`TaskTrace` with the accelerator's accounting
(loads, bytes, MACs, time and energy split into load / compute / activation),
the simulated seconds the arm took to settle (physical motion time) and the
host wall time. :meth:`Controller.run` runs tasks back to back: the arm starts
each task where the previous one stopped, and the SRAM keeps whatever network
was resident, as hardware would.

Nothing here computes a cost or quantises a weight: the accelerator is the C++
emulator ``star._core.Accelerator`` (built by ``star.hardware.accelerator.make_accelerator``
from a spec file), int16 networks come from ``star.hardware.quantize.quantize``, and
outputs from the core's ``Fp32Network`` / ``Int16Network``. :func:`replay`
re-costs a recorded run under another spec by replaying its load / infer calls
on a fresh core accelerator.

Units: metres, radians, bytes, nanoseconds, picojoules, seconds.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from star import _core
from star.hardware.accelerator import make_accelerator
from star.layers import Layers
from star.learning.envs import (
    calibration_observations,
    check_start_q,
    check_task_settings,
    observation,
)

ABSOLUTE = "absolute"
RELATIVE = "relative"
PRECISIONS = ("fp32", "int16")
#: what accounts every trace (TaskTrace.backend)
BACKEND = "star._core.Accelerator (C++ emulator)"

__all__ = [
    "ABSOLUTE",
    "BACKEND",
    "RELATIVE",
    "Controller",
    "MissingPartitionError",
    "check_pool_robot",
    "Network",
    "TaskTrace",
    "Usage",
    "make_accelerator",
    "replay",
    "summarize",
]


# --------------------------------------------------------------------------- networks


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
    z = [(np.zeros((o, i), np.float32), np.zeros(o, np.float32)) for i, o in sizes]
    return _core.Fp32Network(z, tag)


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

    :meth:`compute_net` is the core network that computes the outputs (an
    ``Fp32Network``, or for int16 ``star.hardware.quantize.quantize(layers, calib).to_core()``);
    :meth:`charged_net` the one the accelerator charges and keeps resident (the
    same object unless the network is a stand-in). Both are built once: the
    accelerator tracks residency by the core network's id.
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
        if self.precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {PRECISIONS}, got {self.precision!r}")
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
            if self.precision == "int16":
                if self.calib is None:
                    raise ValueError(
                        f"network {self.key}: int16 needs calibration observations (calib)"
                    )
                from star.hardware.quantize import quantize

                self._compute = quantize(self.layers, self.calib).to_core(self.key)
            else:
                self._compute = _core.Fp32Network(self.layers, self.key)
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


# --------------------------------------------------------------------------- accounting


@dataclass
class Usage:
    """Sum of the core's Reports over a run of calls, plus the network-load count.

    ``report`` is a ``star._core.Report`` (its ``loads`` are SPI *bursts*, one per
    SRAM tile). ``loads`` counts *network loads*: each time a network's weights
    cross the SPI link (a resident network's first load, or a streamed network's
    pass on every inference), i.e. the call's bytes_loaded / the network's bytes.
    Every other field reads through to the summed report.
    """

    report: Any = field(default_factory=_core.Report)
    loads: int = 0

    def add(self, r: Any, charged: Any) -> Any:
        """Add the core Report `r` of a call on core network `charged`; returns r."""
        self.report = self.report + r
        self.loads += int(r.bytes_loaded) // int(charged.param_bytes)
        return r

    @property
    def bursts(self) -> int:
        return int(self.report.loads)

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_") or name in ("report", "loads"):
            raise AttributeError(name)
        return getattr(self.report, name)


def replay(
    calls: Sequence[tuple[str, Network | None]], accelerator: Any, cold: bool = False
) -> Usage:
    """Total accounting of a recorded call sequence on `accelerator` (a star._core
    Accelerator, e.g. ``make_accelerator(spec, spi_ns_per_transfer=...)``).

    The SRAM is emptied first. Each ("load", net) is ``accelerator.load`` and each
    ("infer", net) ``accelerator.account(net, 1)`` on the network's charged core
    network: outputs are not needed and the accounting does not depend on input
    values. ("task", None) entries mark the start of a task; with ``cold`` the
    SRAM is emptied there (no residency carried from one task to the next).
    """
    accelerator.evict()
    tot = Usage()
    for op, net in calls:
        if op == "task" or net is None:
            if cold:
                accelerator.evict()
            continue
        c = net.charged_net()
        tot.add(accelerator.load(c) if op == "load" else accelerator.account(c, 1), c)
    return tot


# --------------------------------------------------------------------------- traces


@dataclass
class TaskTrace:
    """What one reach task cost and achieved."""

    target: list[float]
    success: bool
    final_distance_m: float
    inferences: int
    loads: int  # network loads (see Usage)
    bursts: int  # SPI bursts (the core Report's loads: one per SRAM tile)
    bytes_loaded: int
    macs: int
    load_ns: float
    compute_ns: float
    activation_ns: float
    load_pj: float
    compute_pj: float
    activation_pj: float
    static_pj: float
    motion_s: float  # simulated seconds the servo took to settle, summed over steps
    wall_s: float  # host seconds for the whole task (inference + physics)
    host_infer_s: float  # host seconds spent in inference calls only
    start_partition: int
    target_partition: int
    partitions_visited: list[int]
    networks: list[str]
    backend: str  # the accelerator that accounted it, and its spec

    @property
    def accel_ns(self) -> float:
        return self.load_ns + self.compute_ns + self.activation_ns

    @property
    def energy_pj(self) -> float:
        return self.load_pj + self.compute_pj + self.activation_pj + self.static_pj

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["accel_ns"] = self.accel_ns
        d["energy_pj"] = self.energy_pj
        return d


def summarize(traces: Sequence[TaskTrace]) -> dict[str, float]:
    """Totals and rates over a run of tasks."""
    n = len(traces)
    if n == 0:
        return {"tasks": 0}
    tot = {
        k: float(sum(getattr(t, k) for t in traces))
        for k in (
            "inferences",
            "loads",
            "bursts",
            "bytes_loaded",
            "macs",
            "load_ns",
            "compute_ns",
            "activation_ns",
            "load_pj",
            "compute_pj",
            "activation_pj",
            "static_pj",
            "motion_s",
            "wall_s",
            "host_infer_s",
        )
    }
    tot["accel_ns"] = tot["load_ns"] + tot["compute_ns"] + tot["activation_ns"]
    tot["energy_pj"] = tot["load_pj"] + tot["compute_pj"] + tot["activation_pj"] + tot["static_pj"]
    tot["tasks"] = n
    tot["success_rate"] = float(np.mean([t.success for t in traces]))
    tot["median_distance_m"] = float(np.median([t.final_distance_m for t in traces]))
    return tot


# --------------------------------------------------------------------------- controller

#: chooser(target_xyz, current_xyz) -> (network, partition index it belongs to)
Chooser = Callable[[np.ndarray, np.ndarray], tuple[Network, int]]


class Controller:
    """Target -> network -> accelerator -> PD servo in MuJoCo, until d <= tau.

    Build STAR's with :meth:`from_pool`; the baselines build theirs in
    star.paper.baselines with their own chooser. ``P`` is the partition count used to
    label the start / target / visited partitions in the traces.
    """

    def __init__(
        self,
        robot: Any,
        chooser: Chooser,
        P: int,
        accelerator: Any = None,
        tau: float = 0.005,
        max_inferences: int = 15,
        settle_seconds: float = 3.0,
        bounds: Any = None,
        name: str = "star",
    ) -> None:
        from star.kinematics.task_space import fit_task_space

        if max_inferences < 1:
            raise ValueError(f"max_inferences must be >= 1, got {max_inferences}")
        check_task_settings(tau, settle_seconds)
        self.robot = robot
        self.chooser = chooser
        self.P = int(P)
        #: a star._core.Accelerator (star.hardware.accelerator.make_accelerator; default star-paper)
        self.acc = accelerator if accelerator is not None else make_accelerator()
        self.tau = float(tau)
        self.max_inferences = int(max_inferences)
        self.settle_seconds = float(settle_seconds)
        self.bounds = bounds if bounds is not None else fit_task_space(robot)
        self.name = name
        self.data = robot.new_data()
        self._qadr = np.array([int(robot.model.joint(n).qposadr[0]) for n in robot.joint_names])
        # Every accelerator call made, in order: ("load" | "infer", network). Replaying
        # it against another spec (:func:`replay`) re-costs a run without the physics.
        self.calls: list[tuple[str, Network | None]] = []
        # (target, ee position) seen by each inference, in order: enough to re-derive
        # the calls of any chooser that depends only on them (the heuristic's does).
        self.inference_states: list[tuple[np.ndarray, np.ndarray]] = []

    # ---- STAR ------------------------------------------------------------------------
    @classmethod
    def from_pool(
        cls,
        robot: Any,
        pool: Any,
        accelerator: Any = None,
        precision: str | None = None,
        **kw: Any,
    ) -> Controller:
        """STAR: the weight selector (pool.select) picks the target's actor; absolute
        mapping.

        precision: deploy the pool's float actors at "fp32" or "int16" (default:
        the pool's own precision). A target whose partition is not in a partial
        pool raises MissingPartitionError.
        """
        from star.kinematics.task_space import SphericalBounds

        check_pool_robot(pool, robot)
        prec = precision or pool.precision
        P = pool.P
        cache: dict[int, Network] = {}

        def chooser(target: np.ndarray, current: np.ndarray) -> tuple[Network, int]:
            key = int(pool.select(target))
            i = key % P
            if str(i) not in pool.meta["partitions"]:
                raise MissingPartitionError(
                    f"partition {i} of {P} is not trained in pool {pool.path} "
                    f"({len(pool.finished())} of {P} finished)"
                )
            net = cache.get(key)
            if net is None:
                name = f"p{i}" if key < P else f"p{i}.inner"
                net = cache[key] = Network(
                    key=f"{pool.path.name}/{name}/{prec}", layers=pool.actor(key), precision=prec
                )
            return net, i

        bounds = None
        ts = pool.meta.get("task_space")
        if isinstance(ts, dict) and "r_min" in ts:
            try:
                bounds = SphericalBounds.from_dict(ts)
            except TypeError:
                bounds = None
        return cls(robot, chooser, P, accelerator=accelerator, bounds=bounds, **kw)

    # ---- the loop --------------------------------------------------------------------
    def calibration_obs(self, n: int = 512, seed: int = 12345) -> np.ndarray:
        """Eq. (2) observations from the whole task space (int16 calibration):
        start and target configurations uniform in the joint limits."""
        if getattr(self, "_calib", None) is None:
            self._calib = calibration_observations(self.robot, n, seed)
        return self._calib

    def reset_arm(self, q: np.ndarray | None = None) -> None:
        """Put the arm at rest at q (rad, within the joint limits; default: home). A
        refused q leaves the arm where it was."""
        if q is not None:
            q = check_start_q(self.robot, q, "q_start")
        self.data = self.robot.new_data(q)

    def reach(
        self, target: Sequence[float] | np.ndarray, q_start: np.ndarray | None = None
    ) -> TaskTrace:
        """Run one task to ``target`` (metres) from the arm's current state (or q_start)."""
        from star.kinematics.task_space import partition_of

        robot = self.robot
        tar = np.asarray(target, dtype=np.float64).reshape(3)
        self.bounds.check(tar)
        if q_start is not None:
            self.reset_arm(q_start)
        self.calls.append(("task", None))
        t0 = time.perf_counter()
        lo, hi = robot.joint_limits
        use = Usage()
        host_inf = 0.0
        motion = 0.0
        p = robot.ee_pos(self.data)
        start_part = int(partition_of(p, self.P))
        visited = [start_part]
        nets: list[str] = []
        d = float(np.linalg.norm(p - tar))
        k = 0
        while k < self.max_inferences and d > self.tau:
            net, part = self.chooser(tar, p)
            if not nets or nets[-1] != net.key:
                nets.append(net.key)
            if net.precision == "int16" and net.calib is None:
                net.calib = self.calibration_obs()
            q = np.asarray(self.data.qpos[self._qadr], dtype=np.float64)
            obs = observation(q[None], p[None], tar[None]).astype(np.float32)
            compute, charged = net.compute_net(), net.charged_net()
            ti = time.perf_counter()
            use.add(self.acc.load(charged), charged)
            if compute is charged:
                y, r = self.acc.infer(compute, obs)
            else:  # a stand-in computes with its small layers, is charged for its full shape
                y, r = compute.forward(obs), self.acc.account(charged, obs.shape[0])
            use.add(r, charged)
            host_inf += time.perf_counter() - ti
            self.calls += [("load", net), ("infer", net)]
            self.inference_states.append((tar, p.copy()))
            y = np.asarray(y, dtype=np.float64).reshape(-1)
            if net.mapping == RELATIVE:
                if net.max_step is not None:
                    y = np.clip(y, -net.max_step, net.max_step)
                q_cmd = np.clip(q + y, lo, hi)
            else:
                q_cmd = np.clip(y, lo, hi)
            s = robot.settle(self.data, q_cmd, max_seconds=self.settle_seconds)
            motion += s if math.isfinite(s) else self.settle_seconds
            k += 1
            p = robot.ee_pos(self.data)
            d = float(np.linalg.norm(p - tar))
            cur = int(partition_of(p, self.P))
            if cur != visited[-1]:
                visited.append(cur)
        return TaskTrace(
            target=tar.tolist(),
            success=d <= self.tau,
            final_distance_m=d,
            inferences=k,
            loads=use.loads,
            bursts=use.bursts,
            bytes_loaded=int(use.bytes_loaded),
            macs=int(use.macs),
            load_ns=use.load_ns,
            compute_ns=use.compute_ns,
            activation_ns=use.activation_ns,
            load_pj=use.load_pj,
            compute_pj=use.compute_pj,
            activation_pj=use.activation_pj,
            static_pj=use.static_pj,
            motion_s=motion,
            wall_s=time.perf_counter() - t0,
            host_infer_s=host_inf,
            start_partition=start_part,
            target_partition=int(partition_of(tar, self.P)),
            partitions_visited=visited,
            networks=nets,
            backend=f"{BACKEND}, spec {self.acc.spec.name}",
        )

    def run(self, targets: np.ndarray, starts: np.ndarray | None = None) -> list[TaskTrace]:
        """Tasks back to back. Without ``starts`` each task begins where the last ended;
        SRAM residency carries over either way."""
        targets = np.asarray(targets, dtype=np.float64).reshape(-1, 3)
        out = []
        for j, t in enumerate(targets):
            out.append(self.reach(t, None if starts is None else starts[j]))
        return out


def check_pool_robot(pool: Any, robot: Any) -> None:
    """PoolError (a ValueError) unless `robot` is the arm `pool` was made for
    (WeightPool.robot: the same file or name, end effector, locks and DoF): the actors of
    another arm would fail far from the cause, or answer nonsense."""
    pool.robot(robot, check_model=False)


class MissingPartitionError(LookupError):
    """A target falls in a partition a partial weight pool has not trained."""
