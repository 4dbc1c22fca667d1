"""`star eval`: the success rate of a weight pool in MuJoCo physics.

star eval --pool NAME|DIR [--partition I] [--targets 2000] [--precision int16] [--json]
          [--record]
"""

from __future__ import annotations

import argparse
import json
import sys

from star.cli.common import HelpFormatter, add_pool_robot_arg, check_ranges


def register(sub: argparse._SubParsersAction) -> None:
    _add_eval(sub)


def _add_eval(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "eval",
        help="success rate of a weight pool in MuJoCo physics",
        formatter_class=HelpFormatter,
    )
    p.add_argument("--pool", required=True, help="weight pool: a name (star pools) or a folder")
    add_pool_robot_arg(p)
    p.add_argument(
        "--partition",
        type=int,
        default=None,
        help="evaluate one partition's actor on its sector, or with P + I partition I's "
        "inner actor on its inner band (default: the whole task space)",
    )
    p.add_argument("--targets", type=int, default=2000, help="tasks, one target each")
    p.add_argument("--max-inferences", type=int, default=15, help="inferences per task, at most")
    p.add_argument("--tau", type=float, default=0.005, help="metres")
    p.add_argument("--seed", type=int, default=2024, help="seed of the targets and starts")
    p.add_argument(
        "--precision",
        choices=["fp32", "int16"],
        default="fp32",
        help="deploy the actors as float, or quantised to int16 and run by the fixed-point "
        "core (calibrated as the runtime calibrates them)",
    )
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.add_argument(
        "--record",
        action="store_true",
        help="append the result (and this command) to the pool's pool.json, where "
        "`star pools` shows it",
    )
    p.set_defaults(func=cmd_eval)


def cmd_eval(args: argparse.Namespace) -> int:
    from star.deploy.evaluate import evaluate_pool
    from star.pool import WeightPool

    check_ranges(
        args,
        {"targets": (1, None, True), "max_inferences": (1, 1000, True), "tau": (0, None, False)},
    )

    from star.catalog import check_recordable, record_evaluation, resolve_pool

    pool = WeightPool.load(resolve_pool(args.pool), check_model=False)
    robot = pool.robot(args.robot)
    if args.record:
        check_recordable(pool.path)  # before the work: a read-only or busy pool
    res = evaluate_pool(
        pool,
        robot,
        args.partition,
        args.targets,
        args.max_inferences,
        args.tau,
        args.seed,
        precision=args.precision,
    )
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        where = "whole task space" if args.partition is None else f"partition {args.partition}"
        if "inner_actor_of" in res:
            where = f"partition {res['inner_actor_of']}'s inner actor, on its inner band"
        print(
            f"{robot.name} pool {args.pool} (P={pool.P}, K={pool.K}), {where}, "
            f"{res['targets']} tasks in MuJoCo physics, tau = {1000 * args.tau:g} mm, "
            f"{args.precision}"
        )
        print(f"  success one-shot            {res['success_one_shot']:.4f}")
        print(f"  success within {args.max_inferences:>2} inferences {res['success']:.4f}")
        print(
            f"  final distance median / p95 {1000 * res['median_distance_m']:.2f} / "
            f"{1000 * res['p95_distance_m']:.2f} mm"
        )
    if args.record:  # after the result is printed: a failed write throws nothing away
        record_evaluation(pool.path, res, args.recorded_command)
        print(f"recorded in {pool.path / 'pool.json'}", file=sys.stderr)
    return 0
