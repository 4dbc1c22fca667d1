"""The training plan of a pool: which actors to make, how, and after which others.

A pure function of the run's inputs (no training, no files): `plan_jobs` turns the
partitions asked for, the seeds, the arm-family sectors and the inner actors into one
Job per actor (star.learning.jobs), each naming the actors it waits for (`Job.after`).

Without transfer every actor trains from scratch. With transfer (star.learning.transfer):
- the seeds train in full (by TransferSpec.seed_trainer where given);
- every other sector waits for the sectors one step nearer a seed (its wave parents) and
  starts from the best of them and of every seed, turned into it;
- a sector joint 1 cannot point at (star.learning.arm_family.wrap_sectors) trains from
  scratch in its family's window (FK, then a short PPO), waiting for nothing;
- a sector straight behind the base gets an inner actor for its near targets
  (arm_family.split_sectors), trained like a family sector after the sector's own; the
  sector's own actor trains and is measured on the rest (TrainSpec.r_xy_min), the
  targets the selector sends it, which one arm family reaches (the back family).
"""

from __future__ import annotations

from collections.abc import Collection, Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from star.kinematics.robots import Robot
from star.learning.arm_family import SPLIT_R_XY_M, split_sectors, wrap_sectors
from star.learning.jobs import Job
from star.learning.keys import ActorKey
from star.learning.spec import TrainSpec, TransferSpec
from star.learning.transfer import ring_distance, wave_parents


@dataclass(frozen=True)
class Sectors:
    """The sectors of P that train their own way (star.learning.arm_family)."""

    family: frozenset[int] = frozenset()  # from scratch, in their arm family's window
    split: frozenset[int] = frozenset()  # with an inner actor for their near targets


def sectors(spec: TrainSpec, robot: Robot, P: int, transfer: TransferSpec | None) -> Sectors:
    """Which sectors train in a family window and which get an inner actor: only in a
    transfer run that trains families (TransferSpec.family_fk_steps > 0) with the arm
    families on; turned actors and their fine-tunes stay near 0.85 there
    (docs/training.md, the joint-1 wrap)."""
    if transfer is None or not spec.arm_families or transfer.family_fk_steps <= 0 or P == 1:
        return Sectors()  # (at P = 1 every partition trains from scratch)
    return Sectors(frozenset(wrap_sectors(robot, P)), frozenset(split_sectors(robot, P)))


def wanted_keys(P: int, only: Sequence[int] | None, split: Collection[int]) -> list[ActorKey]:
    """The actors a run makes (or keeps): the partitions asked for (all without `only`)
    and the inner actors of those among them that are split."""
    wanted = range(P) if only is None else sorted(set(only))
    if any(not 0 <= i < P for i in wanted):
        raise ValueError(f"--only partitions must be in [0, {P}), got {list(only or [])}")
    keys = [ActorKey(i) for i in wanted]
    return keys + [ActorKey(i, inner=True) for i in wanted if i in split]


def retrain_keys(
    retrain: Sequence[int] | str | None, spec: TrainSpec, robot: Robot, P: int
) -> set[ActorKey]:
    """The actors `--retrain` names: partitions i in [0, P), P + i for partition i's inner
    actor (the pool's numbering), or "families": every sector joint 1 cannot point at and
    every inner actor (star.learning.arm_family)."""
    if retrain is None:
        return set()
    if retrain == "families":
        if not spec.arm_families:
            raise ValueError("--retrain families needs the arm families (drop --no-arm-families)")
        family = {ActorKey(i) for i in wrap_sectors(robot, P)}
        return family | {ActorKey(i, inner=True) for i in split_sectors(robot, P)}
    split = sorted(split_sectors(robot, P)) if spec.arm_families else []
    keys: set[ActorKey] | None = None
    if not isinstance(retrain, str) and all(0 <= int(i) < 2 * P for i in retrain):
        keys = {ActorKey.from_pool_key(int(i), P) for i in retrain}
    if keys is None or any(k.inner and k.partition not in split for k in keys):
        inner = [ActorKey(i, inner=True).pool_key(P) for i in split[:3]]
        raise ValueError(
            f"--retrain takes partitions in [0, {P}), P + i for partition i's inner actor "
            f"({inner or 'none at this P'}...) or 'families', got {retrain}"
        )
    return keys


def choose_seeds(scores: np.ndarray, family: Collection[int], rho: float) -> list[int]:
    """The automatic seeds: partition 0, and the sector where its turned actor scores
    worst (`scores`: kinematic success of partition 0 turned into each sector) when that
    is below rho: the arm needs another configuration there, which a fine-tune from a
    turned neighbour rarely finds. Family sectors train on their own, so are not seeds."""
    open_ = np.ones(len(scores), dtype=bool)
    open_[sorted(family)] = False
    worst = int(np.flatnonzero(open_)[np.argmin(scores[open_])])
    return [0] + ([worst] if scores[worst] < rho and worst != 0 else [])


