"""The paper's Fig. 3 from shipped results: whole-task-space network size against DoF.

Reads models/fig3/ (no training): ``fk_sweep.json`` (experiments/fig3/fk_sweep.py: one
whole-space actor per set-up and width K, trained through the FK), ``ppo_sweep.json``
(experiments/fig3/ppo_sweep.py: the same by PPO, ``star train --partitions 1``) and
``star.json`` (experiments/fig3/star_answer.py: the actor size and P that Algorithm 1
accepts for each set-up). For each set-up and trainer the needed memory is the smallest
measured actor whose success reaches BAR; where none does, it is extrapolated (a
least-squares line through the points, logit(success) against log2(bytes)) and marked so.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

from star.paths import models_dir

#: success (5 mm, one shot) a whole-space actor must reach to count as "enough memory"
BAR = 0.95
#: the paper's Fig. 3 reading: nearly 1 GB at 8 DoF (section II-B)
PAPER_8DOF_BYTES = 1e9
SETUP_ORDER = ("drv90l-5dof", "drv90l", "panda", "drv90l-dual-8dof")


def load_results(folder: Path | None = None) -> dict[str, Any]:
    """The shipped Fig. 3 records: {"fk": [...], "ppo": [...], "star": [...], "commands": {}}."""
    folder = folder or models_dir() / "fig3"
    out: dict[str, Any] = {"fk": [], "ppo": [], "star": [], "commands": {}}
    for key, name in (("fk", "fk_sweep.json"), ("ppo", "ppo_sweep.json"), ("star", "star.json")):
        path = folder / name
        if not path.is_file():
            continue
        doc = json.loads(path.read_text())
        out[key] = list(doc.get("points", []))
        out["commands"][key] = "; ".join(doc.get("commands", [doc.get("command", "")]))
    if not any(out[k] for k in ("fk", "ppo")):
        raise FileNotFoundError(f"no Fig. 3 results in {folder} (experiments/fig3/ makes them)")
    return out


def _logit(p: float) -> float:
    p = min(max(p, 1e-4), 1 - 1e-4)
    return math.log(p / (1 - p))


def needed_bytes(points: list[dict[str, Any]]) -> tuple[float, bool] | None:
    """(bytes, extrapolated?) a set-up's actor needs to reach BAR, from its sweep points:
    the smallest measured one over the bar, else where a least-squares line through the
    points (logit(success) against log2(bytes); points between 1% and 99.9% success)
    crosses it. None without two such points or with no rise to follow."""
    pts = sorted(points, key=lambda p: p["bytes_fp32"])
    for p in pts:
        if p["success"] >= BAR:
            return float(p["bytes_fp32"]), False
    fit = [p for p in pts if 0.01 <= p["success"] <= 0.999]
    if len(fit) < 2:
        return None
    x = [math.log2(p["bytes_fp32"]) for p in fit]
    y = [_logit(p["success"]) for p in fit]
    mx, my = sum(x) / len(x), sum(y) / len(y)
    slope = sum((a - mx) * (b - my) for a, b in zip(x, y, strict=True)) / sum(
        (a - mx) ** 2 for a in x
    )
    if slope <= 0:
        return None
    return 2.0 ** (mx + (_logit(BAR) - my) / slope), True


def fig3_rows(res: dict[str, Any]) -> list[dict[str, Any]]:
    """One row per (set-up, trainer): the sweep's points and the needed memory."""
    rows = []
    for trainer in ("fk", "ppo"):
        for setup in SETUP_ORDER:
            pts = [p for p in res[trainer] if p["setup"] == setup]
            if not pts:
                continue
            need = needed_bytes(pts)
            rows.append(
                {
                    "setup": setup,
                    "dof": pts[0]["dof"],
                    "trainer": trainer,
                    "points": sorted(pts, key=lambda p: p["K"]),
                    "needed_bytes": None if need is None else need[0],
                    "extrapolated": None if need is None else need[1],
                }
            )
    return rows


def _fmt_bytes(b: float) -> str:
    for unit, size in (("GB", 1e9), ("MB", 1e6), ("KB", 1e3)):
        if b >= size:
            return f"{b / size:.3g} {unit}"
    return f"{b:.0f} B"


