"""The plots read correctly: what each figure draws, checked on its artists (not pixels).

plot-pool: one entry per kind of actor present, each with its count, none at zero; inner
actors and replaced actors drawn; the fine-tune count read from pool.json. Fig. 9: every
trained row a bar of its own (the design-point pools included), success on its own axes.
The sweep: lines that coincide drawn once, one legend entry per drawn line.
plot-task-space: every sector numbered (every k-th at large P) and a colour key."""

from __future__ import annotations

import json

import numpy as np
import pytest

from star.paths import models_dir
from star.plots import pyplot


def _close(fig) -> None:
    pyplot().close(fig)


def _labels(ax) -> list[str]:
    leg = ax.get_legend()
    return [t.get_text() for t in leg.get_texts()] if leg else []


def _line(ax, start: str):
    """The one line of ax whose label starts with `start`."""
    got = [ln for ln in ax.get_lines() if ln.get_label().startswith(start)]
    assert len(got) == 1, [ln.get_label() for ln in ax.get_lines()]
    return got[0]


# ------------------------------------------------------------------------- plot-pool


def _rec(success: float, **kw) -> dict:
    return {"file": "x.npz", "success_rate": success, "eval_targets": 250, **kw}


def _meta() -> dict:
    turned = {"partition": 0, "joint1_shift_rad": 0.1}
    parts = {
        "0": _rec(0.99, trainer="ppo", ppo_iterations=100, ppo_kinematic_success=0.99),
        "1": _rec(
            0.98,
            start_from=turned,
            ppo_iterations=0,
            kinematic_success_before=0.985,
            kinematic_success_after=0.985,
            fine_tune_below=0.98,
        ),
        "2": _rec(
            0.90,
            start_from=turned,
            ppo_iterations=500,
            kinematic_success_before=0.85,
            kinematic_success_after=0.91,
            fine_tune_below=0.98,
            inner=_rec(0.99, r_xy_max_m=0.35, trainer="fk+ppo"),
        ),
        "3": _rec(
            0.97,
            trainer="fk+ppo",
            joint1_window={"family": "side"},
            # an earlier fine-tuned actor, replaced by this one
            replaced=_rec(0.80, start_from=turned, ppo_iterations=400),
        ),
    }
    return {"P": 4, "rho": 0.98, "transfer": {"rho": 0.99, "seeds": [0]}, "partitions": parts}


def test_pool_figure_tells_each_kind_apart_with_counts_and_no_empty_entry():
    from star.plots import PoolPicture, pool_figure

    fig = pool_figure(_meta(), "t")
    top, low = fig.axes
    labels = _labels(top)
    assert not [t for t in labels if "(0)" in t], labels
    assert any(t.startswith("trained in full (not turned) (1)") for t in labels)
    assert any(t.startswith("turned from a trained sector, no fine-tune (1)") for t in labels)
    assert any(t.startswith("trained in its arm family's joint-1 window (1)") for t in labels)
    tuned = next(t for t in labels if t.startswith("turned, then fine-tuned by PPO (1)"))
    assert "2 sectors fine-tuned in all, 1 of them since replaced" in tuned
    # the inner actor drawn at its partition, apart from the outer one
    inner = _line(top, "inner actor")
    assert list(inner.get_xdata()) == [2] and list(inner.get_ydata()) == [0.99]
    # the replaced actor drawn, hollow, in its own entry
    earlier = _line(top, "earlier actors")
    assert list(earlier.get_ydata()) == [0.8] and earlier.get_markerfacecolor() == "none"
    assert any(t.startswith("rho 0.99") for t in labels)  # the transfer's rho, not the seed's
    # the seed named above the plot, not drawn over its neighbours
    assert [t.get_text() for t in top.texts] == ["seed 0"]
    # below: the fine-tuned sector's start and end, and the gate
    assert list(_line(low, "fine-tuned: the turned start").get_ydata()) == [0.85]
    assert list(_line(low, "fine-tuned: after PPO").get_ydata()) == [0.91]
    assert any(t.startswith("fine-tune below 0.9800") for t in _labels(low))
    assert "near targets included" in top.get_title()
    # a split sector's own actor measured beyond its band: the title says so
    meta = _meta()
    meta["partitions"]["2"]["r_xy_min_m"] = 0.35
    title = pool_figure(meta, "t").axes[0].get_title()
    assert "its targets beyond the inner band" in title and PoolPicture.from_meta(meta).outer_band
    pic = PoolPicture.from_meta(_meta())
    assert pic.tuned_ever == {2, 3} and pic.kinds["tuned"] == [2]
    _close(fig)
    fig = pool_figure(_meta(), "t", sectors=(3, 3))  # no fine-tuned actor stored there
    assert "fine-tuned earlier, since replaced: 1 sector(s)" in _labels(fig.axes[0])
    _close(fig)


