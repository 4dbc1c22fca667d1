"""Weight pools by name: the shipped ones and a user's (issue 14).

A pool is named by its folder. The shipped pools live in star/models/pools; a
user's pools are the pool folders inside the folders that ``STAR_POOL_PATH``
names (separated by os.pathsep) or that a caller passes. ``resolve_pool`` turns
a name or a folder into a folder (``star eval --pool NAME`` and the rest);
``list_pools`` describes each pool found (``star pools``, star-bench), so there
is one notion of "the shipped pools".

A name is looked up in the shipped pools first, then in each folder in order: the
first match wins, so a shipped pool's name always means the shipped pool. A user's
pool of the same name is shadowed, not lost: resolve_pool says so on stderr, `star
pools` lists it by its folder (``shadowed``), and its folder reaches it. A folder of
the path whose pool.json cannot be read is skipped, and named (``skipped``).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from star.files import folder_lock, os_error_line, probe_writable
from star.hardware.network_file import TANH_ID
from star.paths import models_dir
from star.pool import PoolError, WeightPool, missing_meta

POOL_PATH_ENV = "STAR_POOL_PATH"
META_FILE = "pool.json"


def shipped_pools_dir() -> Path:
    return models_dir() / "pools"


def pool_roots(extra: Iterable[str | os.PathLike] = ()) -> list[Path]:
    """Folders searched for pools by name: the shipped ones first, then `extra`, then
    STAR_POOL_PATH's."""
    env = [p for p in os.environ.get(POOL_PATH_ENV, "").split(os.pathsep) if p]
    return [shipped_pools_dir(), *(Path(p) for p in extra), *(Path(p) for p in env)]


def resolve_pool(name_or_dir: str | os.PathLike, extra: Iterable[str | os.PathLike] = ()) -> Path:
    """The folder of a pool given by folder or by name; FileNotFoundError saying what
    was wrong (no pool.json there, or no pool of that name, with the known names)."""
    p = Path(name_or_dir)
    if _is_pool(p):
        return p
    if _exists(p):
        raise FileNotFoundError(missing_meta(p))
    name = str(name_or_dir)
    if "/" in name or os.sep in name or name in ("", ".", ".."):
        raise FileNotFoundError(f"no weight pool at {p}")
    roots = pool_roots(extra)
    found = [root / name for root in roots if _is_pool(root / name)]
    if found:
        if len(found) > 1:  # say which wins, and how to reach the others
            print(
                f"star: pool name {name!r}: using {found[0]} (the "
                f"{'shipped pool' if found[0].parent == roots[0] else 'first on the path'}); "
                f"give the folder to use {', '.join(map(str, found[1:]))}",
                file=sys.stderr,
            )
        return found[0]
    known = sorted({d.name for root in roots for d in _pool_folders(root)})
    shown = name if len(name) <= 80 else name[:77] + "..."
    raise FileNotFoundError(
        f"no weight pool named {shown!r} (and no folder of that name){_did_you_mean(name, known)}; "
        f"known pools: {', '.join(known) or 'none'} (`star pools` describes them)"
    )


def _did_you_mean(name: str, known: list[str]) -> str:
    """'; did you mean X?' for a name that differs from a known one in case or by a typo."""
    import difflib

    same_case = [k for k in known if k.lower() == name.lower()]
    close = same_case or difflib.get_close_matches(name, known, n=1, cutoff=0.8)
    return f"; did you mean {close[0]!r}?" if close else ""


def _exists(p: Path) -> bool:
    """p exists; False where the name cannot be a file's (too long, ...)."""
    try:
        return p.exists()
    except OSError:
        return False


def _is_pool(p: Path) -> bool:
    """p is a folder holding a pool.json (False for a name no file can have)."""
    try:
        return (p / META_FILE).is_file()
    except OSError:
        return False


@dataclass
class PoolEntry:
    """What `star pools` shows of one pool (success is as recorded in pool.json)."""

    name: str
    path: Path
    shipped: bool
    robot: str
    budget_bytes: int
    P: int
    K: int
    precision: str
    trainer: str
    trained: int
    partition_success: float | None  # mean of the partitions' recorded physics checks
    whole_space: dict[str, Any] | None  # the latest `star eval --record` of the whole space
    shadowed: bool = False  # an earlier pool on the path has its name: reach it by path

    @property
    def complete(self) -> bool:
        return self.P > 0 and self.trained == self.P

    def row(self) -> dict[str, Any]:
        ws = self.whole_space or {}
        name = self.name if self.shipped else f"{self.name} (user)"
        return {
            "name": str(self.path) if self.shadowed else name,  # the way to reach it
            "robot": self.robot,
            "budget": f"{self.budget_bytes // 1024} KiB",
            "P": self.P,
            "K": self.K,
            "prec.": self.precision,
            "trainer": self.trainer,
            "trained": f"{self.trained}/{self.P}",
            "success fp32 / int16": _whole_space_cell(ws),
            "part. mean": _fmt(self.partition_success),
        }


def _fmt(v: float | None) -> str:
    return "-" if v is None else f"{v:.4f}"


def _tasks(n: Any) -> str:
    n = int(n)
    return f"{n // 1000}k" if n >= 1000 and n % 1000 == 0 else f"{n:,}"


