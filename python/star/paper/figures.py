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


def fig9_kind(row: dict) -> str:
    """What a Fig. 9 row is, from its source: "search" (a search record: partition 0 at
    the accepted P), "complete" (a complete pool, the design points among them), "partial"
    (a pool with some partitions trained) or "none" (nothing trained)."""
    src = str(row.get("source") or "")
    if row.get("total_bytes") in (None, "") or src.startswith("not trained"):
        return "none"
    if src.startswith("search record"):
        return "search"
    return "complete" if "(complete" in src else "partial"


#: a row's kind -> (legend text, bar alpha, bar hatch, success marker)
FIG9_KINDS: dict[str, tuple[str, float, str | None, str]] = {
    "complete": ("complete pool", 0.9, None, "o"),
    "partial": ("pool, some partitions trained", 0.45, None, "s"),
    "search": ("search record (partition 0 at the accepted P)", 0.5, "///", "^"),
}
PRECISION_COLOURS = {"fp32": "tab:blue", "int16": "tab:orange"}


def _kib(b: int) -> str:
    return f"{b // 1048576} MiB" if b >= 1048576 else f"{b // 1024} KiB"


def fig9_slots(rows: list[dict]) -> list[tuple[float, dict]]:
    """(x, row) of every trained row: one slot each, grouped by per-network size (largest
    first, one unit apart), fp32 before int16, then by P, search records first."""
    trained = [r for r in rows if fig9_kind(r) != "none"]
    sizes = sorted({int(r["size_bytes"]) for r in trained}, reverse=True)
    order = {"search": 0, "complete": 1, "partial": 2}
    out = []
    for g, size in enumerate(sizes):
        sel = sorted(
            (r for r in trained if int(r["size_bytes"]) == size),
            key=lambda r: (r["precision"] != "fp32", int(r["P"]), order[fig9_kind(r)]),
        )
        w = 0.8 / len(sel)
        out += [(g - 0.4 + w * (k + 0.5), r) for k, r in enumerate(sel)]
    return out


