"""star-bench: the paper's evaluation (IV-B) from the shipped weight pools.

    star-bench                      # both robots, default sizes (<= 10 min on 2 cores)
    star-bench --quick              # smoke mode (CI)
    star-bench --robot panda --pool models/pools/<pool> --out out/bench
    python -m star.paper.bench ...

For each robot it prints Markdown tables and writes CSV + PNG files to --out:

* Fig. 7  execution time and energy of 20 tasks for STAR, Memory-rich and
  Heuristic at P = 8 .. 512, split into load / compute / activation, with the
  loads, bytes, inferences, success, physical motion time and runtime memory.
* Fig. 8  success rate against the initial partition (32 partitions, targets
  in partition 0), absolute (STAR) vs relative mapping, both trained in
  partition 0.
* Fig. 9  total storage and success rate against the per-network size, fp32
  and int16, from what was trained (shipped pools and their search records);
  sizes with nothing trained say so.
* Numerical IK (damped least squares on mj_jacSite, and the same iteration on
  Pinocchio's kinematics where the optional pin package is installed; host CPU,
  with and without 3 random restarts) on the same targets as Fig. 7: success
  at tau checked with the same FK, median and mean time per solve, memory,
  beside STAR's host-side inference time.
* The headline ratios (Memory-rich / STAR: time, energy, runtime memory) and
  their sweep over SPI speed and MAC latency (re-costed by replaying the
  recorded accelerator calls, no new physics).

Every table names the hardware spec, the accelerator backend, the pools and
the baseline networks (with the commands that produced them) it came from.
A partial pool is used as it is: targets are drawn only from its trained
partitions, and the output says how many of P were trained.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import time
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from star.deploy.runtime import BACKEND, Controller, Cost, replay, summarize
from star.hardware.accelerator import make_accelerator, with_fields
from star.hardware.sizing import DESIGN_BYTES, PRECISIONS
from star.provenance import recorded_command

if TYPE_CHECKING:
    from star.kinematics.robots import Robot
    from star.pool import WeightPool

HEURISTIC_P = (8, 16, 32, 64, 128, 256, 512)


class Method(Enum):
    """What a Fig. 7 row measures. A row carries it as "_method" (its "method" column is
    the label a reader sees, which may add a P); lookups go by this, never by the label."""

    STAR = "STAR"
    STAR_COLD = "STAR (cold SRAM per task)"
    STAR_ACCOUNTING = "STAR at another P (accounting)"
    MEMORY_RICH = "Memory-rich"
    MEMORY_RICH_RESIDENT = "Memory-rich (resident)"
    HEURISTIC = "Heuristic"

    @property
    def family(self) -> str:
        """The paper's three approaches: "STAR", "Memory-rich" or "Heuristic"."""
        return self.value.split(" ")[0]


def find_row(rows: list[dict], method: Method) -> dict | None:
    """The first row of `method`, or None."""
    return next((r for r in rows if r["_method"] is method), None)


FIG8_P = 32


FIG7_LEGEND = (
    "Columns: net_bytes = one network's weights + biases (runtime memory); accel_ms = "
    "accelerator time load + compute + activation, energy_uj likewise (static included); "
    "loads = network loads over SPI (a network bigger than the SRAM is streamed, one load "
    "per inference); motion_s = simulated seconds the PD servo took to settle, summed; "
    "fit_* = the same accelerator calls re-costed on an SRAM that holds the row's network "
    "(nothing streamed); *_vs_STAR = row / STAR. Memory-rich rows move the arm with the "
    "memory-rich network, Heuristic P=N rows with the heuristic's own N networks (see the "
    "notes above). 'STAR P=N (accounting)' rows re-charge the STAR run's own inferences to "
    "networks of the heuristic's size at P = N (one per target partition); no pool at that "
    "P was trained."
)


#: The paper's headline (Sec. IV-B, DRV90L best case): Memory-rich / STAR.
PAPER_HEADLINE = {"time": 8.09, "energy": 10.93, "memory": 128.0}
PAPER_LINE = (
    f"paper: {PAPER_HEADLINE['time']:g}x time, {PAPER_HEADLINE['energy']:g}x energy, "
    f"{PAPER_HEADLINE['memory']:g}x memory"
)


def _log(msg: str) -> None:
    print(f"[star-bench {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def _kib(n: float) -> str:
    return f"{n / 1024:g} KiB" if n < 1024 * 1024 else f"{n / 1024 / 1024:g} MiB"


def spec_summary(spec: Any) -> str:
    """One line with the numbers of a star._core.HardwareSpec that drive the results."""
    # to_dict(), not spec[...]: the core's HardwareSpec.__getitem__ returns a value
    # from a dict it has already freed (crashes on float fields).
    spec = spec.to_dict()
    bits = spec["spi_bits_per_transfer"] * spec["spi_lanes"]
    mbps = 1e3 / spec["spi_ns_per_transfer"] * bits / 8
    return (
        f"SRAM {_kib(spec['sram_bytes'])}; SPI {spec['spi_ns_per_transfer']} ns per "
        f"{spec['spi_bits_per_transfer']}-bit x {spec['spi_lanes']}-lane transfer "
        f"({mbps:g} MB/s), {spec['spi_energy_pj_per_byte']} pJ/B; MAC "
        f"{spec['mac_latency_ns_fp32']} / {spec['mac_latency_ns_int16']} ns (fp32 / int16) "
        f"x {spec['parallel_macs']} parallel, {spec['mac_energy_pj_fp32']} / "
        f"{spec['mac_energy_pj_int16']} pJ; activation {spec['activation_latency_ns']} ns "
        f"x {spec['parallel_activations']}; static {spec['static_power_mw']} mW"
    )


def md_table(rows: list[dict[str, Any]], cols: list[str]) -> str:
    def fmt(v: Any) -> str:
        return "n/a" if v is None else _cell(v)

    out = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    out += ["| " + " | ".join(fmt(r.get(c)) for c in cols) + " |" for r in rows]
    return "\n".join(out)


#: Fig. 7's columns on stdout (the CSV and results.md have all of them; P is in the
#: method's name where it varies)
FIG7_SHORT = [
    "method",
    "net_bytes",
    "accel_ms",
    "energy_uj",
    "loads",
    "inferences",
    "success",
    "time_vs_STAR",
    "energy_vs_STAR",
]


def _cell(v: Any) -> str:
    if isinstance(v, float):
        if v == 0:
            return "0"
        if math.isnan(v):
            return "n/a"
        a = abs(v)
        if a >= 1e5:  # 122,934 rather than 1.23e+05: the same column stays comparable
            return f"{v:,.0f}"
        if a < 0.01:
            return f"{v:.2g}" if a < 1e-6 else f"{v:.6f}".rstrip("0")
        return f"{v:.3f}".rstrip("0").rstrip(".")
    return "-" if v is None else str(v)


def text_table(rows: list[dict[str, Any]], cols: list[str]) -> str:
    """Rows as aligned plain-text columns for a terminal, every cell in full (a label cut
    to fit a width would say less than the CSV does)."""
    cells = [[_cell(r.get(c)) for c in cols] for r in rows]
    w = [max(len(c), *(len(row[k]) for row in cells)) for k, c in enumerate(cols)]
    lines = []
    for row in [list(cols), *cells]:
        out = [
            c.ljust(w[k]) if k == 0 or not _numeric(c) else c.rjust(w[k]) for k, c in enumerate(row)
        ]
        lines.append("  ".join(out).rstrip())
    return "\n".join(lines)


def _numeric(c: str) -> bool:
    try:
        float(c.replace(",", ""))
    except ValueError:
        return False
    return True


def write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)


