"""`star render`: film a pool's actors reaching a few targets."""

from __future__ import annotations

import argparse

from star.cli.common import HelpFormatter, add_pool_robot_arg


def register(sub: argparse._SubParsersAction) -> None:
    _add_render(sub)


def _add_render(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "render",
        help="film a pool's actors reaching a few targets (GIF, or the last frame as PNG)",
        formatter_class=HelpFormatter,
    )
    p.add_argument("--pool", required=True, help="weight pool: a name (star pools) or a folder")
    p.add_argument("--targets", type=int, default=4, help="targets reached one after another")
    p.add_argument("--seed", type=int, default=0, help="seed of the target draw")
    p.add_argument("--fps", type=int, default=20, help="frames per second of the GIF")
    p.add_argument("--seconds", type=float, default=1.5, help="simulated seconds per target")
    p.add_argument("--width", type=int, default=480, help="frame width, pixels")
    p.add_argument("--height", type=int, default=360, help="frame height, pixels")
    p.add_argument("-o", "--output", required=True, help=".gif (animation) or .png file")
    add_pool_robot_arg(p)
    p.set_defaults(func=_cmd_render)


def _cmd_render(args: argparse.Namespace) -> int:
    from pathlib import Path

    import numpy as np

    from star.catalog import resolve_pool
    from star.deploy.render import reach_frames, write_animation
    from star.kinematics.scene import GLUnavailableError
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
