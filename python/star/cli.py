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
from typing import Any


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """--help shows each option's default, except where there is none to show."""

    def _get_help_string(self, action: argparse.Action) -> str:
        if action.default in (None, False, argparse.SUPPRESS) or action.required:
            return action.help or ""
        return super()._get_help_string(action) or ""


def add_robot_args(p: argparse.ArgumentParser, *, required: bool = True) -> None:
    """--robot NAME|PATH, --ee, --lock, --floor / --no-floor (robot_from_args reads them)."""
    p.add_argument(
        "--robot",
        required=required,
        default=None,
        help="a shipped arm (panda, drv90l, ur5e, drv90l-5dof, drv90l-4dof) or the path of "
        "an MJCF (.xml) or URDF (.urdf) file",
    )
    p.add_argument(
        "--ee", default=None, help="end-effector site, body or URDF link of a robot file"
    )
    p.add_argument(
        "--lock",
        action="append",
        default=None,
        metavar="JOINT=RAD",
        help="hold JOINT at RAD radians (removed from the arm); repeat for more joints",
    )
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--floor",
        type=float,
        default=None,
        metavar="Z",
        help="height (m) of the table the arm stands on: targets below it are outside the "
        "task space (default: 0, the base plane)",
    )
    g.add_argument("--no-floor", action="store_true", help="no floor: the whole sphere")


def add_pool_robot_arg(p: argparse.ArgumentParser) -> None:
    """--robot on a command that reads a pool: the pool says its arm (file, ee, locks,
    floor); this names the arm's file anew, say where it moved (its sha256 must match)."""
    p.add_argument(
        "--robot",
        default=None,
        help="the pool's arm: a shipped name or the file path (default: the one the pool "
        "recorded); a different arm or model file is refused",
    )


def robot_from_args(args: argparse.Namespace) -> Any:
    """The Robot named by add_robot_args' options; what loading assumed goes to stderr."""
    from star.kinematics.robots import load_robot, parse_ref, robot_ref

    lock: dict[str, float] = {}
    for item in args.lock or []:
        joint, sep, val = item.partition("=")
        try:
            angle = float(val)
        except ValueError:
            sep = ""
        if not (sep and joint):
            raise ValueError(f"--lock takes JOINT=RADIANS, got {item!r}")
        if joint in lock:
            raise ValueError(f"--lock {joint} is given twice")
        lock[joint] = angle
    if args.ee == "":
        raise ValueError("--ee is empty: give a site, body or link name")
    # the options win over a reference's own; a reference's floor over the default 0
    src, ee0, lock0, floor0 = parse_ref(args.robot)
    floor = args.floor if args.floor is not None else (0.0 if floor0 is None else floor0)
    ref = robot_ref(src, args.ee or ee0, {**lock0, **lock}, None if args.no_floor else floor)
    robot = load_robot(ref)
    for note in robot.notes:
        print(f"star: {robot.name}: {note}", file=sys.stderr)
    return robot


def _add_info(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "info",
        help="robot DoF, joint limits and fitted task-space bounds",
        formatter_class=HelpFormatter,
    )
    add_robot_args(p)
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.set_defaults(func=_cmd_info)


def _cmd_info(args: argparse.Namespace) -> int:
    import numpy as np

    from star.kinematics.task_space import fit_task_space

    robot = robot_from_args(args)
    bounds = fit_task_space(robot)
    lo, hi = robot.joint_limits
    info: dict[str, Any] = {
        "robot": robot.name,
        "ref": robot.ref,
        "dof": robot.dof,
        "ee": robot.ee_name,
        "floor_z_m": robot.floor_z,
        "notes": list(robot.notes),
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
    print(f"reference    {robot.ref}  (end effector: {robot.ee_name})")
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
    print("  floor  " + ("none" if b.z_min is None else f"z >= {b.z_min:.4f} m"))
    return 0


def _add_plot_task_space(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "plot-task-space",
        help="draw reachable samples coloured by partition (paper Fig. 5)",
        formatter_class=HelpFormatter,
    )
    add_robot_args(p)
    p.add_argument("--partitions", type=int, default=32, help="number of azimuth sectors P")
    p.add_argument("--samples", type=int, default=20_000, help="reachable points to draw")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("-o", "--output", required=True, help="PNG file to write")
    p.set_defaults(func=_cmd_plot_task_space)


def _cmd_plot_task_space(args: argparse.Namespace) -> int:
    from star.plots import plot_task_space

    path = plot_task_space(
        robot_from_args(args), args.partitions, args.output, n=args.samples, seed=args.seed
    )
    print(f"wrote {path}")
    return 0


def _add_plot_pool(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "plot-pool",
        help="draw a pool's per-partition success, and where transfer started each one",
        formatter_class=HelpFormatter,
    )
    p.add_argument("--pool", required=True, help="weight pool: a name (star pools) or a folder")
    p.add_argument("-o", "--output", required=True, help="PNG file to write")
    p.set_defaults(func=_cmd_plot_pool)


def _cmd_plot_pool(args: argparse.Namespace) -> int:
    from star.catalog import resolve_pool
    from star.plots import plot_pool_training
    from star.pool import WeightPool

    pool = WeightPool.load(resolve_pool(args.pool))
    title = f"{pool.robot_name} pool {pool.path.name}: P={pool.P}, K={pool.K}, {pool.precision}"
    print(f"wrote {plot_pool_training(pool.meta, args.output, title)}")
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
    p.add_argument("--dir", action="append", default=[], help="a folder holding pool folders")
    p.add_argument("--robot", default=None, help="only this robot's pools")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=_cmd_pools)


