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

import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, fields
from typing import TYPE_CHECKING, Any

import numpy as np

from star import _core
from star.deploy.deployed import (
    ABSOLUTE,
    RELATIVE,
    DeployedPool,
    MissingPartitionError,
    Network,
    check_pool_robot,
)
from star.hardware.accelerator import make_accelerator
from star.hardware.sizing import PRECISIONS
from star.kinematics.task_space import SphericalBounds, fit_task_space, partition_of
from star.learning.envs import (
    calibration_observations,
    check_start_q,
    check_task_settings,
    observation,
)
from star.learning.episode import Episode, run_episode
from star.pool import WeightPool

if TYPE_CHECKING:
    from star.kinematics.robots import Robot

#: what accounts every trace (TaskTrace.backend)
BACKEND = "star._core.Accelerator (C++ emulator)"

__all__ = [
    "ABSOLUTE",
    "BACKEND",
    "PRECISIONS",
    "RELATIVE",
    "SUMMED_FIELDS",
    "Controller",
    "Cost",
    "MissingPartitionError",
    "check_pool_robot",
    "Network",
    "TaskTrace",
    "Usage",
    "make_accelerator",
    "replay",
    "summarize",
]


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


# The summed fields of a TaskTrace (summarize), in the core's units: ns, pJ, bytes, s.
SUMMED_FIELDS = (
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


@dataclass(frozen=True)
class Cost:
    """The accelerator cost of a run in the core's units (ns, pJ, bytes), from summarize's
    totals or a core Report, and its report columns (ms, uJ, MB: star-bench's CSVs), so
    each cost field and its unit conversion is written once."""

    accel_ns: float
    load_ns: float
    compute_ns: float
    activation_ns: float
    energy_pj: float
    load_pj: float
    compute_pj: float
    activation_pj: float
    loads: int
    bytes_loaded: float

    @classmethod
    def from_summary(cls, s: dict[str, float]) -> Cost:
        """The cost in summarize(traces)'s totals."""
        return cls(
            **{f.name: s[f.name] for f in fields(cls) if f.name != "loads"},
            loads=int(s["loads"]),
        )

    @classmethod
    def from_report(cls, rep: Any) -> Cost:
        """The cost in a star._core Report (total_ns / total_pj: the accel and energy)."""
        return cls(
            accel_ns=rep.total_ns,
            load_ns=rep.load_ns,
            compute_ns=rep.compute_ns,
            activation_ns=rep.activation_ns,
            energy_pj=rep.total_pj,
            load_pj=rep.load_pj,
            compute_pj=rep.compute_pj,
            activation_pj=rep.activation_pj,
            loads=int(rep.loads),
            bytes_loaded=rep.bytes_loaded,
        )

    def columns(self) -> dict[str, float | int]:
        """The report's columns, in their order: ms, uJ, loads and MB loaded."""
        return {
            "accel_ms": self.accel_ns / 1e6,
            "load_ms": self.load_ns / 1e6,
            "compute_ms": self.compute_ns / 1e6,
            "act_ms": self.activation_ns / 1e6,
            "energy_uj": self.energy_pj / 1e6,
            "load_uj": self.load_pj / 1e6,
            "compute_uj": self.compute_pj / 1e6,
            "act_uj": self.activation_pj / 1e6,
            "loads": self.loads,
            "MB_loaded": self.bytes_loaded / 1e6,
        }


def summarize(traces: Sequence[TaskTrace]) -> dict[str, float]:
    """Totals and rates over a run of tasks (the SUMMED_FIELDS, accel_ns and energy_pj,
    tasks, success_rate, median_distance_m; Cost.from_summary reads the cost in it)."""
    n = len(traces)
    if n == 0:
        return {"tasks": 0}
    tot = {k: float(sum(getattr(t, k) for t in traces)) for k in SUMMED_FIELDS}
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
    label the start / target / visited partitions in the traces. A task is
    star.learning.episode.run_episode with this controller's inference (:meth:`_act`:
    choose, load, infer, account) as its act.
    """

    def __init__(
        self,
        robot: Robot,
        chooser: Chooser,
        P: int,
        accelerator: Any = None,
        tau: float = 0.005,
        max_inferences: int = 15,
        settle_seconds: float = 3.0,
        bounds: Any = None,
        name: str = "star",
    ) -> None:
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
        robot: Robot,
        pool: WeightPool,
        accelerator: Any = None,
        precision: str | None = None,
        **kw: Any,
    ) -> Controller:
        """STAR: the weight selector (pool.select) picks the target's actor; absolute
        mapping (star.deploy.deployed.DeployedPool).

        precision: deploy the pool's float actors at "fp32" or "int16" (default:
        the pool's own precision). A target whose partition is not in a partial
        pool raises MissingPartitionError.
        """
        deployed = DeployedPool(pool, precision, robot)

        def chooser(target: np.ndarray, current: np.ndarray) -> tuple[Network, int]:
            key = deployed.key(target)
            return deployed.network(key), key % deployed.P

        bounds = None
        ts = pool.meta.get("task_space")
        if isinstance(ts, dict) and "r_min" in ts:
            try:
                bounds = SphericalBounds.from_dict(ts)
            except TypeError:
                bounds = None
        return cls(robot, chooser, pool.P, accelerator=accelerator, bounds=bounds, **kw)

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
        tar = np.asarray(target, dtype=np.float64).reshape(3)
        self.bounds.check(tar)
        if q_start is not None:
            self.reset_arm(q_start)
        self.calls.append(("task", None))
        t0 = time.perf_counter()
        task = _TaskCost()
        ep = run_episode(
            self.robot,
            self.data,
            tar,
            lambda q, p, t: self._act(q, p, t, task),
            self.max_inferences,
            self.tau,
            self.settle_seconds,
        )
        return self._trace(tar, ep, task, time.perf_counter() - t0)

    def _act(self, q: np.ndarray, p: np.ndarray, tar: np.ndarray, task: _TaskCost) -> np.ndarray:
        """One inference of the episode: the chooser's network, loaded unless resident,
        run on the accelerator (its costs added to `task`); the joint command (rad)."""
        net, _ = self.chooser(tar, p)
        if not task.networks or task.networks[-1] != net.key:
            task.networks.append(net.key)
        if net.precision == "int16" and net.calib is None:
            net.calib = self.calibration_obs()
        obs = observation(q[None], p[None], tar[None]).astype(np.float32)
        compute, charged = net.compute_net(), net.charged_net()
        ti = time.perf_counter()
        task.use.add(self.acc.load(charged), charged)
        if compute is charged:
            y, r = self.acc.infer(compute, obs)
        else:  # a stand-in computes with its small layers, is charged for its full shape
            y, r = compute.forward(obs), self.acc.account(charged, obs.shape[0])
        task.use.add(r, charged)
        task.host_infer_s += time.perf_counter() - ti
        self.calls += [("load", net), ("infer", net)]
        self.inference_states.append((tar, p.copy()))
        y = np.asarray(y, dtype=np.float64).reshape(-1)
        if net.mapping == RELATIVE:  # a joint change, added to the joints (then clipped)
            return q + (y if net.max_step is None else np.clip(y, -net.max_step, net.max_step))
        return y

    def _trace(self, tar: np.ndarray, ep: Episode, task: _TaskCost, wall_s: float) -> TaskTrace:
        """The task's TaskTrace: its episode, its accelerator costs, its partitions."""
        use = task.use
        visited = [int(partition_of(ep.start, self.P))]
        for p in ep.positions:
            cur = int(partition_of(p, self.P))
            if cur != visited[-1]:
                visited.append(cur)
        return TaskTrace(
            target=tar.tolist(),
            success=ep.final_distance <= self.tau,
            final_distance_m=ep.final_distance,
            inferences=ep.inferences,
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
            motion_s=ep.sim_seconds,
            wall_s=wall_s,
            host_infer_s=task.host_infer_s,
            start_partition=visited[0],
            target_partition=int(partition_of(tar, self.P)),
            partitions_visited=visited,
            networks=task.networks,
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


@dataclass
class _TaskCost:
    """What one task's inferences cost so far (Controller._act adds to it)."""

    use: Usage = field(default_factory=Usage)
    host_infer_s: float = 0.0  # host seconds in inference calls
    networks: list[str] = field(default_factory=list)  # keys, in the order they ran
