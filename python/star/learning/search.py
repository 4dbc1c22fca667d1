"""Algorithm 1's partition search: the smallest number of azimuth partitions P whose
actor reaches rho at the budget.

1. K = the largest hidden width whose actor fits the budget (star.hardware.sizing).
2. Search P (powers of two): train the actor of partition 0, measure its success rate
   at tau on held-out targets in MuJoCo physics (star.learning.physics, within
   `max_inferences`), accept at >= rho. A failure doubles P (halves the partition); a
   success tries fewer partitions (the network is then more capable than the budget
   needs, so a coarser split may do). The result is the smallest P that succeeds, found
   by exponential then binary search over log2 P. Every evaluated
   (robot, budget, precision, K, trainer, P, success) is appended to search.json in the
   output folder; records from other budgets (--bounds FILE) narrow the interval,
   assuming success grows with P and with the budget: a success at P with a budget
   <= M means P suffices at M (an upper bound), a failure at P with a budget >= M means
   P does not (a lower bound).
3. Train partitions 1..P-1: star.learning.pool_run (the plan, the runner, the store).

A killed search restarted with the same command reuses its records and the candidate
partition-0 actors (under search/P<P>/ in the output folder).
"""

from __future__ import annotations

import json
import math
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from star.files import atomic_write_bytes, atomic_write_json, read_input
from star.layers import Layers, layers_npz, npz_layers
from star.learning.jobs import Job, run_job
from star.learning.keys import ActorKey
from star.learning.runner import Backend, JobFailed
from star.learning.spec import TrainSpec
from star.pool import N_LAYERS


@dataclass(frozen=True)
class SearchSpec:
    """Where the search over P starts and stops, and the records that bound it."""

    start_P: int = 1  # the first P tried without records
    max_P: int = 4096  # the largest P tried
    bounds_files: tuple[str, ...] = ()  # search.json files (or folders) of other budgets


def load_records(paths: Sequence[str | os.PathLike]) -> list[dict[str, Any]]:
    """The search records of search.json files (a folder: its search.json)."""
    recs: list[dict[str, Any]] = []
    for p in paths:
        p = Path(p)
        if p.is_dir():
            p = p / "search.json"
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
    """(largest P known to fail, smallest P known to succeed) implied at this budget
    (bytes)."""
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
    search: SearchSpec = SearchSpec(),
    backend: Backend | None = None,
) -> tuple[int, dict[str, Any]]:
    """Algorithm 1, lines 2-11: the smallest power-of-two P whose partition 0 reaches rho
    at `budget` (bytes), and its record. Records go to out/search.json as they come.
    backend: where each candidate trains (star.learning.runner; None: this process)."""
    rec_path = out / "search.json"
    own = json.loads(rec_path.read_text())["records"] if rec_path.is_file() else []
    # Acceptance is re-judged against this run's rho (records keep the measured success).
    prior = [{**r, "accepted": r["success"] >= rho} for r in load_records(search.bounds_files)]
    results: dict[int, dict[str, Any]] = {}
    key = (spec.robot, budget, precision, spec.trainer, spec.seed)
    for r in own:
        if (r["robot"], r["budget_bytes"], r["precision"], r["trainer"], r["seed"]) == key:
            results[r["P"]] = {**r, "accepted": r["success"] >= rho}
    while True:
        fail, ok = prior_bounds(
            prior + list(results.values()), spec.robot, budget, precision, spec.trainer
        )
        P = next_candidate(fail, ok, search.start_P, search.max_P)
        if P is None and ok is not None and ok not in results:
            P = ok  # decided by prior records alone: its partition 0 is still needed
        if P is None or P in results:
            break
        print(f"star train: search: trying P = {P} (known fail {fail}, ok {ok})", file=sys.stderr)
        results[P] = _try(spec, budget, precision, rho, out, P, backend)
        own.append(results[P])
        atomic_write_json(rec_path, {"records": own})
    return _decided(results, prior, spec, budget, precision, rho, search.max_P)


def _try(
    spec: TrainSpec,
    budget: int,
    precision: str,
    rho: float,
    out: Path,
    P: int,
    backend: Backend | None = None,
) -> dict[str, Any]:
    """Train and measure partition 0 at P (kept as a candidate); its search record."""
    cand = candidate_dir(out, P)
    job = Job(ActorKey(0), P, spec, run_dir=str(cand / "train"))
    if backend is None:
        (res,) = run_job(job)
    else:
        backend.submit(job)
        try:
            (res,) = backend.wait()
        except JobFailed as exc:
            raise RuntimeError(f"search candidate P = {P}, {exc}") from None
    _save_layers(cand / "partition_0000.npz", res.layers)
    m = res.record
    return {
        "robot": spec.robot,
        "budget_bytes": budget,
        "precision": precision,
        "K": spec.K,
        "trainer": spec.trainer,
        "seed": spec.seed,
        "P": P,
        "success": m["success_rate"],
        "success_one_shot": m["success_one_shot"],
        "accepted": m["success_rate"] >= rho,
        "rho": rho,
        "train_seconds": m["train_seconds"],
        "median_distance_m": m["median_distance_m"],
    }


def _decided(
    results: dict[int, dict[str, Any]],
    prior: list[dict[str, Any]],
    spec: TrainSpec,
    budget: int,
    precision: str,
    rho: float,
    max_P: int,
) -> tuple[int, dict[str, Any]]:
    """The search's answer from its own results: the smallest P that succeeded."""
    _, ok = prior_bounds(list(results.values()), spec.robot, budget, precision, spec.trainer)
    if ok is None:
        _, ok_prior = prior_bounds(prior, spec.robot, budget, precision, spec.trainer)
        raise ValueError(
            f"no P up to {max_P} reached success {rho} at this budget "
            f"(tried {sorted(results)}; prior bound {ok_prior}); raise --max-partitions, "
            "the training time, or the budget"
        )
    return ok, results[ok]


def candidate_dir(out: Path, P: int) -> Path:
    """Where the search keeps the candidate partition 0 tried at P."""
    return out / "search" / f"P{P:05d}"


def candidate_layers(out: Path, P: int) -> Layers:
    """The candidate partition-0 actor the search trained at P."""
    return npz_layers((candidate_dir(out, P) / "partition_0000.npz").read_bytes(), N_LAYERS)


def _save_layers(path: Path, layers: Layers) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, layers_npz(layers))


__all__ = [
    "SearchSpec",
    "candidate_layers",
    "load_records",
    "next_candidate",
    "prior_bounds",
    "run_search",
]
