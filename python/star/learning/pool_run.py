"""One `star train` run end to end (paper Algorithm 1): search P where it is not given
(star.learning.search), plan the pool's jobs (star.learning.plan), run them
(star.learning.runner) and store every finished actor (star.learning.store).

A killed run restarted with the same command reuses the search records, the candidate
partition-0 actors and every stored partition; a PPO partition that was cut off mid-way
continues from its checkpoint.
"""

from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from star.files import FolderBusyError, folder_lock
from star.kinematics.robots import Robot, load_robot
from star.learning.arm_family import front_sector
from star.learning.keys import ActorKey
from star.learning.plan import (
    Sectors,
    back_seed,
    choose_seeds,
    plan_jobs,
    retrain_keys,
    sectors,
    train_job,
    wanted_keys,
)
from star.learning.runner import Backend, backend_for, run_jobs
from star.learning.search import SearchSpec, candidate_layers, run_search
from star.learning.spec import TrainSpec, TransferSpec
from star.learning.store import (
    ResultStore,
    open_pool,
    record_wall_time,
    store_search_actor,
    stored_keys,
    transfer_record,
)
from star.learning.transfer import turned_scores
from star.pool import PoolError, WeightPool
from star.provenance import recorded_command


@dataclass(frozen=True)
class PoolRun:
    """What one run is asked for: everything between the command line and the pool."""

    spec: TrainSpec
    budget: int  # bytes the deployed actor may take
    precision: str
    out: Path  # the pool folder
    command: str  # recorded in pool.json
    P: int | None = None  # None: found by the search
    rho: float = 0.98  # success (share of physics tasks) a partition is accepted at
    workers: int = 1  # processes training at once (star.learning.runner)
    batch: int = 1  # actors per job at most, their PPO runs batched (runner.run_jobs)
    backend: str = "process"  # or "ray" (star.learning.ray_backend)
    address: str | None = None  # the Ray cluster's (None: a local instance)
    search: SearchSpec = field(default_factory=SearchSpec)
    only: tuple[int, ...] | None = None  # partitions to train (None: all)
    transfer: TransferSpec | None = None  # None: every partition from scratch
    retrain: tuple[int, ...] | str | None = None  # pool keys (i, P + i) or "families"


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
    bounds_files: Sequence[str] | None = None,
    command: str | None = None,
    only: Sequence[int] | None = None,
    transfer: TransferSpec | None = None,
    retrain: Sequence[int] | str | None = None,
    backend: str = "process",
    address: str | None = None,
    batch: int = 1,
) -> WeightPool:
    """Algorithm 1 end to end; P given skips the search. Resumes whatever `out` holds.

    transfer: train the partitions by transfer between sectors (TransferSpec); None
    trains every partition from scratch.
    retrain: stored partitions to train again, or "families" (every sector joint 1
    cannot point at, star.learning.arm_family). The new actor replaces the stored one only if
    its physics success is higher; either way pool.json keeps both records.
    command: recorded in pool.json (None: this process's command line).
    backend, address: where the jobs run (star.learning.runner.backend_for): "process"
    (this process, or `workers` processes) or "ray" (the cluster at address, or a local
    instance); the same command stores the same actors on either.
    batch: up to this many ready actors per job, their PPO runs trained as one batched
    program (star.learning.ppo.batched; the "star" preset's configuration only).
    """
    return run_pool(
        PoolRun(
            spec,
            budget,
            precision,
            Path(out),
            command or recorded_command(None),
            P=P,
            rho=rho,
            workers=workers,
            batch=batch,
            backend=backend,
            address=address,
            search=SearchSpec(start_P, max_P, tuple(bounds_files or ())),
            only=None if only is None else tuple(only),
            transfer=transfer,
            retrain=retrain if retrain is None or isinstance(retrain, str) else tuple(retrain),
        )
    )


def run_pool(run: PoolRun) -> WeightPool:
    """The run under the pool folder's lock: a second writer is refused (PoolError)."""
    run.out.mkdir(parents=True, exist_ok=True)
    try:
        with folder_lock(run.out, "weight pool"):
            return _run_locked(run)
    except FolderBusyError as exc:
        raise PoolError(str(exc)) from None