def test_pool_figure_zooms_to_a_range_and_refuses_a_bad_one():
    from star.plots import pool_figure

    fig = pool_figure(_meta(), "t", sectors=(2, 3))
    top, low = fig.axes
    data = [ln for ln in top.get_lines() if not ln.get_label().startswith(("_", "rho"))]
    xs = {x for ln in data for x in ln.get_xdata()}
    assert xs == {2, 3} and not top.texts  # seed 0 lies outside
    assert low.get_xlim()[0] > 1 and low.get_xlim()[1] < 4
    _close(fig)
    with pytest.raises(ValueError, match="0 <= LO <= HI < P = 4"):
        pool_figure(_meta(), "t", sectors=(3, 4))


def test_shipped_pools_fine_tune_counts_are_what_the_readme_says():
    """pool.json is the record: the DRV90L pool stores 18 fine-tuned actors out of the 30
    sectors fine-tuned in its transfer (12 were replaced by the side-family retrains); the
    Panda pool none. README and docs/training.md say the same."""
    from star.plots import PoolPicture

    drv = json.loads((models_dir() / "pools/drv90l-8KiB-fp32-ppo-P512/pool.json").read_text())
    pic = PoolPicture.from_meta(drv)
    assert len(pic.kinds["tuned"]) == 18 and len(pic.tuned_ever) == 30
    assert len(pic.inner) == 16
    assert pic.tuned_ever - set(pic.kinds["tuned"]) <= set(pic.kinds["family"])
    panda = json.loads((models_dir() / "pools/panda-32KiB-fp32-ppo-P128/pool.json").read_text())
    pic = PoolPicture.from_meta(panda)
    assert not pic.kinds["tuned"] and not pic.tuned_ever and len(pic.kinds["turned"]) == 126
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    assert "30 fine-tuned (18 of them still stored" in readme


# ------------------------------------------------------------------------- Fig. 9


def _fig9_rows() -> list[dict]:
    def row(size, prec, P, total, success, source, **kw):
        return dict(
            size_bytes=size,
            precision=prec,
            P=P,
            total_bytes=total,
            success=success,
            source=source,
            **kw,
        )

    return [
        row(65536, "fp32", None, None, None, "not trained"),
        row(32768, "fp32", 8, 8 * 32476, 0.987, "search record, partition 0 (x/search.json)"),
        row(32768, "fp32", 128, 128 * 32476, 0.98, "panda-P128 (complete; 100 runtime tasks)"),
        row(32768, "fp32", 8, 8 * 32476, 0.98, "panda-search (1/8 trained; 100 runtime tasks)"),
        row(
            16384,
            "int16",
            512,
            528 * 16238,
            0.99,
            "drv-P512 (complete; 100 runtime tasks, quantised from fp32)",
            actor_bytes=16238,
        ),
    ]


