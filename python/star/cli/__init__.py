"""The `star` command line: one subcommand per job, one module per group of them.

- star.cli.common: what the commands share (HelpFormatter, the robot options,
  robot_from_args, check_ranges);
- star.cli.robot: `star info`, `star plot-task-space`;
- star.cli.pools: `star plot-pool`, `star pools`;
- star.cli.render: `star render`;
- star.cli.train: `star train`;
- star.cli.evaluate: `star eval`;
- star.cli.export: `star export`;
- star.cli.example: `star example` (the C example program, written out).

Each module's `register(sub)` builds its parsers and points `func` at the handlers;
heavy imports stay inside the handlers so `star --help` is quick. The command a result
records (`star train`'s pool.json, `star eval --record`) is computed once, here
(star.provenance.recorded_command), as `args.recorded_command`.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable

from star.cli import evaluate, example, export, pools, render, robot, train
from star.cli.common import HelpFormatter, add_pool_robot_arg, add_robot_args, robot_from_args

# Subcommand registrars, in the order `star --help` lists them.
REGISTRARS: list[Callable[[argparse._SubParsersAction], None]] = [
    robot.register,  # info, plot-task-space
    pools.register,  # plot-pool, pools
    render.register,
    train.register,
    evaluate.register,  # eval
    export.register,
    example.register,
]


def build_parser() -> argparse.ArgumentParser:
    from star import __version__

    parser = argparse.ArgumentParser(
        prog="star", description="STAR: memory-aware neural joint controllers"
    )
    parser.add_argument("--version", action="version", version=f"star {__version__}")
    sub = parser.add_subparsers(dest="command")
    for register in REGISTRARS:
        register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `star` console script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:  # bare `star`: what it can do
        parser.print_help()
        return 0
    from star.provenance import recorded_command

    # what a result records as the command that made it ("star train ..."), for `star ...`,
    # `python -m star ...` and main([...]) alike
    args.recorded_command = recorded_command("star", argv)
    from star.files import FolderBusyError, os_error_line

    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError, KeyError, FolderBusyError) as exc:
        # User errors (bad robot name, bad file, bad numbers) get one clear line.
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"star: error: {msg}", file=sys.stderr)
        return 2
    except OSError as exc:  # a full or read-only disk, no permission: the path, what to do
        print(f"star: error: {os_error_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("star: interrupted", file=sys.stderr)
        return 130


__all__ = [
    "HelpFormatter",
    "add_pool_robot_arg",
    "add_robot_args",
    "build_parser",
    "main",
    "robot_from_args",
]
