"""Memory-aware training (paper Algorithm 1): size the actor, search P, train every partition.

1. K = the largest hidden width whose actor fits the budget (star.hardware.sizing).
2. Search the number of azimuth partitions P (powers of two): train the actor
   of partition 0, measure its success rate at tau on held-out targets in
   MuJoCo physics (star.learning.physics, within `max_inferences`), accept at >= rho.
   A failure doubles P (halves the partition); a success tries fewer
   partitions (the network is then more capable than the budget needs, so a
   coarser split may do). The result is the smallest P that succeeds, found
   by exponential then binary search over log2 P. Every evaluated
   (robot, budget, precision, K, trainer, P, success) is appended to
   search.json in the output folder; records from other budgets (--bounds
   FILE) narrow the interval, assuming success grows with P and with the
   budget: a success at P with a budget <= M means P suffices at M (an upper
   bound), a failure at P with a budget >= M means P does not (a lower bound).
3. Train partitions 1..P-1 (optionally in N worker processes, one torch
   thread each) and store every finished partition in the weight pool
   atomically. A killed run restarted with the same command reuses the
   search records, the candidate partition-0 actors, and every finished
   partition; a PPO partition that was cut off mid-way continues from its
   checkpoint.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from star.files import FolderBusyError, atomic_write_json, folder_lock
from star.layers import Layers, layers_npz, npz_layers
from star.learning.envs import ReachConfig
from star.learning.fk_trainer import FKConfig
from star.learning.physics import evaluate_actor
from star.learning.ppo import PPOConfig

# the defaults of `star train` are its "star" preset's (re-exported here)
from star.learning.presets import default_ppo_config, default_reach_config
from star.learning.transfer import wave_parents
from star.pool import N_LAYERS, PoolError, WeightPool, check_layers
from star.provenance import recorded_command

TRAINERS = ("ppo", "fk", "fk+ppo")


@dataclass
class TrainSpec:
    """Everything that determines one partition's actor (seed included)."""

    robot: str
    K: int
    trainer: str = "ppo"
    seed: int = 0
    reach: ReachConfig = field(default_factory=ReachConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    fk: FKConfig = field(default_factory=FKConfig)
    eval_targets: int = 1000  # MuJoCo-physics held-out tasks per partition
    max_inferences: int = 15
    threads: int = 1
    bank_size: int = 200_000  # training targets per partition
    # hold joint 1 to one arm family in sectors it cannot point at (star.learning.arm_family)
    arm_families: bool = True

    def to_dict(self) -> dict[str, Any]:
        return {
            "robot": self.robot,
            "K": self.K,
            "trainer": self.trainer,
            "seed": self.seed,
            "reach": self.reach.to_dict(),
            "ppo": self.ppo.to_dict(),
            "fk": self.fk.to_dict(),
            "eval_targets": self.eval_targets,
            "max_inferences": self.max_inferences,
            "bank_size": self.bank_size,
            "arm_families": self.arm_families,
        }


def family_window(spec: TrainSpec, robot: Any, P: int, key: int) -> Any:
    """The joint-1 window the actor of key (partition i, or P + i: its inner actor)
    trains in (star.learning.arm_family), or None."""
    from star.learning.arm_family import joint1_window

    if key >= P:
        return _inner(robot, P, key).window
    return joint1_window(robot, P, key) if spec.arm_families else None


def _inner(robot: Any, P: int, key: int) -> Any:
    """The inner band of actor key P + i (star.learning.arm_family.inner_band)."""
    from star.learning.arm_family import inner_band

    band = inner_band(robot, P, key - P)
    if band is None:
        raise ValueError(f"partition {key - P} of {P} has no inner band (star.learning.arm_family)")
    return band


def _env(spec: TrainSpec, robot: Any, P: int, key: int, num_envs: int, group: int) -> Any:
    from star.learning.envs import TorchReachEnv

    w = family_window(spec, robot, P, key)
    return TorchReachEnv(
        robot,
        P,
        key % P,
        num_envs,
        spec.reach,
        seed=spec.seed,
        bank_size=spec.bank_size,
        group=group,
        joint1_window=None if w is None else (w.lo, w.hi),
        r_xy_max=_inner(robot, P, key).r_xy_max if key >= P else None,
    )


def ppo_env(spec: TrainSpec, robot: Any, P: int, i: int) -> Any:
    """The kinematic environment PPO trains partition i of P in (spec's tasks and groups)."""
    return _env(spec, robot, P, i, spec.ppo.num_envs, spec.ppo.group_size)


def train_partition(spec: TrainSpec, P: int, i: int, run_dir: str | None) -> dict[str, Any]:
    """Train the actor of key i (partition i of P, or i - P's inner actor on its inner
    band) and evaluate it in physics. Returns layers + measurements.

    Runs in a worker process too, so it takes and returns plain data.
    """
    import torch

    from star.kinematics.robots import load_robot

    torch.set_num_threads(spec.threads)
    robot = load_robot(spec.robot)
    t0 = time.monotonic()
    extra: dict[str, Any] = {}
    window = family_window(spec, robot, P, i)
    if window is not None:
        extra["joint1_window"] = window.to_dict()
    if spec.trainer in ("fk", "fk+ppo"):
        from star.learning.fk_trainer import train_fk

        env = _env(spec, robot, P, i, 1, 1)
        fk_res = train_fk(
            env,
            spec.K,
            spec.fk,
            seed=spec.seed,
            run_dir=_sub(run_dir, "fk"),
            progress=f"{_what(i, P)}, FK:",
        )
        layers = fk_res.layers
        extra["fk_seconds"] = fk_res.seconds
        extra["fk_kinematic_success"] = fk_res.success
    if spec.trainer in ("ppo", "fk+ppo"):
        from star.learning.ppo import train_ppo

        env = ppo_env(spec, robot, P, i)
        warm = None
        ppo_cfg = spec.ppo
        if spec.trainer == "fk+ppo":
            fk_actor = fk_res.actor
            # The FK actor reads every input and is already precise: keep all inputs and
            # start the exploration small (std e^-5 of the half range, about 0.02 rad).
            # (hard-task draws need a target-only actor, so they are off here)
            ppo_cfg = replace(
                spec.ppo,
                actor_inputs="all",
                init_log_std=min(spec.ppo.init_log_std, -5.0),
                hard_tasks=None,
            )

            def warm(actor: Any) -> None:
                actor.net.load_state_dict(fk_actor.net.state_dict())

        res = train_ppo(
            env,
            spec.K,
            ppo_cfg,
            seed=spec.seed,
            run_dir=_sub(run_dir, "ppo"),
            init_actor=warm,
            progress=f"{_what(i, P)}, PPO:",
        )
        layers = res.layers
        extra["ppo_iterations"] = res.iterations
        extra["ppo_seconds"] = res.seconds
        extra["ppo_kinematic_success"] = res.success
    extra["trainer"] = spec.trainer
    return _measured(spec, robot, P, i, layers, time.monotonic() - t0, extra)


def _measured(
    spec: TrainSpec,
    robot: Any,
    P: int,
    i: int,
    layers: Any,
    train_s: float,
    extra: dict[str, Any],
) -> dict[str, Any]:
    """A trained actor's result (key i: partition i, or P + i for its inner actor, then
    on its inner band): its layers and its success in MuJoCo physics."""
    band = {"r_xy_max_m": _inner(robot, P, i).r_xy_max} if i >= P else {}
    ev = evaluate_actor(
        robot,
        layers,
        P,
        i % P,
        n_targets=spec.eval_targets,
        max_inferences=spec.max_inferences,
        tau=spec.reach.tau,
        seed=spec.seed + 1,
        r_xy_max=band.get("r_xy_max_m"),
    )
    return {
        "partition": i,
        **band,
        "layers": [(np.asarray(W), np.asarray(b)) for W, b in layers],
        "train_seconds": train_s,
        "success_rate": ev["success"],
        "success_one_shot": ev["success_one_shot"],
        "median_distance_m": ev["median_distance_m"],
        "p95_distance_m": ev["p95_distance_m"],
        "eval_targets": spec.eval_targets,
        **extra,
    }


def transfer_partition(
    spec: TrainSpec,
    P: int,
    i: int,
    sources: dict[int, Any],
    rho: float,
    max_seconds: float,
    run_dir: str | None,
) -> dict[str, Any]:
    """Partition i from trained partitions' actors (`sources`: partition -> layers; its
    wave neighbours and the seeds),
    turned into sector i (star.learning.transfer): every (neighbour, joint-1 shift) is checked on
    PPO's held-out targets of sector i (kinematic, one shot), the best kept and measured
    in physics like any partition; if that success (the one rho is about) is below rho,
    PPO fine-tunes it for at most max_seconds (stopping at rho) and it is measured again.
    Below rho means below by more than twice the measurement's standard error, so noise
    alone does not start a fine-tune. Runs in a worker process too, so it takes and
    returns plain data."""
    import torch

    from star.kinematics.robots import load_robot
    from star.learning.actor import held_out_tasks, one_shot_checks
    from star.learning.ppo import train_ppo
    from star.learning.transfer import joint_shifts, turn_actor
    from star.pool import layers_to_torch

    torch.set_num_threads(spec.threads)
    robot = load_robot(spec.robot)
    t0 = time.monotonic()
    cfg = spec.ppo
    env = ppo_env(spec, robot, P, i)
    starts, targets = held_out_tasks(env, cfg.eval_targets, spec.seed)
    cands = [
        (j, beta, turn_actor(robot, layers, j, i, P, beta))
        for j, layers in sorted(sources.items())
        for beta in joint_shifts(robot, j, i, P)
    ]
    dists = one_shot_checks([layers_to_torch(c[2]) for c in cands], env, starts, targets)
    scores = [(float((d <= spec.reach.tau).float().mean()), -float(d.median())) for d in dists]
    k = max(range(len(cands)), key=lambda c: scores[c])
    src, beta, layers = cands[k]
    window = family_window(spec, robot, P, i)
    extra: dict[str, Any] = {
        **({} if window is None else {"joint1_window": window.to_dict()}),
        "start_from": {"partition": src, "joint1_shift_rad": beta},
        "candidates": [
            {"partition": j, "joint1_shift_rad": b, "kinematic_success": sc[0]}
            for (j, b, _), sc in zip(cands, scores, strict=True)
        ],
        "kinematic_success_before": scores[k][0],
        "ppo_iterations": 0,
        "trainer": "turned",
    }
    # The measurement has n tasks, so a partition as good as rho reads rho +- its standard
    # error; fine-tune only one that is below rho by more than twice that. (Until
    # 2026-12-18 the gate was the kinematic one-shot check, which fine-tuned turned UR5e
    # actors that physics put at 0.998, with up to 15 inferences, against rho = 0.99.)
    n = spec.eval_targets
    extra["fine_tune_below"] = rho - 2.0 * math.sqrt(rho * (1.0 - rho) / n)
    extra["kinematic_success_after"] = scores[k][0]
    turned = _measured(spec, robot, P, i, layers, time.monotonic() - t0, extra)
    if turned["success_rate"] >= extra["fine_tune_below"] or max_seconds <= 0:
        return turned
    extra["physics_success_before"] = turned["success_rate"]
    # reads p_tar only (the default trainer's actors): keep it so; else read all inputs
    target_only = not np.any(np.asarray(layers[0][0])[:, : robot.dof + 3] != 0) and not (
        np.any(np.asarray(layers[0][0])[:, -1] != 0)
    )
    ft = replace(
        cfg,
        init_log_std=WARM_LOG_STD,
        max_seconds=max_seconds,
        stop_success=rho,
        keep_best=True,
        actor_inputs="target" if target_only else "all",
        hard_tasks=cfg.hard_tasks if target_only else None,
    )
    res = train_ppo(
        env,
        spec.K,
        ft,
        seed=spec.seed,
        run_dir=_sub(run_dir, "ppo"),
        init_actor=lambda actor: actor.import_layers(layers),
        progress=False,
    )
    layers = res.layers
    extra.update(ppo_iterations=res.iterations, ppo_seconds=res.seconds, trainer="turned+ppo")
    extra["kinematic_success_after"] = res.success
    return _measured(spec, robot, P, i, layers, time.monotonic() - t0, extra)


# Initial log-std (normalised action units) of a fine-tuned warm start: about where the
# steered std of a converged seed partition ends (e^-5.5 = 0.004 of the half range), so
# that the first updates do not explore far from an actor that already works.
WARM_LOG_STD = -5.5


def _sub(run_dir: str | None, name: str) -> str | None:
    return None if run_dir is None else str(Path(run_dir) / name)


# ---- partition-count search --------------------------------------------------------------


def load_records(paths: Sequence[str | os.PathLike]) -> list[dict[str, Any]]:
    recs: list[dict[str, Any]] = []
    for p in paths:
        p = Path(p)
        if p.is_dir():
            p = p / "search.json"
        from star.files import read_input

        try:
            found = json.loads(read_input(p, "search record file"))["records"]
        except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError):
            raise ValueError(f"search record file {p} is not a search record") from None
        if not isinstance(found, list) or not all(isinstance(r, dict) for r in found):
            raise ValueError(f"search record file {p} is not a search record")
        recs += found
    return recs