def _whole_space_cell(ws: dict[str, Any]) -> str:
    """'0.9929 / 0.9925 (10k)': fp32 and int16 success and the tasks they were measured on
    (each its own count where the two differ)."""
    if not ws:
        return "-"
    fp, q = ws.get("targets_fp32"), ws.get("targets_int16")
    if fp == q or fp is None or q is None:
        n = fp if fp is not None else q
        tail = f" ({_tasks(n)})" if n is not None else ""
        return f"{_fmt(ws.get('success'))} / {_fmt(ws.get('success_int16'))}{tail}"
    return (
        f"{_fmt(ws.get('success'))} ({_tasks(fp)}) / {_fmt(ws.get('success_int16'))} ({_tasks(q)})"
    )


def _pool_folders(root: Path) -> list[Path]:
    if not root.is_dir():
        return []
    return sorted(d for d in root.iterdir() if _is_pool(d))


def describe(path: Path, shipped: bool) -> PoolEntry:
    """A PoolEntry from a pool folder's pool.json (the robot model is not checked)."""
    pool = WeightPool.load(path, check_model=False)
    m = pool.record
    stored = [e.success_rate for _, e in sorted(m.partitions.items())]
    rates = [float(r) for r in stored if r is not None]
    trainer = str(m.trainer)
    if m.transfer:
        trainer += " + transfer"
    return PoolEntry(
        name=path.name,
        path=path,
        shipped=shipped,
        robot=m.robot,
        budget_bytes=int(m.budget_bytes or 0),
        P=m.P,
        K=m.K,
        precision=m.precision,
        trainer=trainer,
        trained=len(m.partitions),
        partition_success=sum(rates) / len(rates) if rates else None,
        whole_space=whole_space_record(pool.meta),
    )


def whole_space_record(meta: dict[str, Any]) -> dict[str, Any] | None:
    """The whole-space evaluations in pool.json that `star pools` shows, fp32 and int16
    side by side: per precision the one with the most tasks (the latest of those), so a
    quick 20-task check recorded after a 10,000-task one does not replace it.

    An int16 record counts only if it was measured with this version's tanh unit (its
    ``tanh`` field; records without one predate the field and used another unit)."""
    best: dict[str, dict[str, Any]] = {}
    for e in meta.get("evaluations", []):
        if e.get("partition") is not None:
            continue
        prec = str(e.get("precision"))
        if prec == "int16" and e.get("tanh") != TANH_ID:
            continue
        if prec not in best or int(e.get("targets") or 0) >= int(best[prec].get("targets") or 0):
            best[prec] = e
    out: dict[str, Any] = {}
    for prec, e in best.items():
        out["success" if prec == "fp32" else f"success_{prec}"] = e.get("success")
        out[f"targets_{prec}"] = e.get("targets")
    return out or None


def list_pools(
    extra: Iterable[str | os.PathLike] = (),
    robot: str | None = None,
    skipped: list[str] | None = None,
) -> list[PoolEntry]:
    """Every pool in pool_roots(extra), shipped first; a pool whose name an earlier one
    has is marked shadowed. A folder whose pool.json cannot be read is skipped (it is
    not a pool this version can use), with a line saying why added to `skipped`."""
    out, seen, names = [], set(), set()
    for k, root in enumerate(pool_roots(extra)):
        for d in _pool_folders(root):
            if d.resolve() in seen:
                continue
            seen.add(d.resolve())
            try:
                e = describe(d, shipped=k == 0)
            except (PoolError, ValueError, OSError) as exc:
                if skipped is not None:
                    skipped.append(f"skipped {d}: {exc}")
                continue
            e.shadowed = e.name in names
            names.add(e.name)
            # "ur5e" names the UR5e's pools whatever their floor, ee or locks
            if robot is None or robot in (e.robot, e.robot.partition("?")[0]):
                out.append(e)
    return out


def check_recordable(path: Path) -> None:
    """ValueError saying what to do unless an evaluation can be recorded in the pool at
    path (its folder writable: a read-only install's shipped pools are not), and
    FolderBusyError if another process holds the pool: checked before the evaluation
    runs, so no work is thrown away."""
    try:
        probe_writable(path)
        with folder_lock(path, "weight pool"):
            pass
    except OSError as exc:
        raise ValueError(
            f"--record cannot write {path / META_FILE} ({os_error_line(exc)}); copy the "
            f"pool to a folder of yours (cp -r {path} DIR) and evaluate DIR, or leave out "
            "--record"
        ) from None


def record_evaluation(path: Path, result: dict[str, Any], command: str) -> None:
    """Append an evaluation (star eval's result) and the command that made it
    (star.provenance.recorded_command) to pool.json, under the folder lock and atomically,
    so the pool carries the success it was measured at and how."""
    import time

    keep = (
        "partition",
        "precision",
        "targets",
        "seed",
        "tau_m",
        "max_inferences",
        "success_one_shot",
        "success",
        "median_distance_m",
        "p95_distance_m",
        "physics",
    )
    with folder_lock(path, "weight pool"):
        pool = WeightPool.load(path, check_model=False)
        entry = {k: result.get(k) for k in keep}
        if entry["precision"] == "int16":
            entry["tanh"] = TANH_ID  # the integer arithmetic it was measured with
        entry["command"] = command
        entry["created_unix"] = time.time()
        pool.meta.setdefault("evaluations", []).append(entry)
        pool.save_meta()


__all__ = [
    "POOL_PATH_ENV",
    "PoolEntry",
    "check_recordable",
    "describe",
    "list_pools",
    "pool_roots",
    "record_evaluation",
    "resolve_pool",
    "shipped_pools_dir",
]