def _run_locked(run: PoolRun) -> WeightPool:
    spec = run.spec
    robot = load_robot(spec.robot)
    P, search_rec = run.P, None
    if P is None:
        P, search_rec = _search(run)
    pool = open_pool(
        spec,
        run.budget,
        run.precision,
        run.out,
        P,
        run.rho,
        robot,
        run.command,
        run.transfer,
        search_rec,
    )
    if search_rec is not None and 0 not in pool.finished():
        store_search_actor(pool, candidate_layers(run.out, P), search_rec)
    where = sectors(spec, robot, P, run.transfer)
    keys = wanted_keys(P, run.only, where.split)
    have = stored_keys(pool)
    redo = retrain_keys(run.retrain, spec, robot, P) & have
    keys = sorted(set(keys) | redo)
    t0 = time.monotonic()
    todo = [k for k in keys if k not in have or k in redo]
    family = sum(1 for k in todo if k.inner or k.partition in where.family)
    announce(spec, len(todo), run.workers, run.transfer, family)
    store = ResultStore(pool, t0, len(todo), redo)
    backend = backend_for(run.workers, run.backend, run.address)
    try:
        seeds: list[int] = []
        if run.transfer is not None and P > 1:
            seeds = _seeds(run, P, robot, keys, where, store, backend, redo)
        jobs = plan_jobs(spec, P, keys, run.out, run.transfer, seeds, where, run.rho, redo)
        run_jobs(jobs, backend, store, run.batch)
    finally:
        backend.close()
    record_wall_time(pool, time.monotonic() - t0)
    return pool


def _search(run: PoolRun) -> tuple[int, dict[str, Any]]:
    """Algorithm 1's search for P; on Ray its candidates run as the run's other jobs do
    (one at a time: each decides the next), else in this process as before."""
    args = (run.spec, run.budget, run.precision, run.rho, run.out, run.search)
    if run.backend != "ray":
        return run_search(*args)
    backend = backend_for(run.workers, run.backend, run.address)
    try:
        return run_search(*args, backend=backend)
    finally:
        backend.close()


def _seeds(
    run: PoolRun,
    P: int,
    robot: Robot,
    keys: list[ActorKey],
    where: Sectors,
    store: ResultStore,
    backend: Backend,
    redo: set[ActorKey],
) -> list[int]:
    """The seed partitions of a transfer run, recorded in pool.json (a resumed run keeps
    them). "auto": where some sectors lie straight behind the base, the sector joint 1
    points at from the middle of its range (arm_family.front_sector) and the middle of
    those behind (plan.back_seed), both trained with the rest; else partition 0 is
    trained first and the second seed is the sector where its turned actor scores worst,
    when that is below rho (plan.choose_seeds)."""
    assert run.transfer is not None
    pool = store.pool
    rec = transfer_record(pool, run.transfer, run.rho)
    if rec.get("seeds") is not None:
        return list(rec["seeds"])
    if run.transfer.seeds is not None:
        seeds = sorted(set(run.transfer.seeds))
        if any(not 0 <= s < P for s in seeds):
            raise ValueError(f"--seeds must be in [0, {P}), got {run.transfer.seeds}")
    elif (back := back_seed(where.split, P)) is not None:
        front = front_sector(robot, P)
        front = 0 if front is None else front
        seeds = sorted({front, back})
        _check_seeds_wanted(seeds, keys, store)
        print(
            f"star train: seeds {seeds}: {front}, the sector joint 1 points at from the "
            f"middle of its range, and {back}, in the middle of the sectors straight behind "
            "the base (their own actors reach with the arm leaning back, which no turn of "
            "the front one gives)",
            file=sys.stderr,
        )
    else:
        first = ActorKey(0)
        if first not in store.finished():
            _check_seeds_wanted([0], keys, store)
            job = train_job(run.spec, P, first, run.out, run.transfer, redo)
            run_jobs({first: job}, backend, store)
        scores = turned_scores(robot, store.layers(first), 0, P, tau=run.spec.reach.tau)
        seeds = choose_seeds(scores, where.family, run.rho)
        rec["turned_seed0_kinematic_success"] = [round(float(x), 4) for x in scores]
        print(
            f"star train: partition 0 turned into every sector scores {scores.min():.3f}-"
            f"{scores.max():.3f} (kinematic); seeds {seeds}",
            file=sys.stderr,
        )
    rec["seeds"] = seeds
    pool.save_meta()
    return seeds