def prior_bounds(
    records: list[dict[str, Any]], robot: str, budget: int, precision: str, trainer: str
) -> tuple[int | None, int | None]:
    """(largest P known to fail, smallest P known to succeed) implied at this budget."""
    fail, ok = None, None
    for r in records:
        if (r["robot"], r["precision"], r["trainer"]) != (robot, precision, trainer):
            continue
        if r["accepted"] and r["budget_bytes"] <= budget:
            ok = r["P"] if ok is None else min(ok, r["P"])
        if not r["accepted"] and r["budget_bytes"] >= budget:
            fail = r["P"] if fail is None else max(fail, r["P"])
    return fail, ok


def next_candidate(fail: int | None, ok: int | None, start: int, max_P: int) -> int | None:
    """Next P (power of two) to try, or None when the search is decided.

    fail: largest P known to fail; ok: smallest P known to succeed.
    """
    if ok is not None and fail is not None and ok <= fail:
        ok = None  # inconsistent history (noise): trust the failure, search upwards
    if ok is None:
        p = start if fail is None else max(start, 2 * fail)
        return p if p <= max_P else None
    lo = 0 if fail is None else int(math.log2(fail)) + 1  # smallest exponent not known bad
    hi = int(math.log2(ok))
    if lo >= hi:
        return None
    return 2 ** ((lo + hi) // 2)


def run_search(
    spec: TrainSpec,
    budget: int,
    precision: str,
    rho: float,
    out: Path,
    start_P: int = 1,
    max_P: int = 4096,
    bounds_files: list[str] | None = None,
) -> tuple[int, dict[str, Any]]:
    """Algorithm 1, lines 2-11: the smallest power-of-two P whose partition 0 reaches rho."""
    rec_path = out / "search.json"
    own = json.loads(rec_path.read_text())["records"] if rec_path.is_file() else []
    # Acceptance is re-judged against this run's rho (records keep the measured success).
    prior = [{**r, "accepted": r["success"] >= rho} for r in load_records(bounds_files or [])]
    results: dict[int, dict[str, Any]] = {}
    key = (spec.robot, budget, precision, spec.trainer, spec.seed)
    for r in own:
        if (r["robot"], r["budget_bytes"], r["precision"], r["trainer"], r["seed"]) == key:
            results[r["P"]] = {**r, "accepted": r["success"] >= rho}
    while True:
        fail, ok = prior_bounds(
            prior + list(results.values()), spec.robot, budget, precision, spec.trainer
        )
        P = next_candidate(fail, ok, start_P, max_P)
        if P is None and ok is not None and ok not in results:
            P = ok  # decided by prior records alone: its partition 0 is still needed
        if P is None or P in results:
            break
        cand = out / "search" / f"P{P:05d}"
        print(f"star train: search: trying P = {P} (known fail {fail}, ok {ok})", file=sys.stderr)
        res = train_partition(spec, P, 0, str(cand / "train"))
        _save_layers(cand / "partition_0000.npz", res["layers"])
        rec = {
            "robot": spec.robot,
            "budget_bytes": budget,
            "precision": precision,
            "K": spec.K,
            "trainer": spec.trainer,
            "seed": spec.seed,
            "P": P,
            "success": res["success_rate"],
            "success_one_shot": res["success_one_shot"],
            "accepted": res["success_rate"] >= rho,
            "rho": rho,
            "train_seconds": res["train_seconds"],
            "median_distance_m": res["median_distance_m"],
        }
        results[P] = rec
        own.append(rec)
        atomic_write_json(rec_path, {"records": own})
    fail, ok = prior_bounds(list(results.values()), spec.robot, budget, precision, spec.trainer)
    if ok is None:
        _, ok_prior = prior_bounds(prior, spec.robot, budget, precision, spec.trainer)
        raise ValueError(
            f"no P up to {max_P} reached success {rho} at this budget "
            f"(tried {sorted(results)}; prior bound {ok_prior}); raise --max-partitions, "
            "the training time, or the budget"
        )
    return ok, results[ok]


def _save_layers(path: Path, layers: Layers) -> None:
    from star.files import atomic_write_bytes

    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, layers_npz(layers))