def fig3_table(res: dict[str, Any]) -> list[str]:
    """Markdown lines: every measured point, the needed memory, STAR's answer."""
    lines = [
        f"Whole-task-space actor (4 x K tanh, P = 1), success = within 5 mm after one "
        f"inference; 'needed' = smallest actor reaching {BAR:.2f}.",
        "",
        "| DoF | set-up | trainer | K | bytes (fp32) | success | train s |",
        "|---|---|---|---|---|---|---|",
    ]
    rows = fig3_rows(res)
    for r in rows:
        for p in r["points"]:
            lines.append(
                f"| {r['dof']} | {r['setup']} | {r['trainer']} | {p['K']} | {p['bytes_fp32']} "
                f"| {p['success']:.3f} | {p['train_seconds']:.0f} |"
            )
    lines += ["", "| DoF | set-up | trainer | memory needed for the bar |", "|---|---|---|---|"]
    for r in rows:
        need = r["needed_bytes"]
        what = "no trend to extrapolate" if need is None else _fmt_bytes(need)
        if r["extrapolated"]:
            what += " (extrapolated)"
        lines.append(f"| {r['dof']} | {r['setup']} | {r['trainer']} | {what} |")
    if res["star"]:
        lines += [
            "",
            "STAR (Algorithm 1): the per-actor size and P accepted for each set-up.",
            "",
            "| DoF | set-up | budget | K | actor bytes | P accepted | success | source |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for s in res["star"]:
            lines.append(
                f"| {s['dof']} | {s['setup']} | {s['budget_bytes']} | {s['K']} | "
                f"{s['actor_bytes']} | {s['P'] if s['P'] is not None else 'none'} | "
                f"{s['success']:.3f} | {s['source']} |"
            )
    lines += ["", "Commands:", ""]
    lines += [f"- {k}: `{c}`" for k, c in res["commands"].items() if c]
    return lines


def plot_fig3(res: dict[str, Any], path: str | os.PathLike) -> Path:
    """Left: the measured sweeps, success against actor memory per set-up, the bar
    drawn and named. Right: the memory needed for BAR (log scale) against DoF, per
    trainer (a trainer with no rise to extrapolate named, not silently left out), with
    STAR's actors and the P each was accepted at, and the paper's 1 GB at 8 DoF."""
    from matplotlib.ticker import NullFormatter

    from star.plots import pyplot, save_figure

    fig, (left, ax) = pyplot().subplots(1, 2, figsize=(12, 5.6))
    marks = {"fk": "o-", "ppo": "s--"}
    colour = {s: f"C{k}" for k, s in enumerate(SETUP_ORDER)}
    rows = fig3_rows(res)
    for r in rows:
        pts = r["points"]
        left.plot(
            [p["bytes_fp32"] for p in pts],
            [p["success"] for p in pts],
            marks[r["trainer"]],
            color=colour.get(r["setup"]),
            label=f"{r['dof']} DoF {r['setup']} ({r['trainer'].upper()})",
        )
    left.axhline(BAR, color="grey", lw=0.8, ls=":")
    left.annotate(
        f"bar {BAR:.2f}",
        (0.01, BAR),
        xycoords=("axes fraction", "data"),
        xytext=(0, -10),
        textcoords="offset points",
        fontsize=8,
        color="grey",
    )
    left.set_ylim(-0.02, 1.0)
    left.set_xscale("log")
    left.xaxis.set_minor_formatter(NullFormatter())  # decades only: minor labels collide
    left.set_xlabel("whole-space actor (bytes, fp32)")
    left.set_ylabel("success, 5 mm, one inference")
    left.set_title("measured: one network for the whole task space", fontsize=10)
    left.grid(True, which="both", alpha=0.3)
    left.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2)
    styles = {"fk": ("C0", "FK trainer"), "ppo": ("C1", "PPO (the paper's trainer)")}
    for trainer, (c, label) in styles.items():
        mine = [r for r in rows if r["trainer"] == trainer]
        got = [r for r in mine if r["needed_bytes"]]
        if got:
            ax.plot([r["dof"] for r in got], [r["needed_bytes"] for r in got], "-", color=c)
            for r in got:
                face = "none" if r["extrapolated"] else c
                ax.plot(r["dof"], r["needed_bytes"], "o", color=c, mfc=face)
            ax.plot([], [], "o-", color=c, label=f"{label}, whole space")
        if mine and len(got) < len(mine):
            missing = ", ".join(f"{r['dof']}" for r in mine if not r["needed_bytes"])
            ax.plot(
                [], [], " ", label=f"{label}: not drawn at {missing} DoF (no rise to extrapolate)"
            )
    star = [s for s in res["star"] if s["P"] is not None]
    if star:
        ax.plot(
            [s["dof"] for s in star],
            [s["actor_bytes"] for s in star],
            "s",
            color="C2",
            label="STAR: one actor, at the P Algorithm 1 accepted",
        )
        for s in star:
            ax.annotate(
                f"P={s['P']}",
                (s["dof"], s["actor_bytes"]),
                xytext=(7, -3),
                textcoords="offset points",
                fontsize=7,
                color="C2",
            )
    refused = [s for s in res["star"] if s["P"] is None]
    if refused:
        ax.plot(
            [s["dof"] for s in refused],
            [s["actor_bytes"] for s in refused],
            "s",
            color="C2",
            mfc="none",
            label="STAR: no P reached rho (best tried shown)",
        )
    ax.plot(8, PAPER_8DOF_BYTES, "*", color="C3", ms=14, label="paper: ~1 GB at 8 DoF")
    ax.plot([], [], "o", color="grey", mfc="none", label="hollow: extrapolated")
    ax.set_yscale("log")
    ax.set_xlabel("DoF")
    ax.set_ylabel(f"actor memory for success >= {BAR:.2f} (bytes, fp32)")
    ax.set_xticks([5, 6, 7, 8])
    ax.set_xlim(4.6, 8.5)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=1)
    ax.set_title("Fig. 3: memory a whole-space network needs", fontsize=10)
    fig.subplots_adjust(bottom=0.32, wspace=0.28)
    return save_figure(fig, path)


def run_fig3(out_dir: str | os.PathLike) -> int:
    """star-bench --fig3: print the table, draw out_dir/fig3.png."""
    res = load_results()
    print("\n".join(fig3_table(res)))
    png = plot_fig3(res, Path(out_dir) / "fig3.png")
    print(f"\nwrote {png}")
    return 0
