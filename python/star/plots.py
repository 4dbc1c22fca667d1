"""Figures people would rather look at than read. matplotlib, Agg backend, PNG out.

The task space and a pool's training here; the paper's Fig. 7 / 8 / 9 in
star.paper.figures. Each figure is built by a ``*_figure`` function (returns the
matplotlib Figure, which the tests read) and written by a ``plot_*`` one."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from matplotlib.figure import Figure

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


# --------------------------------------------------------------------------- task space


def sector_colours(P: int) -> np.ndarray:
    """(P, 4) RGBA: one hue per sector round the circle (no colour repeats), every other
    sector darker so that neighbours still contrast."""
    colours = pyplot().get_cmap("hsv")(np.arange(P) / P)
    colours[:, :3] *= np.where(np.arange(P) % 2 == 0, 1.0, 0.6)[:, None]
    return colours


def labelled_sectors(P: int) -> list[int]:
    """The sectors whose number is written at the rim: every one up to P = 64, else every
    (P // 32)-th (32 numbers fit round the circle)."""
    return list(range(0, P, 1 if P <= 64 else P // 32))


def task_space_figure(robot: Robot, P: int, n: int = 20_000, seed: int = 0) -> Figure:
    """Reachable end-effector samples coloured by azimuth partition (paper Fig. 5).

    Samples are FK of joint configurations drawn uniformly inside the limits. Left: 3-D
    view; right: top view (x-y) with the sector boundaries, the sector numbers at the
    rim, the direction they grow in, and a colour key (sector number against colour).
    """
    from matplotlib.colors import BoundaryNorm, ListedColormap

    from star.kinematics.task_space import TWO_PI, fit_task_space, partition_of

    if n < 1:
        raise ValueError(f"number of samples must be >= 1, got {n}")
    rng = np.random.default_rng(seed)
    xyz, _ = robot.sample_reachable(n, rng)  # above the floor, if the robot has one
    part = np.asarray(partition_of(xyz, P))
    bounds = fit_task_space(robot)
    plt = pyplot()
    fig = plt.figure(figsize=(14, 6.2))
    table = sector_colours(P)
    colours = table[part]
    floor = (
        "no floor: the samples below z = 0 are kept"
        if robot.floor_z is None
        else f"samples at or above the floor z = {robot.floor_z:.3g} m"
    )
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax3.scatter(xyz[:, 0], xyz[:, 1], xyz[:, 2], c=colours, s=1, alpha=0.5)
    for set_label, name in ((ax3.set_xlabel, "x"), (ax3.set_ylabel, "y"), (ax3.set_zlabel, "z")):
        set_label(f"{name} (m)", labelpad=10)
    ax3.tick_params(labelsize=7)
    ax3.set_box_aspect((1, 1, 0.9), zoom=0.85)
    ax3.set_title(f"{robot.name}: {len(xyz)} reachable samples, P = {P}\n({floor})", fontsize=10)
    ax = fig.add_subplot(1, 2, 2)
    ax.scatter(xyz[:, 0], xyz[:, 1], c=colours, s=1, alpha=0.5)
    # The sphere's r_max is a 3-D radius; seen from above the points end at the arm's
    # horizontal reach, so the circle and sector lines are drawn there.
    h = float(np.max(np.hypot(xyz[:, 0], xyz[:, 1]))) or 1.0
    # At most 64 boundary lines: beyond that they merge into a grey disc.
    for k in range(0, P, max(1, P // 64)):  # (the title says how many)
        phi = k * TWO_PI / P  # phi = atan2(x, y): x = r sin(phi), y = r cos(phi)
        ax.plot([0, h * np.sin(phi)], [0, h * np.cos(phi)], color="k", lw=0.4, alpha=0.6)
    circle = np.linspace(0, TWO_PI, 256)
    ax.plot(h * np.sin(circle), h * np.cos(circle), "k--", lw=0.6)
    # Each labelled sector's number just outside the rim, at its middle.
    for k in labelled_sectors(P):
        mid = (k + 0.5) * TWO_PI / P
        ax.text(
            1.07 * h * np.sin(mid),
            1.07 * h * np.cos(mid),
            str(k),
            ha="center",
            va="center",
            fontsize=7 if P <= 32 else 6,
            gid=f"sector-{k}",
        )
    # Which way the numbers grow: clockwise seen from above, from +y towards +x.
    arc = np.linspace(0.15, 0.9, 32)
    ax.plot(1.2 * h * np.sin(arc), 1.2 * h * np.cos(arc), color="k", lw=0.8)
    ax.annotate(
        "",
        xy=(1.2 * h * np.sin(arc[-1]), 1.2 * h * np.cos(arc[-1])),
        xytext=(1.2 * h * np.sin(arc[-3]), 1.2 * h * np.cos(arc[-3])),
        arrowprops={"arrowstyle": "->", "color": "k", "lw": 0.8},
    )
    ax.text(
        1.27 * h * np.sin(0.5),
        1.27 * h * np.cos(0.5),
        "sector number grows",
        fontsize=7,
        rotation=-np.degrees(0.5),
        ha="center",
        va="center",
    )
    ax.set_xlim(-1.35 * h, 1.35 * h)
    ax.set_ylim(-1.35 * h, 1.35 * h)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    step = max(1, P // 64)
    lines = "a line between sectors" if step == 1 else f"a line every {step} sectors"
    ax.set_title(
        f"top view: sector 0 starts at +y, numbers grow clockwise ({lines})\n"
        f"horizontal reach {h:.2f} m (sphere r_max {bounds.r_max:.2f} m)",
        fontsize=10,
    )
    # The colour key: each sector's colour against its number.
    norm = BoundaryNorm(np.arange(P + 1) - 0.5, P)
    key = plt.cm.ScalarMappable(norm=norm, cmap=ListedColormap(table))
    bar = fig.colorbar(key, ax=ax, fraction=0.04, pad=0.02)
    bar.set_ticks(labelled_sectors(P) if P <= 32 else list(range(0, P, max(1, P // 16))))
    bar.ax.tick_params(labelsize=7)
    bar.set_label("sector (partition) number: the colour of its samples")
    fig.subplots_adjust(wspace=0.15)
    return fig


def plot_task_space(
    robot: Robot, P: int, path: str | os.PathLike, n: int = 20_000, seed: int = 0
) -> Path:
    """task_space_figure written to path (PNG)."""
    from star.files import check_output_file

    check_output_file(path, "figure")  # before the work, not after it
    return save_figure(task_space_figure(robot, P, n, seed), path)


# --------------------------------------------------------------------------- a pool


#: how a stored actor was made -> (legend text, colour, marker), in legend order
POOL_KINDS: dict[str, tuple[str, str, str]] = {
    "full": ("trained in full (not turned)", "tab:red", "o"),
    "family": ("trained in its arm family's joint-1 window", "tab:purple", "o"),
    "turned": ("turned from a trained sector, no fine-tune", "k", "o"),
    "tuned": ("turned, then fine-tuned by PPO", "tab:green", "o"),
}


def actor_kind(rec: dict[str, Any]) -> str:
    """A POOL_KINDS key for one partition record of pool.json."""
    if "start_from" in rec:
        return "tuned" if rec.get("ppo_iterations", 0) > 0 else "turned"
    return "family" if "joint1_window" in rec else "full"


def _kinematic(rec: dict[str, Any]) -> float | None:
    """The record's training-time kinematic check (after any fine-tune)."""
    for key in ("kinematic_success_after", "ppo_kinematic_success", "fk_kinematic_success"):
        if rec.get(key) is not None:
            return float(rec[key])
    return None


@dataclass
class PoolPicture:
    """What plot_pool_training draws, read from pool.json's metadata."""

    P: int
    lo: int  # the sectors drawn: lo..hi
    hi: int
    rho: float | None
    kinds: dict[str, list[int]]  # POOL_KINDS key -> partitions stored now
    success: dict[int, float]  # partition -> stored physics success
    inner: dict[int, float]  # partition -> its inner actor's physics success
    inner_radius: dict[int, float]  # partition -> the inner actor's r_xy_max_m
    earlier: list[tuple[int, float]]  # (partition, physics success) of replaced or beaten actors
    tuned_ever: set[int]  # partitions whose stored, replaced or beaten actor was fine-tuned
    kin_before: dict[int, float]  # turned partitions: the turned start's kinematic check
    kin_after: dict[int, float]  # partitions: the training-time kinematic check
    fine_tune_below: float | None
    seeds: list[int]  # the sectors the transfer turned from
    eval_targets: list[int] = field(default_factory=list)
    # the split sectors' own actors were measured beyond their inner band (r_xy_min_m),
    # not over their whole sector (pools trained before 2026-12-18)
    outer_band: bool = False

    @classmethod
    def from_meta(cls, meta: dict[str, Any], sectors: tuple[int, int] | None = None) -> PoolPicture:
        """sectors: (lo, hi), only those partitions (both included); None: all."""
        parts = meta["partitions"]
        P = int(meta["P"])
        lo, hi = (0, P - 1) if sectors is None else (int(sectors[0]), int(sectors[1]))
        if not 0 <= lo <= hi < P:
            raise ValueError(f"sectors must be LO HI with 0 <= LO <= HI < P = {P}, got {lo} {hi}")
        idx = sorted(i for i in (int(k) for k in parts) if lo <= i <= hi)
        kinds: dict[str, list[int]] = {k: [] for k in POOL_KINDS}
        success, inner, radius, kin_b, kin_a = {}, {}, {}, {}, {}
        earlier: list[tuple[int, float]] = []
        tuned_ever: set[int] = set()
        gates, targets = set(), set()
        outer_band = False
        for i in idx:
            rec = parts[str(i)]
            outer_band |= "inner" in rec and rec.get("r_xy_min_m") is not None
            kinds[actor_kind(rec)].append(i)
            if rec.get("success_rate") is not None:
                success[i] = float(rec["success_rate"])
            if rec.get("eval_targets"):
                targets.add(int(rec["eval_targets"]))
            if "inner" in rec and rec["inner"].get("success_rate") is not None:
                inner[i] = float(rec["inner"]["success_rate"])
                radius[i] = float(rec["inner"].get("r_xy_max_m", np.nan))
            old = ([rec["replaced"]] if "replaced" in rec else []) + list(rec.get("retrained", []))
            earlier += [(i, float(o["success_rate"])) for o in old if "success_rate" in o]
            if any(actor_kind(r) == "tuned" for r in [rec, *old]):
                tuned_ever.add(i)
            if "start_from" in rec and rec.get("kinematic_success_before") is not None:
                kin_b[i] = float(rec["kinematic_success_before"])
            if (k := _kinematic(rec)) is not None:
                kin_a[i] = k
            if rec.get("fine_tune_below") is not None:
                gates.add(float(rec["fine_tune_below"]))
        transfer = meta.get("transfer") or {}
        rho = transfer.get("rho", meta.get("rho"))
        return cls(
            P=P,
            lo=lo,
            hi=hi,
            rho=None if rho is None else float(rho),
            kinds=kinds,
            success=success,
            inner=inner,
            inner_radius=radius,
            earlier=earlier,
            tuned_ever=tuned_ever,
            kin_before=kin_b,
            kin_after=kin_a,
            fine_tune_below=max(gates) if gates else None,
            seeds=[int(s) for s in transfer.get("seeds", []) if lo <= int(s) <= hi],
            eval_targets=sorted(targets),
            outer_band=outer_band,
        )

    def label(self, kind: str) -> str:
        """The legend text of a kind, with its count (and, for fine-tunes, the earlier
        ones whose actors were since replaced)."""
        n = len(self.kinds[kind])
        text = f"{POOL_KINDS[kind][0]} ({n})"
        if kind == "tuned":
            gone = len(self.tuned_ever - set(self.kinds["tuned"]))
            if gone:
                text += (
                    f";\n  {len(self.tuned_ever)} sectors fine-tuned in all, {gone} of them "
                    "since replaced"
                )
        return text


def pool_figure(meta: dict[str, Any], title: str, sectors: tuple[int, int] | None = None) -> Figure:
    """Per partition of a pool (pool.json's metadata). Top: the pool as stored now, each
    actor's own physics check, coloured by how it was made, its inner actor beside it,
    the actors it replaced in grey. Bottom: the training-time kinematic checks, a
    fine-tuned sector's start and end joined. Legend entries only for what is there,
    each with its count; the transfer's seeds marked above the plot. sectors: (lo, hi)
    to draw only those partitions (a zoom), None for all."""
    pic = PoolPicture.from_meta(meta, sectors)
    dense = pic.hi - pic.lo > 200  # smaller markers where the sectors crowd
    plt = pyplot()
    fig, (top, low) = plt.subplots(
        2, 1, figsize=(12, 7), sharex=True, gridspec_kw={"height_ratios": [3, 2]}
    )
    if pic.earlier:
        xs, ys = zip(*sorted(set(pic.earlier)), strict=True)  # a repeat drawn once
        top.plot(
            xs,
            ys,
            "o",
            ms=4,
            mfc="none",
            mec="0.65",
            mew=0.6,
            ls="none",
            zorder=1,
            label=f"earlier actors, replaced or beaten ({len(pic.earlier)} in "
            f"{len(set(xs))} sectors)",
        )
    for kind, (_, colour, marker) in POOL_KINDS.items():
        sel = [i for i in pic.kinds[kind] if i in pic.success]
        if sel:
            top.plot(
                sel,
                [pic.success[i] for i in sel],
                marker,
                ms=2.5 if dense else 4,
                color=colour,
                ls="none",
                zorder=3,
                label=pic.label(kind),
            )
    if pic.tuned_ever and not pic.kinds["tuned"]:  # every fine-tuned actor since replaced
        top.plot(
            [],
            [],
            " ",
            label=f"fine-tuned earlier, since replaced: {len(pic.tuned_ever)} sector(s)",
        )
    if pic.inner:
        sel = sorted(pic.inner)
        r = sorted({round(v, 3) for v in pic.inner_radius.values()})
        top.plot(
            sel,
            [pic.inner[i] for i in sel],
            "v",
            ms=4,
            color="tab:orange",
            ls="none",
            zorder=4,
            label=f"inner actor: the sector's targets within {', '.join(map(str, r))} m of "
            f"the z axis ({len(sel)})",
        )
    if pic.rho is not None:
        top.axhline(pic.rho, color="r", lw=0.7, ls="--", label=f"rho {pic.rho:g} (the bar)")
    for s in pic.seeds:
        top.annotate(
            f"seed {s}",
            (s, 1.0),
            xycoords=("data", "axes fraction"),
            xytext=(0, 8),
            textcoords="offset points",
            ha="center",
            fontsize=7,
            color="tab:red",
            arrowprops={"arrowstyle": "-|>", "color": "tab:red", "lw": 0.8},
        )
    n_t = pic.eval_targets
    tasks = "" if not n_t else f", {n_t[0]}" + (f"-{n_t[-1]}" if len(n_t) > 1 else "") + " tasks"
    top.set_ylabel("success within tau")
    top.set_title(
        f"{title}\nnow: each stored actor's own check (MuJoCo physics{tasks} each"
        + (
            (
                "; an outer actor's: its targets beyond the inner band)"
                if pic.outer_band
                else "; an outer actor's covers its whole sector, near targets included)"
            )
            if pic.inner
            else ")"
        ),
        fontsize=9,
        pad=22,
    )
    shown = list(pic.success.values()) + list(pic.inner.values()) + [y for _, y in pic.earlier]
    lo = min([*shown, 1.0])
    top.set_ylim(max(0.0, min(lo, 0.97) - 0.01), 1.004)
    top.grid(alpha=0.3)
    top.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)

    # Bottom: the training-time kinematic checks.
    for kind, (_, colour, _) in POOL_KINDS.items():
        sel = [i for i in pic.kinds[kind] if i in pic.kin_after]
        if not sel:
            continue
        if kind == "tuned":
            for i in sel:
                if i in pic.kin_before:
                    low.plot([i, i], [pic.kin_before[i], pic.kin_after[i]], color=colour, lw=0.6)
            start = [i for i in sel if i in pic.kin_before]
            low.plot(  # a ring round the end's dot: a fine-tune that gained nothing shows
                start,
                [pic.kin_before[i] for i in start],
                "o",
                ms=5.5,
                mew=0.7,
                mfc="none",
                color=colour,
                ls="none",
                label="fine-tuned: the turned start",
            )
        low.plot(
            sel,
            [pic.kin_after[i] for i in sel],
            "o",
            ms=2.5 if dense else 4,
            color=colour,
            ls="none",
            label="fine-tuned: after PPO" if kind == "tuned" else POOL_KINDS[kind][0],
        )
    if pic.fine_tune_below is not None:
        low.axhline(
            pic.fine_tune_below,
            color="tab:green",
            lw=0.7,
            ls=":",
            label=f"fine-tune below {pic.fine_tune_below:.4f}"
            + ("" if pic.kinds["tuned"] else " (none needed one)"),
        )
    low.set_title(
        "at training: the kinematic check (held-out targets, the servo assumed to reach "
        "the command)",
        fontsize=9,
    )
    kin = list(pic.kin_after.values()) + list(pic.kin_before.values())
    if kin:
        low.set_ylim(max(0.0, min(min(kin), 0.97) - 0.01), 1.004)
    low.set_ylabel("kinematic success")
    some = "" if (pic.lo, pic.hi) == (0, pic.P - 1) else f"; sectors {pic.lo}-{pic.hi} drawn"
    low.set_xlabel(f"partition (azimuth sector of {pic.P}{some})")
    margin = 0.5 + 0.01 * (pic.hi - pic.lo)  # the first and last sectors clear of the frame
    low.set_xlim(pic.lo - margin, pic.hi + margin)
    low.grid(alpha=0.3)
    if low.get_legend_handles_labels()[0]:
        low.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    fig.subplots_adjust(hspace=0.3)
    return fig


def plot_pool_training(
    meta: dict, path: str | os.PathLike, title: str, sectors: tuple[int, int] | None = None
) -> Path:
    """pool_figure written to path (PNG)."""
    from star.files import check_output_file

    check_output_file(path, "figure")
    fig = pool_figure(meta, title, sectors)  # a bad range refused before the file is touched
    return save_figure(fig, path)