def fig9_figure(rows: list[dict], title: str):
    """Total storage (bars, log scale, labelled with P) and success rate (below, at the same
    places) of every trained row against the per-network size (Fig. 9).

    rows: dicts with "size_bytes", "precision", "P", "total_bytes" (or None), "success"
    (or None), "source" (fig9_kind reads it). Every trained row gets a bar of its own, so
    a design-point pool is never hidden behind a search record of the same size; the
    least total storage per size and precision (fig9_curve: the trade-off) is joined by
    a line. Sizes with nothing trained are named under the plot, not drawn."""
    from matplotlib.legend_handler import HandlerTuple
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    plt = pyplot()
    fig, (ax, low) = plt.subplots(
        2, 1, figsize=(11, 7), sharex=True, gridspec_kw={"height_ratios": [3, 2]}
    )
    slots = fig9_slots(rows)
    sizes = sorted({int(r["size_bytes"]) for _, r in slots}, reverse=True)
    width = min(
        [0.8 / max(1, sum(int(r["size_bytes"]) == s for _, r in slots)) for s in sizes] or [0.8]
    )
    for x, r in slots:
        kind = fig9_kind(r)
        colour = PRECISION_COLOURS.get(r["precision"], "tab:gray")
        total = int(r["total_bytes"])
        ax.bar(
            x,
            total / 1024,
            width=width * 0.9,
            color=colour,
            alpha=FIG9_KINDS[kind][1],
            hatch=FIG9_KINDS[kind][2],
            edgecolor="k" if kind == "complete" else colour,
            lw=0.8,
            gid=f"fig9-bar {r['precision']} P={r['P']} {r['source']}",
        )
        label = f"P={r['P']}"
        nb = r.get("actor_bytes")
        if nb not in (None, "") and total // int(nb) > int(r["P"]):
            label += f"\n+{total // int(nb) - int(r['P'])} inner"
        ax.annotate(
            label,
            (x, total / 1024),
            xytext=(0, 2),
            textcoords="offset points",
            ha="center",
            va="bottom",
            fontsize=7,
        )
        if r.get("success") not in (None, ""):
            y = float(r["success"])
            low.plot(
                x,
                y,
                FIG9_KINDS[kind][3],
                color=colour,
                mec="k",
                mew=0.5,
                ms=6,
                gid=f"fig9-success {r['precision']} P={r['P']} {r['source']}",
            )
            low.annotate(
                f"{y:.3f}",
                (x, y),
                xytext=(0, -11),
                textcoords="offset points",
                ha="center",
                fontsize=7,
            )
    x_of = {id(r): x for x, r in slots}
    curves = 0
    for prec, colour in PRECISION_COLOURS.items():
        curve = sorted(fig9_curve([r for _, r in slots], prec), key=lambda r: x_of[id(r)])
        if len(curve) > 1:
            curves += 1
            ax.plot(  # behind the bars: seen between them, never over a label
                [x_of[id(r)] for r in curve],
                [int(r["total_bytes"]) / 1024 for r in curve],
                "--",
                color=colour,
                lw=1,
                zorder=0.5,
            )
    for g in range(1, len(sizes)):
        for a in (ax, low):
            a.axvline(g - 0.5, color="0.8", lw=0.8)
    ax.set_yscale("log")
    ax.set_ylabel("total storage (KiB, log)")
    if slots:
        tops = [int(r["total_bytes"]) / 1024 for _, r in slots]
        ax.set_ylim(min(tops) / 2, max(tops) * 3)
    else:
        ax.text(0.5, 0.5, "nothing trained at these sizes", transform=ax.transAxes, ha="center")
    ax.grid(axis="y", alpha=0.3)
    ax.set_title(title, fontsize=10)
    succ = [float(r["success"]) for _, r in slots if r.get("success") not in (None, "")]
    low.set_ylim(max(0.0, min([*succ, 0.95]) - 0.03), 1.01)
    low.set_ylabel("success rate")
    low.grid(axis="y", alpha=0.3)
    low.set_xticks(range(len(sizes)))
    low.set_xticklabels([_kib(s) for s in sizes], fontsize=9)
    low.set_xlim(-0.5, max(len(sizes), 1) - 0.5)
    low.set_xlabel("per-network size (fp32 actors quantised to int16 are half their size)")
    handles: list = [Patch(color=c, label=p) for p, c in PRECISION_COLOURS.items()]
    labels = list(PRECISION_COLOURS)
    for k, (name, alpha, hatch, m) in FIG9_KINDS.items():
        n = sum(fig9_kind(r) == k for _, r in slots)
        if n:  # its bar above and its marker below, as one entry
            bar = Patch(
                facecolor="0.6",
                alpha=alpha,
                hatch=hatch,
                edgecolor="k" if k == "complete" else "0.6",
            )
            handles.append((bar, Line2D([], [], ls="none", marker=m, color="0.6", mec="k")))
            labels.append(f"{name} ({n})")
    if curves:
        handles.append(Line2D([], [], ls="--", color="0.4"))
        labels.append("least total storage at each size (the trade-off)")
    fig.legend(
        handles,
        labels,
        handler_map={tuple: HandlerTuple(ndivide=None)},
        loc="lower center",
        ncol=3,
        fontsize=8,
        frameon=False,
    )
    empty = [
        s for s in sorted({int(r["size_bytes"]) for r in rows}, reverse=True) if s not in sizes
    ]
    note = (
        "success: runtime tasks through the accelerator for pools; the search's own check "
        "of partition 0 for search records"
    )
    if empty:
        note += (
            f"\nnothing trained at {', '.join(_kib(s) for s in empty)} (in the table, not drawn)"
        )
    fig.text(0.5, 0.11, note, ha="center", fontsize=8, color="0.3")
    fig.subplots_adjust(bottom=0.22, hspace=0.08)
    return fig


def plot_fig9(rows: list[dict], path: str | os.PathLike, title: str) -> Path:
    """fig9_figure written to path (PNG)."""
    return save_figure(fig9_figure(rows, title), path)


#: the sweep's variants: column suffix -> (line style, what it is)
SWEEP_VARIANTS = {
    "": ("-", "as run (memory-rich streamed each inference)"),
    "_fit": ("--", "all fit SRAM (memory-rich resident)"),
    "_fit_cold": (":", "the same, STAR's SRAM emptied every task"),
}