def back_seed(split: Collection[int], P: int) -> int | None:
    """The seed of the sectors straight behind the base (`split`, arm_family.split_sectors)
    or None if there are none: the one farthest round the ring from every other sector.
    Their own actors reach with the back family (joint 1 pointing the other way), which no
    turn of partition 0's actor gives, so they need a seed of their own; it is known from
    the arm alone, so it trains beside partition 0 rather than after it."""
    if not split:
        return None
    others = [i for i in range(P) if i not in split]
    if not others:
        return 0
    return max(sorted(split), key=lambda i: ring_distance(i, others, P))


def run_dir(out: Path, key: ActorKey, retrain: Collection[ActorKey]) -> str:
    """Where key's training keeps its checkpoints under the pool folder `out`. A retrain
    starts afresh (the stored actor's folder holds its finished checkpoints) and resumes
    in its own folder if it is stopped."""
    where = out / "train" / f"partition_{key.partition:04d}" / ("inner" if key.inner else "")
    return str(where / ("retrain" if key in retrain else ""))


def train_job(
    spec: TrainSpec,
    P: int,
    key: ActorKey,
    out: Path,
    transfer: TransferSpec | None,
    retrain: Collection[ActorKey] = (),
) -> Job:
    """key's actor trained from scratch (a transfer run's seeds by its seed trainer);
    an inner actor after its sector's own, which is stored beside it."""
    if transfer is not None and transfer.seed_trainer:
        spec = replace(spec, trainer=transfer.seed_trainer)
    after = (ActorKey(key.partition),) if key.inner else ()
    return Job(key, P, spec, after=after, run_dir=run_dir(out, key, retrain))


def family_job(
    spec: TrainSpec,
    P: int,
    key: ActorKey,
    out: Path,
    transfer: TransferSpec,
    rho: float,
    retrain: Collection[ActorKey] = (),
) -> Job:
    """key's actor trained from scratch in its arm family's window: FK for
    family_fk_steps, then PPO for at most fine_tune_seconds (s) or until rho."""
    fam = replace(
        spec,
        trainer="fk+ppo",
        fk=replace(spec.fk, max_steps=transfer.family_fk_steps),
        ppo=replace(spec.ppo, max_seconds=transfer.fine_tune_seconds, stop_success=rho),
    )
    after = (ActorKey(key.partition),) if key.inner else ()
    return Job(key, P, fam, after=after, run_dir=run_dir(out, key, retrain))


def transfer_job(
    spec: TrainSpec,
    P: int,
    i: int,
    starts: Iterable[int],
    out: Path,
    transfer: TransferSpec,
    rho: float,
    retrain: Collection[ActorKey] = (),
) -> Job:
    """Partition i turned from the stored actors of `starts` (partitions), fine-tuned
    below rho for at most fine_tune_seconds (s)."""
    key = ActorKey(i)
    return Job(
        key,
        P,
        spec,
        kind="transfer",
        after=tuple(ActorKey(j) for j in starts),
        run_dir=run_dir(out, key, retrain),
        rho=rho,
        fine_tune_seconds=transfer.fine_tune_seconds,
    )


def plan_jobs(
    spec: TrainSpec,
    P: int,
    keys: Iterable[ActorKey],
    out: Path,
    transfer: TransferSpec | None = None,
    seeds: Sequence[int] = (),
    where: Sectors = Sectors(),
    rho: float = 0.98,
    retrain: Collection[ActorKey] = (),
) -> dict[ActorKey, Job]:
    """One Job per key: from scratch without transfer (or at P = 1), else by transfer
    from `seeds` (module docstring). `out`: the pool folder (checkpoints under it)."""
    if transfer is None or P == 1:
        return {k: train_job(spec, P, k, out, transfer, retrain) for k in keys}
    # A partition starts from the best of its wave neighbours and of every seed turned
    # into its sector: a seed trained elsewhere may carry over better than the
    # neighbours' (itself a seed turned, where they were not fine-tuned).
    starts = {i: sorted(set(ps) | set(seeds)) for i, ps in wave_parents(P, list(seeds)).items()}
    outer = replace(spec, r_xy_min=SPLIT_R_XY_M)  # a split sector's own actor
    jobs: dict[ActorKey, Job] = {}
    for k in keys:
        s = outer if not k.inner and k.partition in where.split else spec
        if k.inner or k.partition in where.family:
            jobs[k] = family_job(s, P, k, out, transfer, rho, retrain)
        elif k.partition in seeds:
            jobs[k] = train_job(s, P, k, out, transfer, retrain)
        else:
            jobs[k] = transfer_job(s, P, k.partition, starts[k.partition], out, transfer, rho,
                                   retrain)  # fmt: skip
    return jobs


__all__ = [
    "Sectors",
    "back_seed",
    "choose_seeds",
    "family_job",
    "plan_jobs",
    "retrain_keys",
    "run_dir",
    "sectors",
    "train_job",
    "transfer_job",
    "wanted_keys",
]
