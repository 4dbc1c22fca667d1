"""What the `star` commands share: the help formatter, the robot options and their
reading, the range check of numeric options."""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """--help shows each option's default, except where there is none to show."""

    def _get_help_string(self, action: argparse.Action) -> str:
        default = action.default
        # identity, not ==: a default of 0 is shown (0 == False); an empty list is none
        none = default is None or default is False or default is argparse.SUPPRESS
        if none or default == [] or action.required:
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


def check_ranges(args: argparse.Namespace, ranges: dict) -> None:
    """ValueError naming the first flag outside its range (NaN and inf included), before
    anything is written. `ranges`: dest -> (lowest, highest, lowest allowed itself?), None
    meaning unbounded on that side."""
    for name, (lo, hi, closed) in ranges.items():
        v = getattr(args, name, None)
        if v is None:
            continue
        flag = "--" + name.replace("_", "-")
        bad = not math.isfinite(v) or (lo is not None and (v < lo or (v == lo and not closed)))
        bad = bad or (hi is not None and v > hi)
        if bad:
            low = "" if lo is None else f"{'>=' if closed else '>'} {lo:g}"
            high = "" if hi is None else f"<= {hi:g}"
            raise ValueError(f"{flag} {v!r}: must be {' and '.join(x for x in (low, high) if x)}")


__all__ = [
    "HelpFormatter",
    "add_pool_robot_arg",
    "add_robot_args",
    "check_ranges",
    "robot_from_args",
]