def sweep_lines(rows: list[dict], key: str, rtol: float = 0.01) -> list[dict]:
    """The lines of one sweep panel (key "time_ratio" or "energy_ratio"): a series per
    (MAC latency, variant), and series that agree within rtol at every SPI speed (on a
    log axis they would lie on each other) merged into one line whose label names them
    all. Each: {"x", "y", "macs", "variants", "label", "style"}."""
    macs = sorted({float(r["mac_ns"]) for r in rows})
    series = []
    for mac in macs:
        sel = sorted((r for r in rows if float(r["mac_ns"]) == mac), key=lambda r: r["spi_ns"])
        for suffix in SWEEP_VARIANTS:
            if sel and key + suffix in sel[0]:
                series.append(
                    (
                        mac,
                        suffix,
                        [float(r["spi_ns"]) for r in sel],
                        [float(r[key + suffix]) for r in sel],
                    )
                )
    lines: list[dict] = []
    for mac, suffix, xs, ys in series:
        for ln in lines:
            if ln["x"] == xs and np.allclose(ys, ln["y"], rtol=rtol, atol=0.0):
                if mac not in ln["macs"]:
                    ln["macs"].append(mac)
                if suffix not in ln["variants"]:
                    ln["variants"].append(suffix)
                break
        else:
            lines.append({"x": xs, "y": ys, "macs": [mac], "variants": [suffix]})
    for ln in lines:
        ln["style"] = SWEEP_VARIANTS[ln["variants"][0]][0]
        names = " = ".join(SWEEP_VARIANTS[v][1] for v in ln["variants"])
        if len(macs) > 1 and len(ln["macs"]) == len(macs):
            when = f"any MAC latency ({', '.join(f'{m:g}' for m in macs)} ns)"
        else:
            when = "MAC " + ", ".join(f"{m:g}" for m in ln["macs"]) + " ns"
        ln["label"] = f"{names}; {when}"
    return lines


def sweep_figure(rows: list[dict], title: str):
    """Memory-rich / STAR time and energy ratios against SPI ns per transfer (log-log):
    one line per MAC latency and variant, lines that coincide drawn once with a label
    naming each series they stand for; a legend under each panel."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(13, 5.5))
    macs = sorted({float(r["mac_ns"]) for r in rows})
    palette = dict(
        zip(macs, plt.get_cmap("viridis")(np.linspace(0.0, 0.8, len(macs))), strict=True)
    )
    for ax, key, lab in (
        (axes[0], "time_ratio", "time ratio (memory-rich / STAR)"),
        (axes[1], "energy_ratio", "energy ratio (memory-rich / STAR)"),
    ):
        for ln in sweep_lines(rows, key):
            colour = palette[ln["macs"][0]] if len(ln["macs"]) == 1 else "0.2"
            ax.plot(
                ln["x"], ln["y"], ln["style"], color=colour, marker="o", ms=3, label=ln["label"]
            )
            y0 = ln["y"][0]
            ax.annotate(  # the value at the fastest SPI (the lines spread most there)
                f"{y0:,.0f}x" if y0 >= 100 else f"{y0:.3g}x",
                (ln["x"][0], y0),
                xytext=(-5, 0),
                textcoords="offset points",
                ha="right",
                va="center",
                fontsize=7,
                color=colour,
            )
        ax.set_xscale("log")
        ax.set_yscale("log")
        spi = [float(r["spi_ns"]) for r in rows]
        if spi:  # room on the left for the values
            ax.set_xlim(min(spi) / 3, max(spi) * 1.4)
        ax.set_xlabel("SPI ns per transfer (slower to the right)")
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3, which="both")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), frameon=False)
    fig.suptitle(
        f"{title}: memory-rich / STAR, replayed at other SPI speeds and MAC latencies "
        "(lines that coincide drawn once)",
        fontsize=10,
    )
    fig.subplots_adjust(bottom=0.38, wspace=0.28)
    return fig


def plot_sweep(rows: list[dict], path: str | os.PathLike, title: str) -> Path:
    """sweep_figure written to path (PNG)."""
    return save_figure(sweep_figure(rows, title), path)
