"""star.paper.fig3: the needed-memory rule, and star-bench --fig3 on the shipped results."""

from __future__ import annotations

import math

import pytest

from star.paper.bench import main as bench_main
from star.paper.fig3 import BAR, SETUP_ORDER, load_results, needed_bytes


def _pt(K: int, b: int, s: float) -> dict:
    return {"K": K, "bytes_fp32": b, "success": s}


def test_needed_bytes_takes_the_smallest_actor_over_the_bar():
    pts = [_pt(64, 4000, 0.90), _pt(128, 16000, 0.96), _pt(256, 64000, 0.99)]
    assert needed_bytes(pts) == (16000.0, False)


def test_needed_bytes_extrapolates_a_least_squares_line_on_a_logit_scale():
    pts = [_pt(64, 1000, 0.5), _pt(128, 4000, 0.75)]  # logit 0 -> log 3 over 2 octaves
    b, extrapolated = needed_bytes(pts)
    logit = math.log(BAR / (1 - BAR))
    assert extrapolated and b == pytest.approx(1000 * 2 ** (logit * 2 / math.log(3)))
    # three points on one line give that line; one off it moves the fit, not the rule
    assert needed_bytes([*pts, _pt(256, 16000, 0.9)])[0] == pytest.approx(b)
    assert needed_bytes([*pts, _pt(256, 16000, 0.8)])[0] > b  # a flatter rise needs more
    assert needed_bytes([_pt(64, 1000, 0.6), _pt(128, 4000, 0.55)]) is None  # no rise
    assert needed_bytes([_pt(64, 1000, 0.6)]) is None
    assert needed_bytes([_pt(64, 1000, 0.001), _pt(128, 4000, 0.6)]) is None  # one point


def test_star_bench_fig3_prints_the_table_and_draws_the_plot(tmp_path, capsys):
    res = load_results()
    assert {p["setup"] for p in res["fk"]} == set(SETUP_ORDER)
    assert bench_main(["--fig3", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    for setup in SETUP_ORDER:
        assert f"| {setup} | fk |" in out
    assert "STAR (Algorithm 1)" in out and "Commands:" in out
    png = tmp_path / "fig3.png"
    assert png.is_file() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
