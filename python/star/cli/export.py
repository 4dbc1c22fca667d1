"""`star export`: an int16 network, or a whole weight pool with its selector, as one
self-contained C99 header (star.hardware.export writes it)."""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

from star.cli.common import HelpFormatter, add_pool_robot_arg

if TYPE_CHECKING:
    import numpy as np

    from star.hardware.quantize import QuantizedNetwork


def register(sub: argparse._SubParsersAction) -> None:
    _add_export(sub)


def _add_export(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "export",
        help="write int16 networks, or a whole pool with its selector, as one C99 header",
        description="Write one self-contained C99 header (weights, formats, inference "
        "functions; no malloc) for an int16 network file, or a weight pool with its selector, "
        "joint limits and forward kinematics; with --blob, the streamed form: the weights in a "
        "blob, a header that loads one network at a time. Only a pool header's forward "
        "kinematics need libm (link with -lm); the selector is exact integer arithmetic.",
        formatter_class=HelpFormatter,
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument(
        "--network",
        nargs="+",
        metavar="FILE.npz",
        help="network file(s) (star.hardware.network_file format); several make a pool",
    )
    src.add_argument(
        "--pool",
        metavar="POOL",
        help="a weight pool, by name (star pools) or folder: the whole pool with its selector, or "
        "one partition with --partition; quantised on whole-task-space observations",
    )
    p.add_argument(
        "--partition",
        type=int,
        metavar="I",
        help="with --pool: export partition I only",
    )
    p.add_argument("--header", required=True, metavar="OUT.h", help="header file to write")
    p.add_argument(
        "--blob",
        metavar="OUT.bin",
        help="streamed form: write the weights to this blob (for external flash, an SD card, "
        "a file) and a header without them that loads one network at a time (star_load_net; "
        "docs/embedded.md)",
    )
    add_pool_robot_arg(p)
    p.add_argument("--prefix", default="star", help="prefix of every C symbol")
    p.add_argument(
        "--calibration",
        metavar="FILE.npy",
        help="sample inputs (N, in) to quantise an fp32 network with",
    )
    p.add_argument(
        "--partitions",
        type=int,
        metavar="P",
        help="also emit star_select_partition for P azimuth sectors",
    )
    p.set_defaults(func=run_export_command)


def _pool_networks(
    pool_dir: str | os.PathLike,
    partition: int | None,
    calib: np.ndarray | None,
    robot_arg: str | None = None,
) -> tuple[list[QuantizedNetwork], int | None, str, Any, list[tuple[int, float]]]:
    """The int16 networks of a weight pool (all partitions and inner actors, or one), its
    P, a source line, its robot (the recorded one, or `robot_arg` naming the same arm's
    file) and its inner actors (partition, r_xy_max m)."""
    from star.hardware.quantize import quantize
    from star.learning.envs import calibration_observations
    from star.pool import WeightPool

    pool = WeightPool.load(pool_dir, check_model=False)
    robot = pool.robot(robot_arg)  # checks the model file's sha256
    if partition is None:
        if not pool.is_complete():
            raise ValueError(
                f"pool {pool_dir} has {len(pool.finished())} of {pool.P} partitions trained; "
                "a pool header needs all of them (export one with --partition I)"
            )
        indices, P = pool.finished_keys(), pool.P
    else:
        if not 0 <= partition < pool.P:
            raise ValueError(
                f"--partition {partition}: the pool has partitions 0 to {pool.P - 1}; "
                "an inner actor is exported with its pool (no --partition)"
            )
        indices, P = [partition], None
    if calib is None:
        calib = calibration_observations(robot)
    nets = [quantize(pool.actor(i), calib) for i in indices]
    which = "all partitions" if partition is None else f"partition {partition}"
    inner = sorted(pool.inner_radii().items()) if partition is None else []
    if inner:
        which += f" and {len(inner)} inner actors"
    source = f"weight pool {Path(pool_dir).name} ({robot.name}, P = {pool.P}, {which})"
    return nets, P, source, robot, inner


def _same_file(a: Path, b: Path) -> bool:
    """a and b name one file: the same path once resolved, or (both existing) one inode."""
    if a.resolve() == b.resolve():
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:  # one of them does not exist yet
        return False


def run_export_command(args: argparse.Namespace) -> int:
    from star.files import atomic_write_bytes, check_output_file, load_npy, probe_writable
    from star.hardware.export import export_header, render_header, render_streamed

    header = check_output_file(args.header, "--header")  # before any work
    probe_writable(header.parent)
    if args.blob is not None:
        blob_path = check_output_file(args.blob, "--blob")
        if _same_file(header, blob_path):
            raise ValueError(
                f"--blob {args.blob} is the --header file: the header would overwrite the "
                "blob; give the blob a file of its own (e.g. pool.bin)"
            )
        probe_writable(blob_path.parent)
    if args.pool is None and args.robot is not None:
        raise ValueError("--robot needs --pool (a network file records no arm)")
    calib = None
    if args.calibration:
        calib = load_npy(args.calibration, "--calibration file")
    if args.pool is not None:
        if args.partitions is not None:
            raise ValueError("--partitions comes from the pool; do not pass it with --pool")
        from star.catalog import resolve_pool

        nets, P, source, robot, inner = _pool_networks(
            resolve_pool(args.pool), args.partition, calib, args.robot
        )
        kw: dict[str, Any] = dict(
            prefix=args.prefix,
            source=source,
            partitions=P,
            joint_limits=robot.joint_limits,
            inner=inner,
            # the chain of robot.fk, for the header's star_fk (p_cur and d of the state)
            kinematics=(robot._chain.rot, robot._chain.trans, robot._chain.tip),
        )
        one = nets if len(nets) > 1 else nets[0]
        if args.blob is not None:
            text, blob = render_streamed(one, **kw)
            print(f"wrote {atomic_write_bytes(args.blob, blob, '--blob')} ({len(blob)} bytes)")
        else:
            text = render_header(one, **kw)
        print(f"wrote {atomic_write_bytes(args.header, text.encode(), '--header')}")
        return 0
    if args.partition is not None:
        raise ValueError("--partition needs --pool")
    if args.blob is not None:
        from star.hardware.export import load_networks

        qnets = load_networks(args.network, calib)
        text, blob = render_streamed(
            qnets if len(qnets) > 1 else qnets[0], prefix=args.prefix, partitions=args.partitions
        )
        print(f"wrote {atomic_write_bytes(args.blob, blob, '--blob')} ({len(blob)} bytes)")
        print(f"wrote {atomic_write_bytes(args.header, text.encode(), '--header')}")
        return 0
    nets = args.network if len(args.network) > 1 else args.network[0]
    path = export_header(
        nets, args.header, prefix=args.prefix, calibration=calib, partitions=args.partitions
    )
    print(f"wrote {path}")
    return 0