# --------------------------------------------------------------------------- inputs


def find_pools(robot: str, folder: Path | None = None) -> list[Any]:
    """Weight pools for `robot`: the shipped ones (star.catalog, the list `star pools`
    shows) or those in `folder`, most complete first; pools with nothing trained are
    left out."""
    from star.catalog import list_pools, shipped_pools_dir
    from star.pool import PoolError, WeightPool

    if folder is None:
        paths = [e.path for e in list_pools(robot=robot) if e.path.parent == shipped_pools_dir()]
    else:
        paths = sorted(m.parent for m in folder.glob("*/pool.json")) if folder.is_dir() else []
    found = []
    for path in paths:
        try:
            pool = WeightPool.load(path, robot)
        except PoolError:
            continue
        if pool.finished():
            found.append(pool)
    found.sort(key=lambda p: -len(p.finished()))
    return found


def pick_pool(pools: list[Any], precision: str) -> tuple[Any, str] | None:
    """The pool to deploy at `precision`: one trained for it, else one to quantise.

    Among candidates: the most partitions trained, then the best recorded success.
    """

    def score(p: Any) -> tuple[int, float]:
        rates = [float(p.info(i).get("success_rate", 0.0)) for i in p.finished()]
        return len(rates), float(np.mean(rates)) if rates else 0.0

    same = [p for p in pools if p.precision == precision]
    if same:
        return max(same, key=score), "as trained"
    if pools:
        best = max(pools, key=score)
        return best, f"trained as {best.precision}, deployed as {precision}"
    return None


def pool_label(pool: WeightPool) -> str:
    done = len(pool.finished())
    part = "complete" if done == pool.P else f"PARTIAL: {done} of {pool.P} partitions trained"
    made = "; then: ".join([pool.meta.get("command", "?"), *pool.meta.get("later_commands", [])])
    return (
        f"{pool.path} (trainer {pool.meta.get('trainer')}, P={pool.P}, K={pool.K}, "
        f"{pool.precision}, {part}; made by: {made})"
    )


@dataclass
class Inputs:
    robot: Robot
    pools: list[Any]
    baselines: dict[str, tuple[Any, dict]] = field(default_factory=dict)
    #: the heuristic's stored partition-0 networks, by the P they were trained at
    heuristic: dict[int, tuple[Any, dict]] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


def load_inputs(
    robot_name: str, pool_paths: list[str], baselines_dir: str | None, relative: str = "ppo"
) -> Inputs:
    """The robot, its pools and its baseline networks. relative "ppo": each relative
    network's slot (the memory-rich one, Fig. 8's relative one) takes the PPO-trained
    network (as the paper's DRL baselines are trained) where there is one, else the
    FK-trained one; "fk": the FK-trained ones only."""
    from star.catalog import resolve_pool
    from star.kinematics.robots import load_robot
    from star.paper.baselines import find_baseline, find_heuristic_networks, load_network
    from star.pool import WeightPool

    robot = load_robot(robot_name)
    if pool_paths:
        pools = []
        for p in pool_paths:
            try:
                pools.append(WeightPool.load(resolve_pool(p), robot))
            except ValueError as exc:
                if f"'{robot_name}'" in str(exc) or "made for robot" in str(exc):
                    continue  # a pool for the other robot
                raise
    else:
        pools = find_pools(robot_name)
    arg = robot_name  # what the user named the arm by, for the commands suggested below
    robot_name = robot.name  # baselines are stored by the arm's name, not its file path
    inp = Inputs(robot, pools)
    for slot in ("memrich", "rel-p0of32", "abs-p0of32"):
        kinds: tuple[str, ...] = (slot,)
        if slot != "abs-p0of32":
            kinds = {"ppo": (f"{slot}-ppo", slot), "fk": (slot,)}[relative]
        found = [(k, f) for k in kinds if (f := find_baseline(robot_name, k, baselines_dir))]
        if not found:
            inp.notes.append(
                f"baseline {robot_name}-{kinds[0]} not found (train it: python -m "
                f"star.paper.baselines --robot {arg} --kind {kinds[0]})"
            )
            continue
        kind, path = found[0]
        layers, meta = load_network(path)
        if meta.get("model_sha256") not in (None, robot.model_sha256):
            inp.notes.append(
                f"baseline {path} was trained on another {robot_name} model "
                "file; used anyway, its accuracy may not hold"
            )
        inp.baselines[slot] = (layers, meta | {"path": str(path), "kind": kind})
    for P, path in find_heuristic_networks(robot_name, baselines_dir).items():
        layers, meta = load_network(path)
        inp.heuristic[P] = (layers, meta | {"path": str(path), "kind": "heuristic-ppo"})
    return inp


# --------------------------------------------------------------------------- tasks


