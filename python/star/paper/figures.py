"""The paper's figures from star-bench's rows: Fig. 7's time and energy bars, Fig. 8's
success per partition, Fig. 9's storage trade-off and the headline ratios' sweep.
matplotlib, Agg backend, PNG out (star.plots)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from star.plots import pyplot, save_figure


def plot_fig7(rows: list[dict], families: list[str], path: str | os.PathLike, title: str) -> Path:
    """Bars of accelerator time (ms) and energy (uJ) per method for a run of tasks (Fig. 7),
    each bar labelled with its method's success rate.

    rows: dicts with "method", "accel_ms", "energy_uj" and "success" (log-scaled axes);
    families: each row's approach, "STAR", "Memory-rich" or "Heuristic" (its colour).
    """
    from matplotlib.patches import Patch

    plt = pyplot()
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
    return save_figure(fig, path)


def plot_fig8(
    parts: list[int], series: dict[str, list[float]], path: str | os.PathLike, title: str
) -> Path:
    """Success rate against the initial partition, one line per mapping (Fig. 8)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    for name, ys in series.items():
        ax.plot(parts, ys, marker="o", ms=3, label=name)
    ax.set_xlabel("initial partition (targets in partition 0)")
    ax.set_ylabel("success rate")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(title, fontsize=10)
    return save_figure(fig, path)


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
    plt = pyplot()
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
    return save_figure(fig, path)


def plot_sweep(rows: list[dict], path: str | os.PathLike, title: str) -> Path:
    """Memory-rich / STAR time and energy ratios against SPI ns per transfer: one colour
    per MAC latency, one line style per variant; the legend below the plots."""
    plt = pyplot()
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
    return save_figure(fig, path)
