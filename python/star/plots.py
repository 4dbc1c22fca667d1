"""Figures people would rather look at than read. matplotlib, Agg backend, PNG out.

The task space and a pool's training here; the paper's Fig. 7 / 8 / 9 in
star.paper.figures."""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from star.kinematics.robots import Robot


def pyplot():
    """matplotlib.pyplot on the Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: str | os.PathLike) -> Path:
    """Write the figure through star.files.atomic_output: a killed or failed run never
    leaves half a PNG, nor a temporary file."""
    from star.files import atomic_output

    out = Path(path)
    try:
        with atomic_output(out, "figure") as tmp:
            fig.savefig(tmp, dpi=120, bbox_inches="tight", format=out.suffix.lstrip(".") or "png")
    finally:
        pyplot().close(fig)
    return out


def plot_task_space(
    robot: Robot, P: int, path: str | os.PathLike, n: int = 20_000, seed: int = 0
) -> Path:
    """Reachable end-effector samples coloured by azimuth partition (paper Fig. 5).

    Samples are FK of joint configurations drawn uniformly inside the limits.
    Left: 3-D view; right: top view (x-y) with the sector boundaries.
    """
    from star.files import check_output_file
    from star.kinematics.task_space import TWO_PI, fit_task_space, partition_of

    check_output_file(path, "figure")  # before the work, not after it
    if n < 1:
        raise ValueError(f"number of samples must be >= 1, got {n}")
    rng = np.random.default_rng(seed)
    xyz, _ = robot.sample_reachable(n, rng)  # above the floor, if the robot has one
    part = partition_of(xyz, P)
    bounds = fit_task_space(robot)
    plt = pyplot()
    fig = plt.figure(figsize=(13, 5.8))
    # One hue per sector round the circle (no colour repeats), every other sector darker
    # so that neighbours still contrast.
    colours = plt.get_cmap("hsv")(part / P)
    colours[:, :3] *= np.where(part % 2 == 0, 1.0, 0.6)[:, None]
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax3.scatter(xyz[:, 0], xyz[:, 1], xyz[:, 2], c=colours, s=1, alpha=0.5)
    for set_label, name in ((ax3.set_xlabel, "x"), (ax3.set_ylabel, "y"), (ax3.set_zlabel, "z")):
        set_label(f"{name} (m)", labelpad=10)
    ax3.tick_params(labelsize=7)
    ax3.set_box_aspect((1, 1, 0.9), zoom=0.85)
    ax3.set_title(f"{robot.name}: {n} reachable samples, P = {P}")
    ax = fig.add_subplot(1, 2, 2)
    ax.scatter(xyz[:, 0], xyz[:, 1], c=colours, s=1, alpha=0.5)
    # The sphere's r_max is a 3-D radius; seen from above the points end at the arm's
    # horizontal reach, so the circle and sector lines are drawn there.
    h = float(np.max(np.hypot(xyz[:, 0], xyz[:, 1])))
    # At most 64 boundary lines: beyond that they merge into a grey disc.
    for k in range(0, P, max(1, P // 64)):
        phi = k * TWO_PI / P  # phi = atan2(x, y): x = r sin(phi), y = r cos(phi)
        ax.plot([0, h * np.sin(phi)], [0, h * np.cos(phi)], color="k", lw=0.4, alpha=0.6)
    circle = np.linspace(0, TWO_PI, 256)
    ax.plot(h * np.sin(circle), h * np.cos(circle), "k--", lw=0.6)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(
        f"top view: sector 0 starts at +y; horizontal reach {h:.2f} m (sphere r_max "
        f"{bounds.r_max:.2f} m)",
        fontsize=10,
    )
    fig.subplots_adjust(wspace=0.25)
    return save_figure(fig, path)


# --------------------------------------------------------------------------- star-bench


def plot_pool_training(meta: dict, path: str | os.PathLike, title: str) -> Path:
    """Per partition of a pool (pool.json's metadata): the physics success it stored,
    and for partitions made by transfer the kinematic success of their turned start
    and after fine-tuning; seeds and fine-tuned partitions marked, rho drawn."""
    from star.files import check_output_file

    check_output_file(path, "figure")
    plt = pyplot()
    parts = meta["partitions"]
    idx = sorted(int(k) for k in parts)
    phys = [parts[str(i)].get("success_rate", np.nan) for i in idx]
    fig, ax = plt.subplots(figsize=(10, 4))
    ax.plot(idx, phys, ".", ms=3, color="k", label="stored, MuJoCo physics")
    moved = [i for i in idx if "start_from" in parts[str(i)]]
    if moved:
        before = [parts[str(i)]["kinematic_success_before"] for i in moved]
        after = [parts[str(i)]["kinematic_success_after"] for i in moved]
        ax.plot(moved, before, ".", ms=2, color="tab:blue", label="turned neighbour (kinematic)")
        ax.plot(moved, after, ".", ms=2, color="tab:green", label="after fine-tune (kinematic)")
        tuned = [i for i in moved if parts[str(i)].get("ppo_iterations", 0) > 0]
        ax.plot(
            tuned,
            [parts[str(i)]["kinematic_success_after"] for i in tuned],
            "o",
            ms=3,
            mfc="none",
            color="tab:green",
            label=f"fine-tuned ({len(tuned)})",
        )
    seeds = [i for i in idx if "start_from" not in parts[str(i)]]
    ax.plot(
        seeds,
        [parts[str(i)].get("success_rate", np.nan) for i in seeds],
        "r*",
        ms=10,
        label="seed, trained in full",
    )
    rho = meta.get("transfer", {}).get("rho", meta.get("rho"))
    if rho is not None:
        ax.axhline(float(rho), color="r", lw=0.6, ls="--", label=f"rho {rho}")
    lo = np.nanmin([*phys, 1.0]) if phys else 0.0
    ax.set_ylim(max(0.0, min(lo, 0.9) - 0.02), 1.005)
    ax.set_xlim(-0.5, meta["P"] - 0.5)
    ax.set_xlabel(f"partition (azimuth sector of {meta['P']})")
    ax.set_ylabel("success rate within tau")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower left")
    ax.set_title(title, fontsize=10)
    return save_figure(fig, path)