def _check_seeds_wanted(seeds: list[int], keys: list[ActorKey], store: ResultStore) -> None:
    """A transfer run starts from its seeds: each stored or trained by this run."""
    missing = [s for s in seeds if ActorKey(s) not in store.finished() and ActorKey(s) not in keys]
    if missing:
        only = " ".join(str(s) for s in seeds)
        raise ValueError(
            f"transfer starts from partitions {seeds}, and {missing} are neither stored nor "
            f"asked for: train them first (--only {only}) or train without transfer "
            "(--no-transfer)"
        )


#: Seconds a turned partition takes on one core (turn, kinematic check, physics check on
#: eval_targets tasks): 3-4 s at 1,000 physics tasks for the DRV90L P = 512 one-command
#: run of 2026-12-18 on a 2-core Intel Xeon (5-9 s at 250-500 tasks on the older machine
#: of the shipped Panda P = 128 and DRV90L P = 512 pools, README "Typical times").
TURN_SECONDS = (3.0, 5.0)


def fk_step_seconds(batch: int) -> float:
    """Seconds an FK step of `batch` tasks takes on one core for a DRV90L K = 22 actor:
    12,000 steps of 4,096 took 66 s in the one-command run of issue 33 (2026-12-18), and a
    step of 1,024 about 0.53 of one of 4,096 (1,500 steps each, same machine, same day)."""
    return 0.00203 + 0.00347 * batch / 4096


def announce(
    spec: TrainSpec, n: int, workers: int, transfer: TransferSpec | None, family: int = 0
) -> None:
    """Before a run of more than one partition: an estimate of its wall time from the
    settings (the seeds' limits, the turns' measured cost, the fine-tune cap, workers).
    family: how many of the n are trained in their arm family's window (sectors behind
    the base and inner actors: FK, then PPO for up to the fine-tune cap)."""
    if n <= 1:
        return
    each = spec.ppo.max_seconds if spec.trainer == "ppo" else spec.fk.max_seconds
    if spec.trainer == "fk+ppo":
        each = spec.fk.max_seconds + spec.ppo.max_seconds
    if not math.isfinite(each):
        return
    w = max(1, min(workers, n))
    if transfer is None:
        print(
            f"star train: {n} partitions, each trained in full for up to {each:.0f} s: at most "
            f"about {_hours(n * each / w)} with {w} worker(s). Stop any time: the same command "
            "continues.",
            file=sys.stderr,
        )
        return
    seeds = min(n, len(transfer.seeds) if transfer.seeds else 2)
    if transfer.seed_trainer == "fk+ppo" and spec.trainer == "ppo":
        each += min(spec.fk.max_seconds, spec.fk.max_steps * fk_step_seconds(spec.fk.batch_size))
    family = min(family, n - seeds)
    turned = n - seeds - family
    fam_fk = transfer.family_fk_steps * fk_step_seconds(spec.fk.batch_size)
    fam = family * (fam_fk + transfer.fine_tune_seconds)  # their PPO rarely stops early
    lo = (seeds * each + fam + turned * TURN_SECONDS[0]) / w
    hi = (seeds * each + fam + turned * (TURN_SECONDS[1] + transfer.fine_tune_seconds)) / w
    typical = (seeds * each + fam + turned * TURN_SECONDS[1]) / w
    in_window = (
        f"{family} trained in their arm family's joint-1 window (FK, about {fam_fk:.0f} s "
        f"here, then PPO for up to {transfer.fine_tune_seconds:.0f} s), "
        if family
        else ""
    )
    print(
        f"star train: {n} partitions with {w} worker(s): {seeds} seed(s) in full (up to "
        f"{each:.0f} s each), {in_window}{turned} turned from their neighbours "
        f"({TURN_SECONDS[0]:.0f}-{TURN_SECONDS[1]:.0f} s each here) and fine-tuned for up to "
        f"{transfer.fine_tune_seconds:.0f} s only where one falls below rho. Estimate: about "
        f"{_hours(lo)}-{_hours(typical)} if few need a fine-tune, at most {_hours(hi)} if all "
        "do. Stop any time: the same command continues.",
        file=sys.stderr,
    )


def _hours(seconds: float) -> str:
    """'1 h 05 min' or '12 min'."""
    m = max(1, round(seconds / 60))
    return f"{m // 60} h {m % 60:02d} min" if m >= 60 else f"{m} min"


__all__ = ["PoolRun", "announce", "run_pool", "train_pool"]