def test_fig9_draws_every_trained_row_design_points_included():
    from star.paper.figures import fig9_figure

    rows = _fig9_rows()
    fig = fig9_figure(rows, "t")
    bars_ax, success_ax = fig.axes
    bars = [p for p in bars_ax.patches if (p.get_gid() or "").startswith("fig9-bar")]
    assert len(bars) == 4  # the four trained rows, the search record beside the pool
    gids = " | ".join(p.get_gid() for p in bars)
    for r in rows[1:]:
        assert r["source"] in gids
    assert "P=128" in gids and "P=512" in gids  # the complete pools, design points among them
    labels = [t.get_text() for t in bars_ax.texts]
    assert "P=512\n+16 inner" in labels and labels.count("P=8") == 2
    # success on axes of its own: no dot can sit over a P label
    assert not success_ax.texts or all(t.get_text()[0] in "01" for t in success_ax.texts)
    dots = [
        ln.get_gid() for ln in success_ax.get_lines() if (ln.get_gid() or "").startswith("fig9-s")
    ]
    assert [g.replace("fig9-success", "fig9-bar") for g in dots] == [p.get_gid() for p in bars]
    assert any("nothing trained at 64 KiB" in t.get_text() for t in fig.texts)
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    assert not [t for t in legend if "(0)" in t]
    _close(fig)


# ------------------------------------------------------------------------- the sweep


def _sweep_rows() -> list[dict]:
    rows = []
    for spi in (100.0, 25.0, 12.5, 2.5):
        for mac in (0.1, 1.0, 10.0):
            fit = 1.6 + mac * 10 / spi
            rows.append(
                {
                    "spi_ns": spi,
                    "mac_ns": mac,
                    "time_ratio": 948.0 + 0.01 * mac,  # the same line at every MAC
                    "energy_ratio": 947.9,
                    "time_ratio_fit": fit,
                    "energy_ratio_fit": 2.13,
                    "time_ratio_fit_cold": fit,  # identical to the warm one
                    "energy_ratio_fit_cold": 2.13,
                }
            )
    return rows


def test_sweep_draws_coinciding_series_once_and_names_them_all():
    from star.paper.figures import sweep_figure, sweep_lines

    rows = _sweep_rows()
    time, energy = sweep_lines(rows, "time_ratio"), sweep_lines(rows, "energy_ratio")
    assert len(time) == 4 and len(energy) == 2  # of 9 series each
    assert "any MAC latency" in time[0]["label"] and " = " in time[1]["label"]
    fig = sweep_figure(rows, "t")
    for ax, lines in zip(fig.axes, (time, energy), strict=True):
        drawn = [ln for ln in ax.get_lines() if not ln.get_label().startswith("_")]
        assert len(drawn) == len(lines) == len(_labels(ax))
        ys = [np.asarray(ln.get_ydata(), float) for ln in drawn]
        for i in range(len(ys)):  # no line hidden under another
            for j in range(i):
                assert not np.allclose(ys[i], ys[j], rtol=0.01)
    _close(fig)


# ------------------------------------------------------------------------- task space


@pytest.mark.parametrize("P, step", [(32, 1), (512, 16)])
def test_task_space_numbers_every_sector_and_has_a_colour_key(P, step):
    from star.kinematics.robots import load_robot
    from star.plots import labelled_sectors, task_space_figure

    fig = task_space_figure(load_robot("panda", floor=0.0), P, n=500)
    top = fig.axes[1]
    numbers = sorted(
        int(t.get_text()) for t in top.texts if (t.get_gid() or "").startswith("sector-")
    )
    assert numbers == list(range(0, P, step)) == labelled_sectors(P)
    key = fig.axes[2]  # the colour bar
    assert "sector" in key.get_ylabel()
    assert len(fig.axes) == 3
    _close(fig)


def test_plot_pool_sectors_option(tmp_path, capsys):
    from conftest import new_pool
    from star.cli import main
    from star.kinematics.robots import load_robot

    pool = new_pool(tmp_path / "mine", load_robot("drv90l"), P=4, K=4, partitions=(0, 1, 2, 3))
    out = tmp_path / "pool.png"
    args = ["plot-pool", "--pool", str(pool.path), "-o", str(out)]
    assert main([*args, "--sectors", "1", "2"]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    capsys.readouterr()
    out.unlink()
    assert main([*args, "--sectors", "2", "9"]) == 2
    assert "0 <= LO <= HI < P = 4" in capsys.readouterr().err and not out.exists()
