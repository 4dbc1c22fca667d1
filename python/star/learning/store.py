"""The result store of a training run: the weight pool on disk, written by the driver alone.

`open_pool` opens the pool in the output folder (checked against the command) or makes
a new one; `ResultStore` writes each finished job's actor as it arrives (atomically, so a
killed run keeps every actor stored before it) and prints a progress line. A retrained
actor replaces the stored one only if it scores higher (`scores_higher`); pool.json keeps
both records either way. ActorKey meets the pool's integer keys here only.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

from star.kinematics.robots import Robot
from star.kinematics.task_space import fit_task_space
from star.layers import Layers
from star.learning.jobs import JobResult
from star.learning.keys import ActorKey
from star.learning.spec import TrainSpec, TransferSpec
from star.pool import PoolError, WeightPool, check_layers
from star.progress import clock


class ResultStore:
    """The pool's one writer during a run: stores each job's result as it lands, with a
    progress line. `redo` holds the stored actors being retrained; each leaves it when
    its new result arrives (kept only if it scores higher)."""

    def __init__(self, pool: WeightPool, t0: float, n_todo: int, redo: set[ActorKey]) -> None:
        self.pool, self.t0, self.n_todo = pool, t0, n_todo  # t0: time.monotonic() (s)
        self.redo = set(redo)
        self.stored: list[float] = []  # when each actor of this run was stored (monotonic s)

    def finished(self) -> set[ActorKey]:
        """Every actor stored in the pool (those being retrained included)."""
        return stored_keys(self.pool)

    def done(self) -> set[ActorKey]:
        """The stored actors a job may start from: all but those being retrained."""
        return self.finished() - self.redo

    def layers(self, key: ActorKey) -> Layers:
        return self.pool.actor(key.pool_key(self.pool.P))

    def info(self, key: ActorKey) -> dict[str, Any]:
        """key's record in pool.json (the stored dict itself)."""
        return self.pool.info(key.pool_key(self.pool.P))

    def put(self, res: JobResult) -> None:
        """Store a finished job's actor (a retrained one only if it scores higher)."""
        record = dict(res.record)
        if res.key in self.redo:
            self.redo.discard(res.key)
            old = summary(self.info(res.key))
            if not scores_higher(record, old):
                self._keep_stored(res.key, old, record)
                return
            record["replaced"] = old
        self.pool.write_partition(res.key.pool_key(self.pool.P), res.layers, **record)
        self.stored.append(time.monotonic())
        self._report(res.key, record)

    def _keep_stored(self, key: ActorKey, old: dict[str, Any], res: dict[str, Any]) -> None:
        stored = self.info(key)
        stored["retrained"] = [*stored.get("retrained", []), summary(res)]
        self.pool.save_meta()
        self.stored.append(time.monotonic())
        kin = ""
        if "kinematic_success_after" in res and "kinematic_success_after" in old:
            kin = (
                f" (kinematic {res['kinematic_success_after']:.4f} against "
                f"{old['kinematic_success_after']:.4f})"
            )
        print(
            f"star train: {key} retrained to {res['success_rate']:.3f}, "
            f"not above the stored {old['success_rate']:.3f}{kin}: kept the stored one",
            file=sys.stderr,
        )

    def _report(self, key: ActorKey, res: dict[str, Any]) -> None:
        stored = self.stored
        left = self.n_todo - len(stored)
        pace = f"; {clock(stored[-1] - self.t0)} so far"
        # the pace since the first one (seeds take far longer), once a tenth of the run
        # is in: the first few actors (seeds, family sectors) take a minute or ten each,
        # and a turned one seconds, so an early pace said "23:56:58 to go" for a run that
        # ended 24 minutes later (the one-command DRV90L pool, 2026-12-18)
        if len(stored) >= max(3, self.n_todo // 10):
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
            f"star train: {key} stored ({len(self.pool.finished())}/{self.pool.P}), "
            f"success {res['success_rate']:.3f}, {res['train_seconds']:.0f}s{how}"
            + (pace if left > 0 else ""),
            file=sys.stderr,
        )


def stored_keys(pool: WeightPool) -> set[ActorKey]:
    """Every actor stored in `pool`."""
    return {ActorKey.from_pool_key(k, pool.P) for k in pool.finished_keys()}


def summary(rec: dict[str, Any]) -> dict[str, Any]:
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


def scores_higher(new: dict[str, Any], old: dict[str, Any]) -> bool:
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