def fig7_tasks(
    robot: Robot, pool: WeightPool | None, n: int, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """n targets (uniform over the trained partitions) and the start of each task.

    Start of task j = a configuration reaching target j - 1 (task 0: uniform in
    the limits), so the run is one path through the targets and every method
    starts each task from the same state.
    """
    from star.kinematics.task_space import sample_targets

    rng = np.random.default_rng([seed, 7])
    if pool is None:
        q = robot.sample_q(n, rng)
        tar, tq = robot.fk(q), q
    else:
        done = pool.finished()
        parts = rng.choice(done, size=n)
        tar = np.zeros((n, 3))
        tq = np.zeros((n, robot.dof))
        from star.kinematics.task_space import SphericalBounds, fit_task_space

        shells = [fit_task_space(robot)]
        try:
            shells.append(SphericalBounds.from_dict(pool.meta["task_space"]))
        except (KeyError, TypeError):
            pass
        for j, i in enumerate(parts):
            for _ in range(100):  # a draw beyond a fitted shell (sampling noise) is redrawn
                x, q = sample_targets(robot, pool.P, int(i), 1, rng)
                if all(b.contains(x)[0] for b in shells):
                    break
            tar[j], tq[j] = x[0], q[0]
    starts = np.vstack([robot.sample_q(1, rng), tq[:-1]])
    return tar, starts


def _row(
    method: Method, label: str, ctrl: Controller, traces: list, mem_bytes: int, extra: dict
) -> dict:
    s = summarize(traces)
    return {
        "method": label,
        "_method": method,
        **extra,
        "net_bytes": mem_bytes,
        **Cost.from_summary(s).columns(),
        "inferences": int(s["inferences"]),
        "success": s["success_rate"],
        "median_mm": s["median_distance_m"] * 1000,
        "motion_s": s["motion_s"],
        "host_infer_ms": s["host_infer_s"] * 1000,
        "wall_s": s["wall_s"],
        "_calls": list(ctrl.calls),
    }


def _report_cols(rep: Any) -> dict[str, Any]:
    return Cost.from_report(rep).columns()


def run_heuristic(
    inp: Inputs,
    precision: str,
    spec: Any,
    heuristic_P: tuple[int, ...],
    tar: np.ndarray,
    starts: np.ndarray,
    rows: list[dict],
) -> None:
    """Heuristic rows: at each P its own networks move the arm (the stored partition-0
    network of the heuristic's width at P, turned into each partition it enters)."""
    from star.paper.baselines import heuristic_controller, heuristic_width, pick_heuristic_network

    robot = inp.robot
    for P in heuristic_P:
        trained_at = pick_heuristic_network(robot, inp.heuristic, P)
        if trained_at is None:
            inp.notes.append(
                f"no heuristic network of K={heuristic_width(robot, P)} for P={P}: row "
                f"missing (train it: python -m star.paper.baselines --robot {robot.name} --kind "
                f"heuristic-ppo --partitions {P})"
            )
            continue
        layers, meta = inp.heuristic[trained_at]
        hc = heuristic_controller(robot, layers, meta, P, precision, make_accelerator(spec))
        tr = hc.run(tar, starts)
        row = _row(
            Method.HEURISTIC,
            f"Heuristic P={P}",
            hc,
            tr,
            hc.chooser(tar[0], tar[0])[0].nbytes,
            {"P": P, "K": int(meta["K"]), "trained_at_P": trained_at},
        )
        _log(
            f"{robot.name} fig7 {precision}: Heuristic P={P} (K={meta['K']}, "
            f"{_kib(row['net_bytes'])} per network, {row['loads']} loads)"
        )
        rows.append(row)


def run_fig7(
    inp: Inputs, precision: str, spec: Any, n_tasks: int, seed: int, heuristic_P: tuple[int, ...]
) -> tuple[list[dict], dict]:
    from star.paper.baselines import MEMORY_RICH_BYTES, heuristic_bytes, memory_rich_controller

    robot = inp.robot
    picked = pick_pool(inp.pools, precision)
    pool = picked[0] if picked else None
    tar, starts = fig7_tasks(robot, pool, n_tasks, seed)
    rows: list[dict] = []
    ctx = {
        "targets": tar,
        "starts": starts,
        "pool": pool,
        "pool_note": picked[1] if picked else None,
    }
    star_ctrl = None
    if pool is not None:
        _log(f"{robot.name} fig7 {precision}: STAR ({n_tasks} tasks)")
        ctrl = Controller.from_pool(
            robot, pool, accelerator=make_accelerator(spec), precision=precision
        )
        tr = ctrl.run(tar, starts)
        net_bytes = ctrl.chooser(tar[0], tar[0])[0].nbytes
        rows.append(_row(Method.STAR, "STAR", ctrl, tr, net_bytes, {"P": pool.P}))
        ctx["star_traces"] = tr
        star_ctrl = ctrl if ctrl.inference_states else None
        # The same run with the SRAM emptied before every task: what a task costs
        # when the previous task left another network resident.
        rep = replay(ctrl.calls, make_accelerator(spec), cold=True)
        rows.append(
            rows[-1]
            | {
                "method": Method.STAR_COLD.value,
                "_method": Method.STAR_COLD,
                "_cold": True,
                **_report_cols(rep),
            }
        )
    else:
        inp.notes.append(f"no weight pool for {robot.name}: STAR rows missing")
    if "memrich" in inp.baselines:
        layers, meta = inp.baselines["memrich"]
        _log(f"{robot.name} fig7 {precision}: Memory-rich")
        ctrl = memory_rich_controller(robot, layers, meta, precision, make_accelerator(spec), P=1)
        tr = ctrl.run(tar, starts)
        nbytes = ctrl.chooser(tar[0], tar[0])[0].nbytes
        mr = _row(Method.MEMORY_RICH, "Memory-rich", ctrl, tr, nbytes, {"P": 1})
        rows.append(mr)
        # Sensitivity: the same run on an accelerator whose SRAM holds the whole 1 MiB
        # network (a "memory-rich" chip), re-costed by replaying the recorded calls.
        big = make_accelerator(spec, sram_bytes=max(spec.sram_bytes, mr["net_bytes"]))
        rep = replay(mr["_calls"], big)
        resident = Method.MEMORY_RICH_RESIDENT
        rows.append(mr | {"method": resident.value, "_method": resident, **_report_cols(rep)})
    run_heuristic(inp, precision, spec, heuristic_P, tar, starts, rows)
    # STAR at the heuristic's P and network sizes, accounting only: the design-point
    # run's inferences, each charged to the network of its target's partition at P.
    star_row = find_row(rows, Method.STAR)
    if star_row is not None and star_ctrl is not None and pool is not None:
        from star.deploy.runtime import Network
        from star.hardware.sizing import layer_sizes, max_hidden_width
        from star.kinematics.task_space import partition_of

        base = next(n for _, n in star_ctrl.calls if n is not None).layers
        floor = DESIGN_BYTES.get(robot.name, {}).get(precision, 0)
        for P in heuristic_P:
            if P == pool.P:
                continue
            nb = heuristic_bytes(P, floor, MEMORY_RICH_BYTES)
            shape = layer_sizes(robot.dof, max_hidden_width(nb, robot.dof, precision))
            nets: dict[int, Network] = {}
            calls = []
            for t, _p in star_ctrl.inference_states:
                i = int(partition_of(t, P))
                net = nets.setdefault(
                    i, Network(f"star-P{P}/p{i}", base, precision, accounting_sizes=shape)
                )
                calls += [("load", net), ("infer", net)]
            rep = replay(calls, make_accelerator(spec))
            rows.append(
                star_row
                | {
                    "method": f"STAR P={P} (accounting)",
                    "_method": Method.STAR_ACCOUNTING,
                    "P": P,
                    "net_bytes": net.nbytes,
                    **_report_cols(rep),
                    "_calls": calls,
                }
            )
    # Every row re-costed on an SRAM that holds its network (spec SRAM or larger):
    # the paper's implicit assumption that a loaded network stays until replaced.
    for r in rows:
        big = make_accelerator(spec, sram_bytes=max(spec.sram_bytes, int(r["net_bytes"])))
        rep = replay(r["_calls"], big, cold=bool(r.get("_cold")))
        r["fit_accel_ms"] = rep.total_ns / 1e6
        r["fit_energy_uj"] = rep.total_pj / 1e6
        r["fit_loads"] = int(rep.loads)
    return rows, ctx


def _fixed_network(net: Any) -> Any:
    """A Controller chooser that always picks `net` (partition 0)."""
    return lambda target, current: (net, 0)


def _nearest_size(sizes: list[int], nbytes: int) -> int:
    """The size (bytes) nearest to nbytes on a log scale."""
    return min(sizes, key=lambda z: abs(math.log2(z / nbytes)))


def run_fig8(
    inp: Inputs, spec: Any, per_partition: int, parts: list[int], seed: int, prec: str = "fp32"
) -> list[dict]:
    from star.deploy.runtime import Network
    from star.kinematics.task_space import fit_task_space, sample_targets
    from star.paper.baselines import RELATIVE_STEPS, relative_controller

    robot = inp.robot
    out: list[dict] = []
    have = [k for k in ("abs-p0of32", "rel-p0of32") if k in inp.baselines]
    if not have:
        return out
    ctrls = {}
    for kind in have:
        layers, meta = inp.baselines[kind]
        if meta["mapping"] == "absolute":
            net = Network(f"abs-p0of{FIG8_P}", layers, prec)
            ctrls["absolute (STAR)"] = Controller(
                robot,
                _fixed_network(net),
                FIG8_P,
                accelerator=make_accelerator(spec),
                max_inferences=15,
            )
        else:
            ctrls["relative"] = relative_controller(
                robot,
                layers,
                meta,
                FIG8_P,
                precision=prec,
                accelerator=make_accelerator(spec),
                max_inferences=RELATIVE_STEPS,
            )
    rng = np.random.default_rng([seed, 8])
    t0 = time.monotonic()
    for n, k in enumerate(parts):
        if n and n % 8 == 0:  # a line every few seconds: Fig. 8 is the bench's longest stage
            left = (time.monotonic() - t0) / n * (len(parts) - n)
            _log(f"{robot.name} fig8: {n} of {len(parts)} initial partitions, ~{left:.0f} s left")
        _, q0 = sample_targets(robot, FIG8_P, k, per_partition, rng)
        tar, _ = sample_targets(robot, FIG8_P, 0, 4 * per_partition, rng)
        tar = tar[fit_task_space(robot).contains(tar)][:per_partition]
        row: dict[str, Any] = {"initial_partition": k, "tasks": per_partition}
        for name, c in ctrls.items():
            tr = c.run(tar, q0)
            row[f"success {name}"] = float(np.mean([t.success for t in tr]))
            row[f"median_mm {name}"] = float(np.median([t.final_distance_m for t in tr])) * 1e3
        out.append(row)
    _log(f"{robot.name} fig8: {len(parts)} initial partitions x {per_partition} tasks done")
    return out


def fig8_summary(rows8: list[dict]) -> list[dict]:
    """Fig. 8 rows pooled by how many partitions (circularly) the start is from 0."""
    out = []
    for lo, hi in ((0, 0), (1, 2), (3, 5), (6, 9), (10, FIG8_P // 2)):
        sel = [
            r
            for r in rows8
            if lo <= min(r["initial_partition"], FIG8_P - r["initial_partition"]) <= hi
        ]
        if not sel:
            continue
        row: dict[str, Any] = {
            "distance (partitions)": f"{lo}-{hi}" if hi > lo else str(lo),
            "tasks": sum(r["tasks"] for r in sel),
        }
        for k in sel[0]:
            if k.startswith("success "):
                row[k] = float(np.average([r[k] for r in sel], weights=[r["tasks"] for r in sel]))
        out.append(row)
    return out


def _search_records(pools: list[Any]) -> list[dict]:
    """Records of `star train --search` (search.json) beside the pools and in models/pools."""
    from star.paths import models_dir

    files = [f for p in pools for f in (p.path / "search.json", p.path.parent / "search.json")]
    files += sorted((models_dir() / "pools").glob("*/search.json"))
    recs = []
    seen = set()
    for f in files:
        f = f.resolve()
        if f.is_file() and f not in seen:
            seen.add(f)
            try:
                # run_search writes K with every record; one without is not from it
                recs += [
                    r | {"_file": str(f)} for r in json.loads(f.read_text())["records"] if "K" in r
                ]
            except (ValueError, KeyError):
                continue
    return recs


def run_fig9(inp: Inputs, spec: Any, n_tasks: int, seed: int, min_bytes: int) -> list[dict]:
    """Rows per (per-network size, precision): what was trained and how well it does."""
    from star.hardware.sizing import actor_bytes
    from star.paper.baselines import MEMORY_RICH_BYTES

    robot = inp.robot
    sizes = []
    s = MEMORY_RICH_BYTES
    while s >= min_bytes:
        sizes.append(s)
        s //= 2
    rows: dict[tuple, dict] = {}
    for size in sizes:
        for prec in PRECISIONS:
            rows[(size, prec)] = {
                "size_bytes": size,
                "precision": prec,
                "P": None,
                "total_bytes": None,
                "success": None,
                "source": "not trained",
            }
    # Search records (partition 0 of each tried P, evaluated in physics by `star train`):
    # the smallest accepted P per size, else the largest P tried (not accepted).
    for r in _search_records(inp.pools):
        key = (int(r.get("budget_bytes", 0)), str(r.get("precision")))
        if r.get("robot") != robot.name or key not in rows:
            continue
        row = rows[key]
        ok = bool(r.get("accepted"))
        better = (
            row["P"] is None
            or (ok and (not row.get("_ok") or r["P"] < row["P"]))
            or (not ok and not row.get("_ok") and r["P"] > row["P"])
        )
        if better:
            row.update(
                P=int(r["P"]),
                # the actors' own bytes (what a pool would store), as for pool rows
                total_bytes=int(r["P"]) * actor_bytes(robot.dof, int(r["K"]), key[1]),
                success=r.get("success", r.get("success_rate")),
                _ok=ok,
                source=("search record, partition 0" + ("" if ok else ", below rho"))
                + f" ({r['_file']})",
            )
    # Shipped pools, measured here through the runtime at both precisions.
    for pool in inp.pools:
        for prec in [p for p in PRECISIONS if getattr(spec, f"supports_{p}")]:
            nb = actor_bytes(pool.dof, pool.K, prec)
            size = _nearest_size(sizes, nb)
            _log(f"{robot.name} fig9: {pool.path.name} as {prec} ({n_tasks} tasks)")
            tar, starts = fig7_tasks(robot, pool, n_tasks, seed + 9)
            ctrl = Controller.from_pool(
                robot, pool, accelerator=make_accelerator(spec), precision=prec
            )
            tr = ctrl.run(tar, starts)
            done = len(pool.finished())
            state = "complete" if done == pool.P else f"{done}/{pool.P} trained"
            quant = "" if prec == pool.precision else f", quantised from {pool.precision}"
            slot: tuple = (size, prec)
            # a second pool at this size, or a size the search records already fill:
            # a row of its own, so neither hides the other
            if rows[slot].get("_pool") or rows[slot]["P"] is not None:
                slot = (size, prec, pool.path.name)
                rows[slot] = {"size_bytes": size, "precision": prec}
            rows[slot].update(
                _pool=True,
                P=pool.P,
                total_bytes=(pool.P + len(pool.inner_radii())) * nb,  # + inner actors
                actor_bytes=nb,
                K=pool.K,
                success=float(np.mean([t.success for t in tr])),
                source=f"{pool.path.name} ({state}; {n_tasks} runtime tasks{quant})",
            )
    return [{k: v for k, v in r.items() if not k.startswith("_")} for r in rows.values()]


def run_ik(
    inp: Inputs,
    targets: np.ndarray,
    starts: np.ndarray,
    star_traces: list | None,
    star_bytes: int | None = None,
) -> list[dict]:
    from star.kinematics.ik import DLSSolver, PinocchioSolver, benchmark

    _log(f"{inp.robot.name}: numerical IK on the Fig. 7 targets")
    solvers: list[tuple[str, type[DLSSolver]]] = [("numerical IK (DLS, mj_jacSite", DLSSolver)]
    try:
        import pinocchio

        solvers.append((f"Pinocchio {pinocchio.__version__} (DLS on its FK", PinocchioSolver))
    except ImportError:
        _log("  (no Pinocchio row: pip install pin)")
    rows = []
    for label, cls in solvers:
        for restarts in (0, 3):
            res = benchmark(inp.robot, targets, starts, cls, restarts=restarts)
            rows.append(
                {
                    "method": f"{label}, {restarts} restarts)",
                    "success_5mm": res["success_kinematic"],
                    "success_after_servo": res.get("success_physics"),
                    "median_ms": res["median_solve_s"] * 1e3,
                    "ms_per_task": res["mean_solve_s"] * 1e3,
                    "memory_bytes": res["memory_bytes"],
                    "note": f"{res['mean_iterations']:.0f} iterations mean; median error "
                    f"{res['median_distance_m'] * 1e3:.3f} mm",
                }
            )
    if star_traces:
        s = summarize(star_traces)
        rows.append(
            {
                "method": "STAR host-side inference (this CPU)",
                "success_5mm": s["success_rate"],
                "success_after_servo": s["success_rate"],
                "median_ms": float(np.median([t.host_infer_s for t in star_traces])) * 1e3,
                "ms_per_task": s["host_infer_s"] * 1e3 / s["tasks"],
                "memory_bytes": star_bytes,
                "note": f"{s['inferences'] / s['tasks']:.1f} inferences per task; "
                "success is in physics; memory = one actor on the accelerator",
            }
        )
    return rows


def run_sweep(rows7: list[dict], spec: Any) -> list[dict]:
    """Memory-rich / STAR ratios as SPI ns per transfer and MAC ns vary (replayed).

    ``*_ratio``: on the spec's SRAM (the memory-rich network streamed per inference);
    ``*_ratio_fit``: every network fits its SRAM (memory-rich loaded once, resident);
    ``*_ratio_fit_cold``: the same, with STAR's SRAM emptied before every task.
    """
    star = find_row(rows7, Method.STAR)
    mem = find_row(rows7, Method.MEMORY_RICH)
    if star is None or mem is None:
        return []
    out = []
    for spi in (100.0, 25.0, 12.5, 2.5):
        for mac in (0.1, 1.0, 10.0):
            sp = with_fields(
                spec, spi_ns_per_transfer=spi, mac_latency_ns_fp32=mac, mac_latency_ns_int16=mac
            )
            star_fit = make_accelerator(sp, sram_bytes=max(sp.sram_bytes, star["net_bytes"]))
            mem_fit = make_accelerator(sp, sram_bytes=max(sp.sram_bytes, mem["net_bytes"]))
            a = replay(star["_calls"], make_accelerator(sp))
            b = replay(mem["_calls"], make_accelerator(sp))
            fa = replay(star["_calls"], star_fit)
            fc = replay(star["_calls"], star_fit, cold=True)
            fb = replay(mem["_calls"], mem_fit)
            out.append(
                {
                    "spi_ns": spi,
                    "spi_MBps": 1e3 / spi * spec.spi_bits_per_transfer * spec.spi_lanes / 8,
                    "mac_ns": mac,
                    "star_ms": a.total_ns / 1e6,
                    "memrich_ms": b.total_ns / 1e6,
                    "time_ratio": b.total_ns / a.total_ns,
                    "energy_ratio": b.total_pj / a.total_pj,
                    "time_ratio_fit": fb.total_ns / fa.total_ns,
                    "energy_ratio_fit": fb.total_pj / fa.total_pj,
                    "time_ratio_fit_cold": fb.total_ns / fc.total_ns,
                    "energy_ratio_fit_cold": fb.total_pj / fc.total_pj,
                }
            )
    return out


# --------------------------------------------------------------------------- main


@dataclass
class RobotReport:
    """One robot's bench: the full Markdown (results.md), the compact stdout tables and
    the provenance lines (which pools, networks, commands)."""

    robot: str
    full: str
    short: list[str]
    provenance: list[str]
    headline: dict[str, dict[str, float]] = field(default_factory=dict)  # this run's ratios


@dataclass
class Section:
    """Part of a robot's report: Markdown lines (results.md) and compact stdout lines."""

    md: list[str] = field(default_factory=list)
    short: list[str] = field(default_factory=list)

    def __iadd__(self, other: Section) -> Section:
        self.md += other.md
        self.short += other.short
        return self


FIG7_COLS = [
    "method",
    "P",
    "net_bytes",
    "accel_ms",
    "load_ms",
    "compute_ms",
    "act_ms",
    "energy_uj",
    "load_uj",
    "compute_uj",
    "act_uj",
    "loads",
    "MB_loaded",
    "inferences",
    "success",
    "median_mm",
    "motion_s",
    "time_vs_STAR",
    "energy_vs_STAR",
    "memory_vs_STAR",
    "fit_accel_ms",
    "fit_energy_uj",
    "fit_loads",
]
IK_COLS = [
    "method",
    "success_5mm",
    "success_after_servo",
    "median_ms",
    "ms_per_task",
    "memory_bytes",
]


def provenance(inp: Inputs, args: argparse.Namespace, spec: Any) -> list[str]:
    """Where every input of a robot's bench came from (the end of its report)."""
    from star.paper.baselines import memory_rich_shape

    prov = [
        f"- hardware spec: `{spec.name}` ({getattr(args, 'spec_source', '?')}); accelerator "
        f"backend: `{BACKEND}`; {spec_summary(spec)}"
    ]
    prov += [f"- pool: {pool_label(p)}" for p in inp.pools]
    for _, meta in inp.baselines.values():
        prov.append(
            f"- baseline `{meta['kind']}`: {meta['path']} (K={meta['K']}, {meta['mapping']}, "
            f"{meta.get('seconds', 0):.0f} s training; made by: `{meta['command']}`)"
        )
    if "memrich" in inp.baselines:
        mr = inp.baselines["memrich"][1]
        shape = memory_rich_shape(inp.robot.dof, "fp32")
        same = int(mr["K"]) == shape[1][0]
        prov.append(
            f"- Memory-rich moves the arm with the K={mr['K']} relative network `{mr['kind']}` "
            f"(trainer `{mr.get('trainer', 'star.baselines.train_relative')}`) and is charged "
            + (
                "for that same network (1 MiB)."
                if same
                else f"for the 1 MiB K={shape[1][0]} shape "
                "(the trained network is its accuracy stand-in)."
            )
        )
    for P, (_, meta) in sorted(inp.heuristic.items()):
        prov.append(
            f"- heuristic network trained at P={P}: {meta['path']} (K={meta['K']}, "
            f"{meta.get('seconds', 0):.0f} s training, {meta.get('heuristic_success', 0):.3f} "
            f"kinematic success when switching at P={P}; made by: `{meta['command']}`)"
        )
    return prov + [f"- note: {n}" for n in inp.notes]


def fig7_section(
    name: str,
    prec: str,
    rows7: list[dict],
    ctx: dict,
    args: argparse.Namespace,
    spec: Any,
    out: Path,
) -> Section:
    """Fig. 7's table (ratios to STAR added to rows7), CSV and plot."""
    from star.paper import figures

    star = find_row(rows7, Method.STAR)
    for r in rows7:
        r["time_vs_STAR"] = r["accel_ms"] / star["accel_ms"] if star else None
        r["energy_vs_STAR"] = r["energy_uj"] / star["energy_uj"] if star else None
        r["memory_vs_STAR"] = r["net_bytes"] / star["net_bytes"] if star else None
    sec = Section([f"### Fig. 7 ({prec}): {args.tasks} tasks in sequence{_tag(spec)}", ""])
    if ctx["pool"] is not None:
        sec.md.append(f"STAR pool: {pool_label(ctx['pool'])}, {ctx['pool_note']}.")
        if not ctx["pool"].is_complete():
            sec.md.append("Targets drawn only from the trained partitions.")
    sec.md += ["", md_table(rows7, FIG7_COLS), "", FIG7_LEGEND, ""]
    sec.short += [
        f"Fig. 7 ({prec}), {args.tasks} tasks in sequence:",
        text_table(rows7, FIG7_SHORT),
        "",
    ]
    clean = [{k: v for k, v in r.items() if not k.startswith("_")} for r in rows7]
    write_csv(out / f"{name}_fig7_{prec}.csv", clean)
    title = f"{name} {prec}: {args.tasks} tasks, spec {spec.name}"
    families = [r["_method"].family for r in rows7]
    figures.plot_fig7(clean, families, out / f"{name}_fig7_{prec}.png", title)
    return sec


def headline_rows(prec: str, rows7: list[dict]) -> dict[str, dict[str, float]]:
    """Memory-rich / STAR (and / STAR with a cold SRAM per task) for one precision."""
    star = find_row(rows7, Method.STAR)
    cold = find_row(rows7, Method.STAR_COLD)
    out = {}
    for r in rows7:
        if star is None or r["_method"].family != "Memory-rich":
            continue
        for ref, label in ((star, "STAR"), (cold, "STAR cold")):
            if ref is not None:
                out[f"{prec}, {r['method']} / {label}"] = {
                    "time": r["accel_ms"] / ref["accel_ms"],
                    "energy": r["energy_uj"] / ref["energy_uj"],
                    "memory": r["memory_vs_STAR"],
                    "success_mr": r["success"],
                    "success_star": star["success"],
                }
    return out


def ik_and_sweep_section(
    name: str, prec: str, inp: Inputs, rows7: list[dict], ctx: dict, spec: Any, out: Path
) -> Section:
    """The IK table on Fig. 7's targets and the headline ratios' SPI / MAC sweep."""
    from star.paper import figures

    star = find_row(rows7, Method.STAR)
    tag = _tag(spec)
    ik_rows = run_ik(
        inp,
        ctx["targets"],
        ctx["starts"],
        ctx.get("star_traces"),
        star["net_bytes"] if star else None,
    )
    sec = Section(
        [
            f"### Numerical IK vs STAR on the same targets{tag}",
            "",
            md_table(ik_rows, list(ik_rows[0])),
            "",
        ],
        ["Numerical IK vs STAR, same targets:", text_table(ik_rows, IK_COLS), ""],
    )
    write_csv(out / f"{name}_ik.csv", ik_rows)
    sweep = run_sweep(rows7, spec)
    if sweep:
        sec.md += [
            f"### Headline ratio sweep ({prec}; Memory-rich / STAR, replayed){tag}",
            "",
            md_table(sweep, list(sweep[0])),
            "",
        ]
        write_csv(out / f"{name}_sweep.csv", sweep)
        sw = [
            "spi_ns",
            "mac_ns",
            "time_ratio",
            "energy_ratio",
            "time_ratio_fit",
            "energy_ratio_fit",
        ]
        sec.short += [
            f"Memory-rich / STAR as SPI and MAC latency vary ({prec}, replayed):",
            text_table(sweep, sw),
            "",
        ]
        figures.plot_sweep(sweep, out / f"{name}_sweep.png", f"{name} {prec}")
    return sec


def headline_section(
    name: str, headline: dict[str, dict[str, float]], spec: Any, out: Path
) -> Section:
    """The headline table (Memory-rich / STAR for every run, and the paper's best case)."""
    rows: list[dict[str, Any]] = [
        {
            "run": p,
            "time x": h["time"],
            "energy x": h["energy"],
            "runtime memory x": h["memory"],
            "success STAR": h["success_star"],
            "success Memory-rich": h["success_mr"],
        }
        for p, h in headline.items()
    ]
    rows.append(
        {
            "run": "paper (DRV90L, best case)",
            "time x": PAPER_HEADLINE["time"],
            "energy x": PAPER_HEADLINE["energy"],
            "runtime memory x": PAPER_HEADLINE["memory"],
        }
    )
    cols = ["run", "time x", "energy x", "runtime memory x", "success STAR", "success Memory-rich"]
    write_csv(out / f"{name}_headline.csv", [{"run": p, **h} for p, h in headline.items()])
    return Section([f"### Headline: Memory-rich / STAR{_tag(spec)}", "", md_table(rows, cols), ""])


def fig8_section(name: str, inp: Inputs, args: argparse.Namespace, spec: Any, out: Path) -> Section:
    """Fig. 8: success against the partition the arm starts in (targets in partition 0)."""
    from star.paper import figures

    parts = list(range(FIG8_P)) if not args.quick else [0, 8, 16, 31]
    rows8 = run_fig8(inp, spec, args.fig8_tasks, parts, args.seed, args.precision[0])
    if not rows8:
        return Section()
    nets = "; ".join(
        f"{k} {inp.baselines[k][1]['path']} (K={inp.baselines[k][1]['K']})"
        for k in ("abs-p0of32", "rel-p0of32")
        if k in inp.baselines
    )
    summ = fig8_summary(rows8)
    sec = Section(
        [
            f"### Fig. 8: success vs initial partition (P = {FIG8_P}, targets in 0){_tag(spec)}",
            "",
            f"Networks: {nets}. Absolute: up to 15 inferences; relative: up to 50 steps.",
            "",
            md_table(rows8, list(rows8[0])),
            "",
            "Mean success by circular distance of the initial partition from partition 0:",
            "",
            md_table(summ, list(summ[0])),
            "",
        ],
        [
            f"Fig. 8, success by distance of the start partition from partition 0 (P = {FIG8_P}):",
            text_table(summ, list(summ[0])),
            "",
        ],
    )
    write_csv(out / f"{name}_fig8.csv", rows8)
    write_csv(out / f"{name}_fig8_summary.csv", summ)
    series = {
        k.replace("success ", ""): [r[k] for r in rows8]
        for k in rows8[0]
        if k.startswith("success ")
    }
    figures.plot_fig8(parts, series, out / f"{name}_fig8.png", f"{name}: trained in partition 0")
    return sec


def fig9_section(name: str, inp: Inputs, args: argparse.Namespace, spec: Any, out: Path) -> Section:
    """Fig. 9: total storage and success against the per-network size."""
    from star.paper import figures

    min_b = min(DESIGN_BYTES.get(name, {"int16": 4096}).values())
    rows9 = run_fig9(inp, spec, args.fig9_tasks, args.seed, min_b)
    f9 = ["size_bytes", "precision", "P", "total_bytes", "success", "source"]
    sec = Section(
        [
            f"### Fig. 9: total storage and success vs per-network size{_tag(spec)}",
            "",
            md_table(rows9, f9),
            "",
        ]
    )
    write_csv(out / f"{name}_fig9.csv", rows9)
    figures.plot_fig9(rows9, out / f"{name}_fig9.png", f"{name}: storage trade-off")
    brief = [
        r | {"source": str(r.get("source", "")).split(" (")[0]}
        for r in rows9
        if r.get("P") is not None
    ]
    if brief:
        sec.short += ["Fig. 9, storage trade-off (trained sizes only):", text_table(brief, f9), ""]
    return sec


def _tag(spec: Any) -> str:
    return f" [spec `{spec.name}`, backend `{BACKEND}`]"


def bench_robot(name: str, args: argparse.Namespace, spec: Any, out: Path) -> RobotReport:
    """One robot's whole bench: Fig. 7 per precision (with the IK table and the sweep for
    the first), the headline, Fig. 8, Fig. 9 and the provenance."""
    inp = load_inputs(name, args.pool, args.baselines, args.relative_trainer)
    name = inp.robot.name  # a robot file's stem names its rows and output files
    rep = Section([f"## {name}", ""])
    headline: dict[str, dict[str, float]] = {}
    for prec in args.precision:
        rows7, ctx = run_fig7(inp, prec, spec, args.tasks, args.seed, tuple(args.heuristic_p))
        if not rows7:
            continue
        rep += fig7_section(name, prec, rows7, ctx, args, spec, out)
        headline.update(headline_rows(prec, rows7))
        if prec == args.precision[0]:
            rep += ik_and_sweep_section(name, prec, inp, rows7, ctx, spec, out)
    if headline:
        rep += headline_section(name, headline, spec, out)
    rep += fig8_section(name, inp, args, spec, out)
    rep += fig9_section(name, inp, args, spec, out)
    prov = provenance(inp, args, spec)
    rep.md += [f"### Provenance ({name})", "", *prov, ""]
    return RobotReport(name, "\n".join(rep.md), rep.short, prov, headline)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="star-bench", description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--robot",
        nargs="+",
        default=None,
        help="shipped arms or robot files (MJCF / URDF) whose pools to bench (default: the "
        "arms of the --pool pools, else panda and drv90l)",
    )
    ap.add_argument(
        "--pool",
        action="append",
        default=[],
        help="weight pool, by name (star pools) or folder (repeatable; default: every "
        "shipped pool)",
    )
    ap.add_argument(
        "--baselines", default=None, help="folder of baseline networks (default: models/baselines)"
    )
    ap.add_argument(
        "--spec",
        default="star-paper",
        help="hardware spec: a name in models/hardware (star-paper, "
        "star-16kb-macro) or a spec JSON file (default: star-paper)",
    )
    ap.add_argument(
        "--sram", default=None, help="override the spec's SRAM capacity (bytes or e.g. 32KiB)"
    )
    ap.add_argument(
        "--relative-trainer",
        choices=["ppo", "fk"],
        default="ppo",
        help="relative baselines (memory-rich, Fig. 8's relative network): the PPO-trained "
        "<robot>-<kind>-ppo (default; the FK-trained one where it is missing) or the FK-trained "
        "<robot>-<kind>",
    )
    ap.add_argument("--out", default="out/bench", help="folder for CSV, PNG and results.md")
    ap.add_argument("--tasks", type=int, default=20, help="Fig. 7 tasks per method")
    ap.add_argument(
        "--precision",
        nargs="+",
        default=["fp32", "int16"],
        choices=list(PRECISIONS),
        help="the precisions to bench every method at (default: fp32 int16)",
    )
    ap.add_argument(
        "--heuristic-p",
        type=int,
        nargs="+",
        default=list(HEURISTIC_P),
        help="the Heuristic baseline's partition counts (default: "
        + " ".join(map(str, HEURISTIC_P))
        + ")",
    )
    ap.add_argument(
        "--verbose", action="store_true", help="print the full tables, not the compact ones"
    )
    ap.add_argument("--fig8-tasks", type=int, default=10, help="tasks per initial partition")
    ap.add_argument("--fig9-tasks", type=int, default=100, help="runtime tasks per pool")
    ap.add_argument("--seed", type=int, default=0, help="seed of the tasks every table draws")
    ap.add_argument("--quick", action="store_true", help="smoke mode: few tasks, fp32 only")
    ap.add_argument(
        "--fig3",
        action="store_true",
        help="only the paper's Fig. 3 (whole-space network size against DoF) from the shipped "
        "results in models/fig3, with its plot in --out; no training",
    )
    return ap


def main(argv: list[str] | None = None) -> int:
    """Entry point of `star-bench`; a bad spec, robot or pool is one line, exit status 2."""
    from star.files import os_error_line

    try:
        return _main(argv)
    except (ValueError, FileNotFoundError) as exc:  # SpecError and PoolError are ValueErrors
        print(f"star-bench: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a full or read-only --out: the path and what to do
        print(f"star-bench: error: {os_error_line(exc)}", file=sys.stderr)
        return 2


def _main(argv: list[str] | None) -> int:
    args = build_parser().parse_args(argv)
    if args.fig3:
        from star.files import check_output_dir
        from star.paper.fig3 import run_fig3

        return run_fig3(check_output_dir(args.out, "--out"))
    from star.kinematics.robots import load_robot

    if args.robot is None:  # the arms of the pools asked for, else the paper's two
        from star.catalog import resolve_pool
        from star.pool import WeightPool

        refs = [WeightPool.load(resolve_pool(p), check_model=False).robot_name for p in args.pool]
        args.robot = list(dict.fromkeys(refs)) or ["panda", "drv90l"]
    for r in args.robot:  # a shipped name or a file: an unknown one is one line, up front
        load_robot(r)
    if args.quick:
        args.tasks = min(args.tasks, 3)
        args.heuristic_p = [8, 512]
        args.fig8_tasks = 1
        args.fig9_tasks = 2
    import torch

    from star.hardware.accelerator import read_spec_file

    torch.set_num_threads(1)
    sf = read_spec_file(args.spec)
    spec, args.spec_source = sf.spec, str(sf.path)
    if args.sram is not None:
        from star.hardware.sizing import parse_budget

        spec = with_fields(
            spec,
            sram_bytes=parse_budget(args.sram),
            name=f"{spec.name} (SRAM overridden: {args.sram})",
        )
    dropped = [p for p in args.precision if not getattr(spec, f"supports_{p}")]
    args.precision = [p for p in args.precision if p not in dropped]
    if dropped:
        _log(f"spec {spec.name} does not run {dropped}: skipped")
    if args.quick:
        args.precision = args.precision[:1]
    if not args.precision:
        print(
            f"star-bench: error: spec {spec.name} runs none of the precisions asked for",
            file=sys.stderr,
        )
        return 2
    from star.files import atomic_write_bytes, check_output_dir, probe_writable

    out = check_output_dir(args.out, "--out")
    probe_writable(out)  # before the benchmarks run, not after
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    cmd = recorded_command("star-bench", argv)
    parts = [f"# star-bench results\n\ncommand: `{cmd.strip()}`\n"]
    reports = []
    for name in args.robot:
        reports.append(bench_robot(name, args, spec, out))
        parts.append(reports[-1].full)
    # this run's rows only: a CSV an earlier run left in --out does not count
    summary = [{"robot": r.robot, "run": p, **h} for r in reports for p, h in r.headline.items()]
    head_cols = ["robot", "run", "time", "energy", "memory", "success_star", "success_mr"]
    if summary:
        head = (
            f"## Headline, all robots (Memory-rich / STAR; {PAPER_LINE}) [spec `{spec.name}`]"
            f"\n\n{md_table(summary, head_cols)}\n"
        )
        parts.append(head)
    parts.append(f"\n(total wall time {time.monotonic() - t0:.0f} s)\n")
    # the tables first: a results.md that cannot be written then loses nothing computed
    print(render_stdout(args, spec, reports, summary, head_cols, out), flush=True)
    atomic_write_bytes(out / "results.md", "\n".join(parts).encode(), "--out")
    _log(f"wrote {out}/results.md, CSV and PNG files in {time.monotonic() - t0:.0f} s")
    return 0


def abbreviate_runs(text: str, least: int = 6) -> str:
    """Runs of `least` or more consecutive integers ('--retrain 1 2 3 ... 511') written as
    '1 2 ... 511 (511 numbers)', for a terminal; results.md keeps the commands in full."""
    words = text.split(" ")
    num = [int(w.rstrip(";,)")) if w.rstrip(";,)").isdigit() else None for w in words]
    out, i = [], 0
    while i < len(words):
        j = i
        while (
            num[i] is not None
            and j + 1 < len(words)
            and words[j] == words[j].rstrip(";,)")  # punctuation ends a run
            and num[j + 1] == num[j] + 1  # type: ignore[operator]
        ):
            j += 1
        if j - i + 1 >= least:
            tail = words[j][len(str(num[j])) :]
            out += [words[i], words[i + 1], "...", f"{num[j]} ({j - i + 1} numbers){tail}"]
            i = j + 1
        else:
            out.append(words[i])
            i += 1
    return " ".join(out)


def _same_as_warm(row: dict[str, Any], rows: list[dict[str, Any]]) -> bool:
    """A `... / STAR cold` headline row whose ratios equal its `... / STAR` twin's."""
    if not row["run"].endswith(" / STAR cold"):
        return False
    warm = row["run"].removesuffix(" cold")
    twin = [r for r in rows if r["robot"] == row["robot"] and r["run"] == warm]
    keys = ("time", "energy", "memory")
    return bool(twin) and all(math.isclose(row[k], twin[0][k], rel_tol=1e-9) for k in keys)


def render_stdout(
    args: argparse.Namespace,
    spec: Any,
    reports: list[RobotReport],
    summary: list[dict],
    head_cols: list[str],
    out: Path,
) -> str:
    """What a terminal shows: the headline, compact tables per robot, then provenance
    (wrapped to 120 columns); --verbose prints the full results.md tables instead."""
    import textwrap

    lines = ["star-bench: STAR against the paper's Memory-rich and Heuristic baselines"]
    if args.quick:
        lines.append(
            "SMOKE RUN (--quick): a handful of tasks per table, to check the pipeline; "
            "the numbers are not results"
        )
    lines += [f"hardware spec {spec.name}; full tables: {out}/results.md and CSV / PNG files", ""]
    if summary:
        shown = [r for r in summary if not _same_as_warm(r, summary)]
        lines += [
            f"Headline, Memory-rich / STAR ({PAPER_LINE}):",
            text_table(shown, head_cols),
        ]
        if len(shown) < len(summary):
            lines += [
                "(STAR with a cold SRAM per task gives the same ratios, as each STAR task loads",
                "its actor anyway: the `... / STAR cold` rows are in results.md and the CSVs)",
            ]
        lines.append("")
    for rep in reports:
        lines += [f"== {rep.robot} ==", ""]
        lines += [rep.full] if args.verbose else rep.short
    lines += ["Provenance (pools, networks, the commands that made them):"]
    for rep in reports:
        for item in rep.provenance:
            short = abbreviate_runs(item)
            lines += textwrap.wrap(short, 120, subsequent_indent="    ", break_on_hyphens=False)
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