def _load_layers(path: Path) -> Layers:
    return npz_layers(path.read_bytes(), N_LAYERS)


# ---- the whole run -----------------------------------------------------------------------


def _die_with_parent(parent_pid: int) -> None:
    """In a worker: end when the parent process does (Linux), so that killing `star train`
    does not leave its workers training partitions nobody will store. A restart continues
    PPO partitions from their checkpoints (FK partitions, minutes long, start over)."""
    if sys.platform.startswith("linux"):
        import ctypes
        import signal

        PR_SET_PDEATHSIG = 1
        ctypes.CDLL(None).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
        if os.getppid() != parent_pid:  # the parent was gone before the call
            os._exit(1)


def train_pool(
    spec: TrainSpec,
    budget: int,
    precision: str,
    out: str | os.PathLike,
    P: int | None = None,
    rho: float = 0.98,
    workers: int = 1,
    start_P: int = 1,
    max_P: int = 4096,
    bounds_files: list[str] | None = None,
    command: str | None = None,
    only: list[int] | None = None,
    transfer: TransferSpec | None = None,
    retrain: list[int] | str | None = None,
) -> WeightPool:
    """Algorithm 1 end to end; P given skips the search. Resumes whatever `out` holds.

    transfer: train the partitions by transfer between sectors (TransferSpec); None
    trains every partition from scratch.
    retrain: stored partitions to train again, or "families" (every sector joint 1
    cannot point at, star.learning.arm_family). The new actor replaces the stored one only if
    its physics success is higher; either way pool.json keeps both records.
    """

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    try:
        with folder_lock(out, "weight pool"):
            return _train_pool_locked(
                spec,
                budget,
                precision,
                out,
                P,
                rho,
                workers,
                start_P,
                max_P,
                bounds_files,
                command,
                only,
                transfer,
                retrain,
            )
    except FolderBusyError as exc:
        raise PoolError(str(exc)) from None


