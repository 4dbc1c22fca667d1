"""Figures people would rather look at than read. matplotlib, Agg backend, PNG out."""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from star.robots import Robot


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: str | os.PathLike) -> Path:
    """Write the figure atomically: a killed run never leaves half a PNG."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    try:
        fig.savefig(tmp, dpi=120, bbox_inches="tight", format=out.suffix.lstrip(".") or "png")
    finally:
        _pyplot().close(fig)
    os.replace(tmp, out)
    return out


def plot_task_space(
    robot: Robot, P: int, path: str | os.PathLike, n: int = 20_000, seed: int = 0
) -> Path:
    """Reachable end-effector samples coloured by azimuth partition (paper Fig. 5).

    Samples are FK of joint configurations drawn uniformly inside the limits.
    Left: 3-D view; right: top view (x-y) with the sector boundaries.
    """
    from star.task_space import TWO_PI, fit_task_space, partition_of

    if n < 1:
        raise ValueError(f"number of samples must be >= 1, got {n}")
    rng = np.random.default_rng(seed)
    xyz = robot.fk(robot.sample_q(n, rng))
    part = partition_of(xyz, P)
    bounds = fit_task_space(robot)
    plt = _pyplot()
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
    return _save(fig, path)


# --------------------------------------------------------------------------- star-bench


def plot_fig7(rows: list[dict], families: list[str], path: str | os.PathLike, title: str) -> Path:
    """Bars of accelerator time (ms) and energy (uJ) per method for a run of tasks (Fig. 7),
    each bar labelled with its method's success rate.

    rows: dicts with "method", "accel_ms", "energy_uj" and "success" (log-scaled axes);
    families: each row's approach, "STAR", "Memory-rich" or "Heuristic" (its colour).
    """
    from matplotlib.patches import Patch

    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(13, 5))
    names = [r["method"] for r in rows]
    x = np.arange(len(rows))
    kinds = {"STAR": "tab:green", "Memory-rich": "tab:red", "Heuristic": "tab:blue"}
    colours = [kinds.get(f, "tab:gray") for f in families]
    for ax, key, label in (
        (axes[0], "accel_ms", "accelerator time (ms, log)"),
        (axes[1], "energy_uj", "accelerator energy (uJ, log)"),
    ):
        vals = [max(float(r[key]), 1e-9) for r in rows]
        ax.bar(x, vals, color=colours)
        ax.set_yscale("log")
        for xi, v, r in zip(x, vals, rows, strict=True):
            if r.get("success") not in (None, ""):
                ax.text(xi, v * 1.15, f"{float(r['success']):.2f}", ha="center", fontsize=7)
        ax.set_ylim(top=max(vals) * 4)
        ax.set_xticks(x)
        ax.set_xticklabels(names, rotation=45, ha="right", fontsize=8)
        ax.set_ylabel(label)
        ax.grid(axis="y", alpha=0.3)
    handles = [Patch(color=c, label=k) for k, c in kinds.items()]
    fig.legend(
        handles=handles,
        loc="upper center",
        ncol=3,
        bbox_to_anchor=(0.5, 0.93),
        frameon=False,
        title="numbers on the bars: success rate (within 5 mm)",
        title_fontsize=8,
    )
    fig.suptitle(title, fontsize=10)
    fig.subplots_adjust(top=0.8, bottom=0.3)
    return _save(fig, path)


def plot_fig8(
    parts: list[int], series: dict[str, list[float]], path: str | os.PathLike, title: str
) -> Path:
    """Success rate against the initial partition, one line per mapping (Fig. 8)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    for name, ys in series.items():
        ax.plot(parts, ys, marker="o", ms=3, label=name)
    ax.set_xlabel("initial partition (targets in partition 0)")
    ax.set_ylabel("success rate")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(title, fontsize=10)
    return _save(fig, path)


def fig9_curve(rows: list[dict], precision: str) -> list[dict]:
    """Per size, the row at `precision` with the least total storage (then the higher
    success); rows without a total are skipped."""
    best: dict[int, dict] = {}
    for r in rows:
        if r["precision"] != precision or not r["total_bytes"]:
            continue
        cur = best.get(r["size_bytes"])
        key = (r["total_bytes"], -(r["success"] or 0.0))
        if cur is None or key < (cur["total_bytes"], -(cur["success"] or 0.0)):
            best[r["size_bytes"]] = r
    return list(best.values())


