"""`star plot-pool` and `star pools`: the weight pools by name, and a pool's training."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from star.cli.common import HelpFormatter


def register(sub: argparse._SubParsersAction) -> None:
    _add_plot_pool(sub)
    _add_pools(sub)


def _add_plot_pool(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "plot-pool",
        help="draw a pool's per-partition success, and where transfer started each one",
        formatter_class=HelpFormatter,
    )
    p.add_argument("--pool", required=True, help="weight pool: a name (star pools) or a folder")
    p.add_argument("-o", "--output", required=True, help="PNG file to write")
    p.add_argument(
        "--sectors",
        nargs=2,
        type=int,
        metavar=("LO", "HI"),
        default=None,
        help="draw only partitions LO..HI (both included), a zoom; default: all",
    )
    p.set_defaults(func=_cmd_plot_pool)


def _cmd_plot_pool(args: argparse.Namespace) -> int:
    from star.catalog import resolve_pool, whole_space_record
    from star.plots import plot_pool_training
    from star.pool import WeightPool

    pool = WeightPool.load(resolve_pool(args.pool))
    title = f"{pool.robot_name} pool {pool.path.name}: P={pool.P}, K={pool.K}, {pool.precision}"
    ws = whole_space_record(pool.meta) or {}
    shown = [
        f"{prec} {ws[key]:.4f} ({ws[f'targets_{prec}']:,} tasks)"
        for prec, key in (("fp32", "success"), ("int16", "success_int16"))
        if ws.get(key) is not None and ws.get(f"targets_{prec}")
    ]
    if shown:  # the pool as a whole, as `star pools` shows it
        title += "; whole task space, as star pools shows it: " + ", ".join(shown)
    sectors = getattr(args, "sectors", None)
    print(f"wrote {plot_pool_training(pool.meta, args.output, title, sectors)}")
    return 0


def _add_pools(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "pools",
        help="list the shipped weight pools (and a user's) by name",
        description="Weight pools by name. Any --pool option takes a name from this list "
        "or a folder. A user's pools: the pool folders inside each --dir and inside the "
        "folders STAR_POOL_PATH names (separated by ':').",
        formatter_class=HelpFormatter,
    )
    p.add_argument(
        "--dir", action="append", default=[], help="a folder holding pool folders (repeatable)"
    )
    p.add_argument("--robot", default=None, help="only this robot's pools")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=_cmd_pools)


def _cmd_pools(args: argparse.Namespace) -> int:
    from star.catalog import list_pools

    for d in args.dir or []:  # a folder the user named that holds nothing is a mistake
        if not str(d) or not Path(d).is_dir():
            raise ValueError(f"--dir {d!r} is not a folder; give a folder of pool folders")
    skipped: list[str] = []
    entries = list_pools(args.dir, args.robot, skipped)
    for line in skipped:  # a pool this version cannot read: named, not silently gone
        print(f"star: {line}", file=sys.stderr)
    extra = [
        {
            "path": str(e.path),
            "shipped": e.shipped,
            "shadowed": e.shadowed,
            "whole_space": e.whole_space,
        }
        for e in entries
    ]  # whole_space: the shown evaluations as numbers (success, targets_fp32, ...)
    rows = [e.row() | x for e, x in zip(entries, extra, strict=True)]
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    if not rows:
        print("no weight pools found")
        return 0
    cols = [c for c in rows[0] if c not in extra[0]]
    width = {c: max(len(c), *(len(str(r[c])) for r in rows)) for c in cols}
    print("  ".join(c.ljust(width[c]) for c in cols).rstrip())
    for r in rows:
        print("  ".join(str(r[c]).ljust(width[c]) for c in cols).rstrip())
    print(
        "\nsuccess fp32 / int16: whole task space, MuJoCo physics (in brackets: on how many\n"
        "  tasks); of the evaluations `star eval --pool NAME --targets N [--precision int16]\n"
        "  --record` recorded, the one with the most tasks.\n"
        "part. mean: the mean of the partitions' own checks at training.\n"
        "Any --pool option takes a name from this list."
    )
    return 0