def _open_pool(
    spec: TrainSpec,
    budget: int,
    precision: str,
    pool_dir: Path,
    P: int,
    rho: float,
    robot: Any,
    command: str | None,
    transfer: TransferSpec | None,
    search_rec: dict[str, Any] | None,
) -> WeightPool:
    """The pool in pool_dir, checked against this command (or a new one); a command that
    continues it is recorded."""
    from star.kinematics.task_space import fit_task_space

    if (pool_dir / "pool.json").is_file():
        pool = WeightPool.load(pool_dir, robot)
        if pool.meta["robot"] != robot.ref:
            raise PoolError(
                f"{pool_dir} holds a pool for robot {pool.meta['robot']!r}, this command asks "
                f"for {robot.ref!r} (another floor, end effector or lock); use another --out"
            )
        pool.remove_strays()
        want = {
            "P": P,
            "K": spec.K,
            "precision": precision,
            "trainer": spec.trainer,
            "seed": spec.seed,
            "budget_bytes": budget,
        }
        have = {k: pool.meta.get(k) for k in want}
        if have != want:
            raise PoolError(
                f"{pool_dir} holds a pool made with {have}, this command asks for {want}; "
                "use another --out or the same options"
            )
        rec = pool.meta.get("transfer")
        if transfer is not None and rec is not None:
            # a pool from before a setting existed records it when it is continued
            req, mine = rec.get("requested", {}), transfer.to_dict()
            if {k: mine.get(k) for k in req} != req:
                raise PoolError(
                    f"{pool_dir} was trained by transfer with {req}, this command asks for "
                    f"{mine}; use the same --seeds, --fine-tune-seconds and --family-fk-steps"
                )
            if req != mine:
                rec["requested"] = mine
                pool.save_meta()
        # A pool continued by another command (say, without --only) records it, so its
        # metadata says how every partition was made.
        cmd = command or recorded_command(None)
        if cmd != pool.meta.get("command") and cmd not in pool.meta.get("later_commands", []):
            pool.meta.setdefault("later_commands", []).append(cmd)
            pool.save_meta()
    else:
        pool = WeightPool.create(
            pool_dir,
            robot=robot,
            P=P,
            K=spec.K,
            precision=precision,
            budget_bytes=budget,
            trainer=spec.trainer,
            train_config=spec.to_dict(),
            seed=spec.seed,
            command=command or recorded_command(None),
            task_space=fit_task_space(robot).to_dict(),
            extra={
                "rho": rho,
                "search": search_rec,
                "training_fidelity": "kinematic (servo reaches the command); "
                "success_rate measured in MuJoCo physics",
            },
        )
    return pool


