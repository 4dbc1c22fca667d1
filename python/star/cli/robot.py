"""`star info` and `star plot-task-space`: a robot, its joint limits and task space."""

from __future__ import annotations

import argparse
import json
from typing import Any

from star.cli.common import HelpFormatter, add_robot_args, robot_from_args


def register(sub: argparse._SubParsersAction) -> None:
    _add_info(sub)
    _add_plot_task_space(sub)


def _add_info(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "info",
        help="robot DoF, joint limits and fitted task-space bounds",
        formatter_class=HelpFormatter,
    )
    add_robot_args(p, required=False)
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.add_argument(
        "--cpu",
        action="store_true",
        help="the inference kernels: the one that runs and those this CPU supports "
        "(STAR_KERNEL=scalar|avx2|avxvnni|avx512|avx512vnni|neon forces one); --robot optional",
    )
    p.set_defaults(func=_cmd_info, info_parser=p)


def _cpu_info() -> dict[str, Any]:
    import os

    from star import _core

    return {
        "kernel": _core.kernel(),
        "best": _core.best_kernel(),
        "supported": _core.kernels_supported(),
        "kernels": _core.kernels(),
        "STAR_KERNEL": os.environ.get("STAR_KERNEL"),
        "features": _core.cpu_features(),
    }


def _print_cpu(cpu: dict[str, Any]) -> None:
    forced = f"STAR_KERNEL={cpu['STAR_KERNEL']}" if cpu["STAR_KERNEL"] else "the best this CPU runs"
    print(f"kernel       {cpu['kernel']}  ({forced})")
    print(f"supported    {', '.join(cpu['supported'])}  (of {', '.join(cpu['kernels'])})")
    print("cpu features " + " ".join(k for k, v in cpu["features"].items() if v))


def _cmd_info(args: argparse.Namespace) -> int:
    import numpy as np

    from star.kinematics.task_space import fit_task_space

    if args.robot is None:
        if not args.cpu:
            args.info_parser.error("the following arguments are required: --robot (or --cpu)")
        cpu = _cpu_info()
        if args.json:
            print(json.dumps({"cpu": cpu}, indent=2))
        else:
            _print_cpu(cpu)
        return 0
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
    if args.cpu:
        info["cpu"] = _cpu_info()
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
    if args.cpu:
        _print_cpu(info["cpu"])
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
    p.add_argument("--seed", type=int, default=0, help="seed of the sampled joint configurations")
    p.add_argument("-o", "--output", required=True, help="PNG file to write")
    p.set_defaults(func=_cmd_plot_task_space)


def _cmd_plot_task_space(args: argparse.Namespace) -> int:
    from star.plots import plot_task_space

    path = plot_task_space(
        robot_from_args(args), args.partitions, args.output, n=args.samples, seed=args.seed
    )
    print(f"wrote {path}")
    return 0
