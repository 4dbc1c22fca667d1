"""The `star` command line: one subcommand per job.

Each subcommand is registered by a small `_add_<name>` function below that
builds its parser and points `func` at the handler; heavy imports stay inside
handlers so `star --help` is instant.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable


def _add_info(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("info", help="robot DoF, joint limits and fitted task-space bounds")
    p.add_argument("--robot", required=True, help="robot name (panda, drv90l)")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.set_defaults(func=_cmd_info)


def _cmd_info(args: argparse.Namespace) -> int:
    import numpy as np

    from star.robots import load_robot
    from star.task_space import fit_task_space

    robot = load_robot(args.robot)
    bounds = fit_task_space(robot)
    lo, hi = robot.joint_limits
    info = {
        "robot": robot.name,
        "dof": robot.dof,
        "model_path": str(robot.model_path),
        "model_sha256": robot.model_sha256,
        "joints": [
            {"name": n, "lo_rad": float(a), "hi_rad": float(b)}
            for n, a, b in zip(robot.joint_names, lo, hi, strict=True)
        ],
        "task_space": bounds.to_dict(),
    }
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    print(f"robot        {robot.name}  ({robot.dof} DoF)  model {robot.model_path}")
    print("joint limits (rad / deg)")
    for j in info["joints"]:
        lo_d, hi_d = np.degrees(j["lo_rad"]), np.degrees(j["hi_rad"])
        print(
            f"  {j['name']:<10} [{j['lo_rad']:+.4f}, {j['hi_rad']:+.4f}]"
            f"  [{lo_d:+8.2f}, {hi_d:+8.2f}]"
        )
    b = bounds
    print(f"task space   (fitted from {b.n_samples} joint-space samples, seed {b.seed})")
    print(f"  r      [{b.r_min:.4f}, {b.r_max:.4f}] m")
    print(f"  theta  [{b.theta_min:.4f}, {b.theta_max:.4f}] rad")
    if b.phi_full:
        print("  phi    [0, 2pi) rad (full circle)")
    else:
        print(f"  phi    [{b.phi_min:.4f}, {b.phi_max:.4f}] rad")
    return 0


def _add_plot_task_space(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "plot-task-space", help="draw reachable samples coloured by partition (paper Fig. 5)"
    )
    p.add_argument("--robot", required=True)
    p.add_argument("--partitions", type=int, default=32, help="number of azimuth sectors P")
    p.add_argument("--samples", type=int, default=20_000, help="reachable points to draw")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("-o", "--output", required=True, help="PNG file to write")
    p.set_defaults(func=_cmd_plot_task_space)


def _cmd_plot_task_space(args: argparse.Namespace) -> int:
    from star.plots import plot_task_space
    from star.robots import load_robot

    path = plot_task_space(
        load_robot(args.robot), args.partitions, args.output, n=args.samples, seed=args.seed
    )
    print(f"wrote {path}")
    return 0


def _add_plot_pool(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "plot-pool",
        help="draw a pool's per-partition success, and where transfer started each one",
    )
    p.add_argument("--pool", required=True, help="weight pool folder")
    p.add_argument("-o", "--output", required=True, help="PNG file to write")
    p.set_defaults(func=_cmd_plot_pool)


def _cmd_plot_pool(args: argparse.Namespace) -> int:
    from star.plots import plot_pool_training
    from star.pool import WeightPool

    pool = WeightPool.load(args.pool)
    title = f"{pool.robot_name} pool {pool.path.name}: P={pool.P}, K={pool.K}, {pool.precision}"
    print(f"wrote {plot_pool_training(pool.meta, args.output, title)}")
    return 0


def _add_train(sub: argparse._SubParsersAction) -> None:
    from star.train_cli import add_train_parser

    add_train_parser(sub)


def _add_eval(sub: argparse._SubParsersAction) -> None:
    from star.train_cli import add_eval_parser

    add_eval_parser(sub)


def _add_export(sub: argparse._SubParsersAction) -> None:
    from star.export import add_export_parser

    add_export_parser(sub)


# Subcommand registrars, in the order `star --help` lists them.
REGISTRARS: list[Callable[[argparse._SubParsersAction], None]] = [
    _add_info,
    _add_plot_task_space,
    _add_plot_pool,
    _add_train,
    _add_eval,
    _add_export,
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="star", description="STAR: memory-aware neural joint controllers"
    )
    sub = parser.add_subparsers(dest="command", required=True)
    for register in REGISTRARS:
        register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `star` console script; returns the exit code."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError, KeyError) as exc:
        # User errors (bad robot name, bad file, bad numbers) get one clear line.
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"star: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("star: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