def _summary(rec: dict[str, Any]) -> dict[str, Any]:
    """A partition's record as kept beside the one that replaced it (or that it beat):
    without its file, the per-start candidate list, which would double pool.json, its
    inner actor's record, which stays where it is, and its own history (the records it
    replaced or beat), so one level is kept: nested, the P = 512 pool's histories had
    grown to a third of its pool.json."""
    drop = ("file", "sha256", "candidates", "inner", "replaced", "retrained")
    return {k: _short(v) for k, v in rec.items() if k not in drop}


def _short(v: Any) -> Any:
    """v with its floats to 6 significant digits (a kept record's measurements; their
    noise is far larger), recursively through dicts and lists."""
    if isinstance(v, float):
        return float(f"{v:.6g}")
    if isinstance(v, dict):
        return {k: _short(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_short(x) for x in v]
    return v


def _what(key: int, P: int) -> str:
    return f"partition {key}" if key < P else f"partition {key - P}'s inner actor"


def _scores_higher(new: dict[str, Any], old: dict[str, Any]) -> bool:
    """Whether a retrained partition beats the stored one. Turned actors carry a kinematic
    check on the same held-out tasks (`kinematic_success_after`, PPOConfig.eval_targets of
    them, 4,096 by default, against the physics check's --eval-targets, 250 in the
    complete pools' commands); where both records have one it decides and physics breaks
    a tie, else physics decides. (With 250 physics tasks, two actors near 0.99 tie or
    swap by chance: a re-turn from a better seed kept the old actors.)"""
    kn, ko = new.get("kinematic_success_after"), old.get("kinematic_success_after")
    if kn is not None and ko is not None and kn != ko:
        return kn > ko
    return new["success_rate"] > old["success_rate"]


class _Store:
    """Stores each trained partition as it lands, with a progress line. A retrained
    partition (in `redo`) replaces the stored one only if it scores higher
    (_scores_higher)."""

    def __init__(self, pool: WeightPool, t0: float, n_todo: int, redo: set[int]) -> None:
        self.pool, self.t0, self.n_todo, self.redo = pool, t0, n_todo, redo
        self.stored: list[float] = []  # when each partition of this run was stored

    def __call__(self, res: dict[str, Any]) -> None:
        i = res.pop("partition")
        if i in self.redo:
            self.redo.discard(i)
            old = _summary(self.pool.info(i))
            if not _scores_higher(res, old):
                self._keep_stored(i, old, res)
                return
            res["replaced"] = old
        self.pool.write_partition(i, res.pop("layers"), **res)
        self.stored.append(time.monotonic())
        self._report(i, res)

    def _keep_stored(self, i: int, old: dict[str, Any], res: dict[str, Any]) -> None:
        res.pop("layers")
        tries = [*self.pool.info(i).get("retrained", []), _summary(res)]
        self.pool.info(i)["retrained"] = tries  # the stored record itself
        self.pool.save_meta()
        self.stored.append(time.monotonic())
        kin = ""
        if "kinematic_success_after" in res and "kinematic_success_after" in old:
            kin = (
                f" (kinematic {res['kinematic_success_after']:.4f} against "
                f"{old['kinematic_success_after']:.4f})"
            )
        print(
            f"star train: {_what(i, self.pool.P)} retrained to {res['success_rate']:.3f}, "
            f"not above the stored {old['success_rate']:.3f}{kin}: kept the stored one",
            file=sys.stderr,
        )

    def _report(self, i: int, res: dict[str, Any]) -> None:
        from star.progress import clock

        stored = self.stored
        left = self.n_todo - len(stored)
        pace = f"; {clock(stored[-1] - self.t0)} so far"
        if len(stored) >= 3:  # the pace since the first one (seeds take far longer)
            rate = (stored[-1] - stored[0]) / (len(stored) - 1)
            pace += f", about {clock(rate * left)} to go at the recent pace"
        how = ""
        if "start_from" in res:
            how = (
                f" (from partition {res['start_from']['partition']}: kinematic "
                f"{res['kinematic_success_before']:.3f} -> {res['kinematic_success_after']:.3f}, "
                f"{res['ppo_iterations']} PPO iterations)"
            )
        print(
            f"star train: {_what(i, self.pool.P)} stored "
            f"({len(self.pool.finished())}/{self.pool.P}), "
            f"success {res['success_rate']:.3f}, {res['train_seconds']:.0f}s{how}"
            + (pace if left > 0 else ""),
            file=sys.stderr,
        )


def _train_pool_locked(
    spec: TrainSpec,
    budget: int,
    precision: str,
    out: Path,
    P: int | None,
    rho: float,
    workers: int,
    start_P: int,
    max_P: int,
    bounds_files: list[str] | None,
    command: str | None,
    only: list[int] | None,
    transfer: TransferSpec | None,
    retrain: list[int] | str | None = None,
) -> WeightPool:
    from star.kinematics.robots import load_robot

    robot = load_robot(spec.robot)
    search_rec = None
    if P is None:
        P, search_rec = run_search(spec, budget, precision, rho, out, start_P, max_P, bounds_files)
    pool = _open_pool(spec, budget, precision, out, P, rho, robot, command, transfer, search_rec)
    if search_rec is not None and 0 not in pool.finished():
        layers = _load_layers(out / "search" / f"P{P:05d}" / "partition_0000.npz")
        pool.write_partition(
            0,
            check_layers(layers, robot.dof, spec.K),
            success_rate=search_rec["success"],
            success_one_shot=search_rec["success_one_shot"],
            median_distance_m=search_rec["median_distance_m"],
            train_seconds=search_rec["train_seconds"],
            from_search=True,
        )
    wanted = range(P) if only is None else sorted(set(only))
    if any(not 0 <= i < P for i in wanted):
        raise ValueError(f"--only partitions must be in [0, {P}), got {only}")
    # the inner actors of the split sectors behind the base (star.learning.arm_family), keys P + i
    inner = {P + i for i in _split_sectors(spec, robot, P, transfer)}
    wanted = sorted(set(wanted) | {k for k in inner if k - P in wanted})
    redo = _retrain_set(retrain, spec, robot, P) & set(pool.finished_keys())
    redo_all = set(redo)  # redo empties as the retrained partitions land
    wanted = sorted(set(wanted) | redo)
    t0 = time.monotonic()
    todo = [i for i in wanted if i not in pool.finished_keys() or i in redo]
    _announce(spec, len(todo), workers, transfer)
    store = _Store(pool, t0, len(todo), redo)

    run_root = out / "train"

    def run_dir(i: int) -> str:
        # a retrain starts afresh (the stored partition's run folder holds its finished
        # checkpoints) and resumes in its own folder if it is stopped
        where = run_root / f"partition_{i % P:04d}" / ("inner" if i >= P else "")
        return str(where / ("retrain" if i in redo_all else ""))

    def train_job(i: int) -> tuple[Any, tuple]:
        seed_spec = spec
        if transfer is not None and transfer.seed_trainer:
            seed_spec = replace(spec, trainer=transfer.seed_trainer)
        return train_partition, (seed_spec, P, i, run_dir(i))

    jobs: dict[int, tuple[list[int], Any]]
    if transfer is None or P == 1:
        jobs = {i: ([i - P] if i >= P else [], train_job) for i in wanted}
    else:
        if "transfer" not in pool.meta:
            pool.meta["transfer"] = {"requested": transfer.to_dict(), "seeds": None}
            pool.save_meta()
        pool.meta["transfer"]["rho"] = rho  # the bar this run fine-tunes to
        seeds = _resolve_seeds(pool, spec, P, rho, transfer, wanted, train_job, workers, store)
        # A partition starts from the best of its wave neighbours and of every seed turned
        # into its sector: a seed trained elsewhere may carry over better than the
        # neighbours' (itself a seed turned, where they were not fine-tuned).
        starts = {i: sorted(set(ps) | set(seeds)) for i, ps in wave_parents(P, seeds).items()}

        def transfer_job(i: int) -> tuple[Any, tuple]:
            sources = {j: pool.actor(j) for j in starts[i]}
            args = (spec, P, i, sources, rho, transfer.fine_tune_seconds, run_dir(i))
            return transfer_partition, args

        family = _family_sectors(spec, robot, P, transfer)

        def family_job(i: int) -> tuple[Any, tuple]:
            fam = replace(
                spec,
                trainer="fk+ppo",
                fk=replace(spec.fk, max_steps=transfer.family_fk_steps),
                ppo=replace(spec.ppo, max_seconds=transfer.fine_tune_seconds, stop_success=rho),
            )
            return train_partition, (fam, P, i, run_dir(i))

        def job(i: int) -> Any:
            if i in family or i >= P:
                return family_job
            return train_job if i in seeds else transfer_job

        def deps(i: int) -> list[int]:
            # an inner actor is stored beside its partition's, so after it
            return [i - P] if i >= P else ([] if i in family else starts.get(i, []))

        jobs = {i: (deps(i), job(i)) for i in wanted}
    _run_jobs(pool, jobs, workers, store, redo)
    runs = pool.meta.setdefault("train_wall_seconds_runs", [])
    runs.append(time.monotonic() - t0)
    pool.meta["train_wall_seconds_this_run"] = runs[-1]
    pool.meta["train_wall_seconds_total"] = sum(runs)
    pool.meta["training_seconds_total"] = sum(
        float(e.get("train_seconds", 0.0)) for e in pool.meta["partitions"].values()
    )
    pool.save_meta()
    return pool


def _retrain_set(retrain: list[int] | str | None, spec: TrainSpec, robot: Any, P: int) -> set[int]:
    if retrain is None:
        return set()
    if retrain == "families":
        from star.learning.arm_family import split_sectors, wrap_sectors

        if not spec.arm_families:
            raise ValueError("--retrain families needs the arm families (drop --no-arm-families)")
        return set(wrap_sectors(robot, P)) | {P + i for i in split_sectors(robot, P)}
    from star.learning.arm_family import split_sectors

    inner = {P + i for i in split_sectors(robot, P)} if spec.arm_families else set()
    if isinstance(retrain, str) or any(not 0 <= int(i) < P and i not in inner for i in retrain):
        raise ValueError(
            f"--retrain takes partitions in [0, {P}), P + i for partition i's inner actor "
            f"({sorted(inner)[:3] or 'none at this P'}...) or 'families', got {retrain}"
        )
    return {int(i) for i in retrain}


def _split_sectors(spec: TrainSpec, robot: Any, P: int, transfer: TransferSpec | None) -> set[int]:
    """Sectors whose near targets get an inner actor (star.learning.arm_family.inner_band): with
    the arm families on, in a transfer run that trains families."""
    from star.learning.arm_family import split_sectors

    if transfer is None or not spec.arm_families or transfer.family_fk_steps <= 0 or P == 1:
        return set()
    return set(split_sectors(robot, P))


def _family_sectors(spec: TrainSpec, robot: Any, P: int, transfer: TransferSpec) -> set[int]:
    """Sectors a transfer run trains from scratch in their arm family's window: turned
    actors and their fine-tunes stay near 0.85 there (docs/training.md, the joint-1 wrap)."""
    from star.learning.arm_family import wrap_sectors

    if not spec.arm_families or transfer.family_fk_steps <= 0:
        return set()
    return set(wrap_sectors(robot, P))


def _announce(spec: TrainSpec, n: int, workers: int, transfer: TransferSpec | None) -> None:
    """Before a long run: how long it can take at most (every partition to its limit)."""
    if n == 0:
        return
    each = spec.ppo.max_seconds if spec.trainer == "ppo" else spec.fk.max_seconds
    if spec.trainer == "fk+ppo":
        each = spec.fk.max_seconds + spec.ppo.max_seconds
    if not math.isfinite(each):
        return
    if transfer is not None:  # up to two seeds in full, the rest fine-tuned at most
        seeds = min(n, 2)
        total = seeds * each + (n - seeds) * transfer.fine_tune_seconds
        how = (
            "by transfer: up to two seeds train in full, the rest are turned and fine-tuned "
            f"for at most {transfer.fine_tune_seconds:.0f} s only where needed"
        )
    else:
        total = n * each
        how = "each partition trains until it reaches rho or its limit"
    worst = total / max(1, min(workers, n))
    if worst >= 3600:
        print(
            f"star train: {n} partitions to train; at most about {worst / 3600:.1f} hours with "
            f"{workers} worker(s) if each runs to its limit ({how}). Stop any time: the same "
            "command continues.",
            file=sys.stderr,
        )


@dataclass
class TransferSpec:
    """Pool training by transfer: seed partitions trained in full, every other one started
    from its neighbours' turned actors (star.learning.transfer) and fine-tuned only below rho."""

    seeds: list[int] | None = None  # None: partition 0, plus the sector it serves worst
    fine_tune_seconds: float = 120.0
    # trainer of the seeds not yet trained (None: the pool's); recorded per partition
    seed_trainer: str | None = None
    # a sector joint 1 cannot point at (star.learning.arm_family) trains from scratch in its
    # family's window: this many FK steps (a step count, not seconds, so that the
    # learning rate anneals fully and a rerun is the same), then PPO for at most
    # fine_tune_seconds
    family_fk_steps: int = 12_000

    def to_dict(self) -> dict[str, Any]:
        seeds = "auto" if self.seeds is None else sorted(set(self.seeds))
        return {
            "seeds": seeds,
            "fine_tune_seconds": self.fine_tune_seconds,
            "family_fk_steps": self.family_fk_steps,
        }


def _resolve_seeds(
    pool: WeightPool,
    spec: TrainSpec,
    P: int,
    rho: float,
    transfer: TransferSpec,
    wanted: Any,
    train_job: Any,
    workers: int,
    store: Any,
) -> list[int]:
    """The seed partitions of a transfer run, recorded in pool.json (a resumed run keeps
    them). "auto": partition 0 is trained first; the second seed is the sector where its
    turned actor scores worst, when that is below rho (the arm needs another
    configuration there, which a fine-tune from a turned neighbour rarely finds)."""
    from star.kinematics.robots import load_robot
    from star.learning.transfer import turned_scores

    rec = pool.meta.get("transfer", {})
    if rec.get("seeds") is not None:
        return list(rec["seeds"])
    if transfer.seeds is not None:
        seeds = sorted(set(transfer.seeds))
        if any(not 0 <= s < P for s in seeds):
            raise ValueError(f"--seeds must be in [0, {P}), got {transfer.seeds}")
    else:
        if 0 not in pool.finished():
            if 0 not in wanted:
                raise ValueError(
                    "transfer starts from partition 0: train it first (--only 0) or "
                    "train without transfer (--no-transfer)"
                )
            _run_jobs(pool, {0: ([], train_job)}, workers, store)
        robot = load_robot(spec.robot)
        scores = turned_scores(robot, pool.actor(0), 0, P, tau=spec.reach.tau)
        # family sectors train on their own (_family_sectors), so they are not seeds
        open_ = np.ones(P, dtype=bool)
        open_[sorted(_family_sectors(spec, robot, P, transfer))] = False
        worst = int(np.flatnonzero(open_)[np.argmin(scores[open_])])
        seeds = [0] + ([worst] if scores[worst] < rho and worst != 0 else [])
        rec["turned_seed0_kinematic_success"] = [round(float(x), 4) for x in scores]
        print(
            f"star train: partition 0 turned into every sector scores {scores.min():.3f}-"
            f"{scores.max():.3f} (kinematic); seeds {seeds}",
            file=sys.stderr,
        )
    rec["seeds"] = seeds
    pool.meta["transfer"] = rec
    pool.save_meta()
    return seeds


def _run_jobs(
    pool: WeightPool,
    jobs: dict[int, tuple[list[int], Any]],
    workers: int,
    store: Any,
    redo: set[int] | None = None,
) -> None:
    """Run every job whose partition is not stored yet (or is in `redo`, which `store`
    empties as they land), each once its dependencies are stored (in this process, or
    in `workers` processes with one torch thread each)."""
    redo = set() if redo is None else redo
    have = set(pool.finished_keys())
    pending = {i: job for i, job in jobs.items() if i not in have or i in redo}
    for i, (deps, _) in pending.items():
        missing = [d for d in deps if d not in pending and d not in have]
        if missing:
            raise ValueError(
                f"partition {i} starts from partition(s) {missing}, which are neither trained "
                "nor asked for: add them to --only"
            )

    def ready() -> list[int]:
        done = set(pool.finished_keys()) - redo
        return sorted(i for i, (deps, _) in pending.items() if all(d in done for d in deps))

    if workers <= 1:
        while pending:
            if not ready():  # cannot happen: every dependency is a seed or nearer one
                raise RuntimeError(f"partitions {sorted(pending)} wait on each other")
            i = ready()[0]
            fn, args = pending.pop(i)[1](i)
            store(fn(*args))
        return
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, wait

    with ProcessPoolExecutor(
        max_workers=workers,
        mp_context=mp.get_context("spawn"),
        initializer=_die_with_parent,
        initargs=(os.getpid(),),
    ) as ex:
        running: set[Any] = set()
        while pending or running:
            for i in ready():
                fn, args = pending.pop(i)[1](i)
                args = (replace(args[0], threads=1), *args[1:])  # spec first: one thread each
                running.add(ex.submit(fn, *args))
            if not running:  # cannot happen: every dependency is a seed or nearer one
                raise RuntimeError(f"partitions {sorted(pending)} wait on each other")
            finished, running = wait(running, return_when=FIRST_COMPLETED)
            for f in finished:
                store(f.result())


__all__ = [
    "TRAINERS",
    "TrainSpec",
    "TransferSpec",
    "default_ppo_config",
    "default_reach_config",
    "next_candidate",
    "prior_bounds",
    "run_search",
    "train_partition",
    "train_pool",
    "transfer_partition",
]