def plot_fig9(rows: list[dict], path: str | os.PathLike, title: str) -> Path:
    """Total storage (bars, labelled with P) and success rate (points) against
    per-network size (Fig. 9).

    rows: dicts with "size_bytes", "precision", "P", "total_bytes" (or None),
    "success" (or None). Where several rows share a size and precision (a search
    record and pools at other P), the one with the least total storage is drawn
    (then the higher success): the trade-off curve, not every pool made on the way.
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(9, 4.8))
    ax2 = ax.twinx()
    drawn = fig9_curve(rows, "fp32") + fig9_curve(rows, "int16")
    # only the sizes something was trained at: no empty groups
    sizes = sorted({r["size_bytes"] for r in drawn}, reverse=True) or sorted(
        {r["size_bytes"] for r in rows}, reverse=True
    )
    x = {s: i for i, s in enumerate(sizes)}
    for k, prec in enumerate(("fp32", "int16")):
        sel = fig9_curve(rows, prec)
        xs = [x[r["size_bytes"]] + (k - 0.5) * 0.35 for r in sel]
        bars = ax.bar(
            xs,
            [r["total_bytes"] / 1024 for r in sel],
            width=0.35,
            alpha=0.6,
            label=f"total storage {prec}",
        )
        for bar, r in zip(bars, sel, strict=True):
            ax.annotate(
                f"P={r['P']}",
                (bar.get_x() + bar.get_width() / 2, bar.get_height()),
                ha="center",
                va="bottom",
                fontsize=7,
            )
        ps = [(xi, r["success"]) for xi, r in zip(xs, sel, strict=True) if r["success"] is not None]
        if ps:
            ax2.plot(*zip(*ps, strict=True), "o", label=f"success {prec}")
    ax.set_xticks(range(len(sizes)))
    ax.set_xticklabels(
        [f"{s // 1048576} MiB" if s >= 1048576 else f"{s // 1024} KiB" for s in sizes], fontsize=9
    )
    ax.set_xlabel("per-network size")
    ax.set_ylabel("total storage (KiB)")
    if not any(r["total_bytes"] for r in rows):
        ax.text(0.5, 0.5, "nothing trained at these sizes", transform=ax.transAxes, ha="center")
    ax2.set_ylabel("success rate")
    ax2.set_ylim(-0.02, 1.02)
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=4)
    ax.set_title(title, fontsize=10)
    fig.subplots_adjust(bottom=0.25)
    return _save(fig, path)


def plot_sweep(rows: list[dict], path: str | os.PathLike, title: str) -> Path:
    """Memory-rich / STAR time and energy ratios against SPI ns per transfer: one colour
    per MAC latency, one line style per variant; the legend below the plots."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(12, 5))
    macs = sorted({r["mac_ns"] for r in rows})
    palette = plt.get_cmap("viridis")(np.linspace(0.0, 0.85, len(macs)))
    variants = (
        ("", "-", "as run"),
        ("_fit", "--", "all fit SRAM"),
        ("_fit_cold", ":", "fit, STAR cold"),
    )
    for colour, mac in zip(palette, macs, strict=True):
        sel = sorted((r for r in rows if r["mac_ns"] == mac), key=lambda r: r["spi_ns"])
        for ax, key in ((axes[0], "time_ratio"), (axes[1], "energy_ratio")):
            for suffix, style, name in variants:
                if key + suffix in sel[0]:
                    ax.plot(
                        [r["spi_ns"] for r in sel],
                        [r[key + suffix] for r in sel],
                        style,
                        color=colour,
                        marker="o",
                        ms=3,
                        label=f"MAC {mac:g} ns, {name}",
                    )
    for ax, lab in (
        (axes[0], "time ratio (memory-rich / STAR)"),
        (axes[1], "energy ratio (memory-rich / STAR)"),
    ):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("SPI ns per transfer")
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(macs), fontsize=8, frameon=False)
    fig.suptitle(title, fontsize=10)
    fig.subplots_adjust(bottom=0.3, wspace=0.3)
    return _save(fig, path)


def plot_pool_training(meta: dict, path: str | os.PathLike, title: str) -> Path:
    """Per partition of a pool (pool.json's metadata): the physics success it stored,
    and for partitions made by transfer the kinematic success of their turned start
    and after fine-tuning; seeds and fine-tuned partitions marked, rho drawn."""
    plt = _pyplot()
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
    return _save(fig, path)