def open_pool(
    spec: TrainSpec,
    budget: int,
    precision: str,
    out: Path,
    P: int,
    rho: float,
    robot: Robot,
    command: str,
    transfer: TransferSpec | None,
    search_rec: dict[str, Any] | None,
) -> WeightPool:
    """The pool in `out`, checked against this command (or a new one); a command that
    continues it is recorded. budget in bytes."""
    if not (out / "pool.json").is_file():
        return WeightPool.create(
            out,
            robot=robot,
            P=P,
            K=spec.K,
            precision=precision,
            budget_bytes=budget,
            trainer=spec.trainer,
            train_config=spec.to_dict(),
            seed=spec.seed,
            command=command,
            task_space=fit_task_space(robot).to_dict(),
            extra={
                "rho": rho,
                "search": search_rec,
                "training_fidelity": "kinematic (servo reaches the command); "
                "success_rate measured in MuJoCo physics",
            },
        )
    pool = WeightPool.load(out, robot)
    if pool.meta["robot"] != robot.ref:
        raise PoolError(
            f"{out} holds a pool for robot {pool.meta['robot']!r}, this command asks "
            f"for {robot.ref!r} (another floor, end effector or lock); use another --out"
        )
    pool.remove_strays()
    _check_same(pool, spec, budget, precision, P)
    _check_transfer(pool, transfer)
    # A pool continued by another command (say, without --only) records it, so its
    # metadata says how every partition was made.
    if command != pool.meta.get("command") and command not in pool.meta.get("later_commands", []):
        pool.meta.setdefault("later_commands", []).append(command)
        pool.save_meta()
    return pool


def _check_same(pool: WeightPool, spec: TrainSpec, budget: int, precision: str, P: int) -> None:
    """A stored pool made with other options is refused, not mixed with this run's."""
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
            f"{pool.path} holds a pool made with {have}, this command asks for {want}; "
            "use another --out or the same options"
        )
    # the recipe (--preset, --set): the training length may change (a longer retrain)
    recorded, asked = pool.meta.get("train_config") or {}, spec.to_dict()
    differ = [
        f"{key} {recorded[key]!r} (this command: {asked[key]!r})"
        for key in ("arm_families",)
        if key in recorded and recorded[key] != asked[key]
    ]
    for section in ("reach", "ppo") if spec.trainer != "fk" else ():
        old, new = recorded.get(section) or {}, asked[section]
        differ += [
            f"{section}.{key} {old[key]!r} (this command: {new[key]!r})"
            for key in new
            if key in old and key not in _LENGTH_KEYS and old[key] != new[key]
        ]
    if differ:
        more = f", and {len(differ) - 4} more" if len(differ) > 4 else ""
        raise PoolError(
            f"{pool.path} was trained with other settings: {'; '.join(differ[:4])}{more}. "
            "A pool is not mixed: give its own --preset and --set (pool.json's train_config "
            "records them) or another --out"
        )


#: PPO settings a continued run may change: how long it trains, not how
_LENGTH_KEYS = frozenset({"max_seconds", "max_iterations", "stop_success"})


def _check_transfer(pool: WeightPool, transfer: TransferSpec | None) -> None:
    """A pool trained by transfer continues with the same transfer settings only."""
    rec = pool.meta.get("transfer")
    if transfer is None or rec is None:
        return
    # a pool from before a setting existed records it when it is continued
    req, mine = rec.get("requested", {}), transfer.to_dict()
    if {k: mine.get(k) for k in req} != req:
        raise PoolError(
            f"{pool.path} was trained by transfer with {req}, this command asks for "
            f"{mine}; use the same --seeds, --fine-tune-seconds and --family-fk-steps"
        )
    if req != mine:
        rec["requested"] = mine
        pool.save_meta()


def store_search_actor(pool: WeightPool, layers: Layers, rec: dict[str, Any]) -> None:
    """Partition 0 as the search trained and measured it (`rec`: its search record)."""
    pool.write_partition(
        ActorKey(0).pool_key(pool.P),
        check_layers(layers, pool.dof, pool.K),
        success_rate=rec["success"],
        success_one_shot=rec["success_one_shot"],
        median_distance_m=rec["median_distance_m"],
        train_seconds=rec["train_seconds"],
        from_search=True,
    )


def transfer_record(pool: WeightPool, transfer: TransferSpec, rho: float) -> dict[str, Any]:
    """pool.json's record of a transfer run (the settings asked for, the seeds once
    chosen), made on the first run; `rho` is the bar this run fine-tunes to."""
    if "transfer" not in pool.meta:
        pool.meta["transfer"] = {"requested": transfer.to_dict(), "seeds": None}
        pool.save_meta()
    rec: dict[str, Any] = pool.meta["transfer"]
    rec["rho"] = rho
    return rec


def record_wall_time(pool: WeightPool, seconds: float) -> None:
    """This run's wall time (s) into pool.json, with the total over every run and the
    training time summed over the stored partitions."""
    runs = pool.meta.setdefault("train_wall_seconds_runs", [])
    runs.append(seconds)
    pool.meta["train_wall_seconds_this_run"] = runs[-1]
    pool.meta["train_wall_seconds_total"] = sum(runs)
    pool.meta["training_seconds_total"] = sum(
        float(e.get("train_seconds", 0.0)) for e in pool.meta["partitions"].values()
    )
    pool.save_meta()


__all__ = [
    "ResultStore",
    "open_pool",
    "record_wall_time",
    "scores_higher",
    "store_search_actor",
    "stored_keys",
    "summary",
    "transfer_record",
]