def _cmd_pools(args: argparse.Namespace) -> int:
    from star.catalog import list_pools

    skipped: list[str] = []
    entries = list_pools(args.dir, args.robot, skipped)
    for line in skipped:  # a pool this version cannot read: named, not silently gone
        print(f"star: {line}", file=sys.stderr)
    extra = [{"path": str(e.path), "shipped": e.shipped, "shadowed": e.shadowed} for e in entries]
    rows = [e.row() | x for e, x in zip(entries, extra, strict=True)]
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    if not rows:
        print("no weight pools found")
        return 0
    cols = [c for c in rows[0] if c not in ("path", "shipped", "shadowed")]
    width = {c: max(len(c), *(len(str(r[c])) for r in rows)) for c in cols}
    print("  ".join(c.ljust(width[c]) for c in cols).rstrip())
    for r in rows:
        print("  ".join(str(r[c]).ljust(width[c]) for c in cols).rstrip())
    print(
        "\nsuccess / int16: whole task space, MuJoCo physics, as recorded by\n"
        "  star eval --pool NAME --targets 5000 [--precision int16] --record\n"
        "part. mean: the mean of the partitions' own checks at training.\n"
        "Any --pool option takes a name from this list."
    )
    return 0


def _add_render(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "render",
        help="film a pool's actors reaching a few targets (GIF, or the last frame as PNG)",
        formatter_class=HelpFormatter,
    )
    p.add_argument("--pool", required=True, help="weight pool: a name (star pools) or a folder")
    p.add_argument("--targets", type=int, default=4, help="targets reached one after another")
    p.add_argument("--seed", type=int, default=0, help="seed of the target draw")
    p.add_argument("--fps", type=int, default=20)
    p.add_argument("--seconds", type=float, default=1.5, help="simulated seconds per target")
    p.add_argument("--width", type=int, default=480)
    p.add_argument("--height", type=int, default=360)
    p.add_argument("-o", "--output", required=True, help=".gif (animation) or .png file")
    add_pool_robot_arg(p)
    p.set_defaults(func=_cmd_render)


def _cmd_render(args: argparse.Namespace) -> int:
    from pathlib import Path

    import numpy as np

    from star.catalog import resolve_pool
    from star.deploy.render import GLUnavailableError, reach_frames, write_animation
    from star.pool import WeightPool

    if not (1 <= args.targets <= 50 and 1 <= args.fps <= 60 and 0 < args.seconds <= 10):
        raise ValueError("--targets must be 1-50, --fps 1-60 and --seconds in (0, 10]")
    if Path(args.output).suffix.lower() not in (".gif", ".png"):
        raise ValueError(f"{args.output}: write a .gif (animation) or a .png (last frame)")
    from star.files import check_output_file

    check_output_file(args.output, "-o")  # before the filming, not after it
    pool = WeightPool.load(resolve_pool(args.pool), check_model=False)
    robot = pool.robot(args.robot)
    rng = np.random.default_rng(args.seed)
    done = pool.finished()  # targets in trained partitions only (a partial pool too)
    from star.kinematics.task_space import sample_targets

    parts = rng.choice(done, size=args.targets)
    tar = np.vstack([sample_targets(robot, pool.P, int(i), 1, rng)[0] for i in parts])
    try:
        frames, dist = reach_frames(
            robot,
            pool,
            tar,
            fps=args.fps,
            seconds_per_target=args.seconds,
            width=args.width,
            height=args.height,
            last_only=Path(args.output).suffix.lower() == ".png",
        )
    except GLUnavailableError as exc:
        raise ValueError(str(exc)) from exc
    path = write_animation(frames, args.output, args.fps)
    mm = ", ".join(f"{1000 * d:.1f}" for d in dist)
    print(f"wrote {path} ({len(frames)} frames); final distances (mm): {mm}")
    return 0


def _add_train(sub: argparse._SubParsersAction) -> None:
    from star.learning.train_cli import add_train_parser

    add_train_parser(sub)


def _add_eval(sub: argparse._SubParsersAction) -> None:
    from star.learning.train_cli import add_eval_parser

    add_eval_parser(sub)


def _add_export(sub: argparse._SubParsersAction) -> None:
    from star.hardware.export import add_export_parser

    add_export_parser(sub)


# Subcommand registrars, in the order `star --help` lists them.
REGISTRARS: list[Callable[[argparse._SubParsersAction], None]] = [
    _add_info,
    _add_plot_task_space,
    _add_plot_pool,
    _add_pools,
    _add_render,
    _add_train,
    _add_eval,
    _add_export,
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
    args.argv = list(argv if argv is not None else sys.argv[1:])  # for provenance records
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


if __name__ == "__main__":
    sys.exit(main())
