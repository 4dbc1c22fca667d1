"""star-bench --quick smoke run on a tiny partial pool and tiny baselines."""

import csv
import json

import numpy as np
import pytest

from star.hardware.sizing import layer_sizes
from star.kinematics.robots import load_robot
from star.paper import bench
from star.paper.baselines import save_network
from star.pool import WeightPool


def _layers(dof, K, seed, scale=0.1):
    rng = np.random.default_rng(seed)
    return [
        (scale * rng.standard_normal((o, i)).astype(np.float32), np.zeros(o, np.float32))
        for i, o in layer_sizes(dof, K)
    ]


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("bench")
    robot = load_robot("drv90l")
    pool = WeightPool.create(
        tmp / "pool",
        robot=robot,
        P=8,
        K=6,
        precision="fp32",
        budget_bytes=8192,
        trainer="test",
        train_config={},
        seed=0,
        command="test-fixture",
        task_space={},
    )
    for i in (0, 3):
        pool.write_partition(i, _layers(robot.dof, 6, i), success_rate=0.0)
    recs = [
        {
            "robot": "drv90l",
            "budget_bytes": 8192,
            "precision": "fp32",
            "K": 22,
            "P": P,
            "success": s,
            "accepted": ok,
        }
        for P, s, ok in ((8, 0.5, False), (32, 0.99, True), (16, 0.985, True))
    ]
    # a search at the size the fixture pool's actor lands on (4 KiB)
    recs.append(dict(recs[0], budget_bytes=4096, P=64, success=0.99, accepted=True))
    (tmp / "pool" / "search.json").write_text(json.dumps({"records": recs}))
    bl = tmp / "baselines"
    for kind, mapping, step in (
        ("memrich", "relative", 0.1),
        ("rel-p0of32", "relative", 0.1),
        ("abs-p0of32", "absolute", None),
    ):
        save_network(
            bl / f"drv90l-{kind}",
            _layers(robot.dof, 8, 1, 0.01),
            {
                "mapping": mapping,
                "K": 8,
                "max_step": step,
                "command": "fixture",
                "seconds": 0.0,
                "model_sha256": robot.model_sha256,
            },
        )
    from star.paper.baselines import heuristic_width

    for P in (8, 128):  # the heuristic's partition-0 networks (P = 512 turns P = 128's)
        K = heuristic_width(robot, P)
        save_network(
            bl / f"drv90l-heuristic-P{P}",
            _layers(robot.dof, K, P, 0.01),
            {"mapping": "relative", "K": K, "max_step": 0.1, "partitions": P, "command": "f"},
        )
    out = tmp / "out"
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = bench.main(
            [
                "--quick",
                "--robot",
                "drv90l",
                "--pool",
                str(tmp / "pool"),
                "--baselines",
                str(bl),
                "--out",
                str(out),
            ]
        )
    (out / "stdout.txt").write_text(buf.getvalue())
    return rc, out


def test_quick_bench_writes_tables_and_plots(setup, capsys):
    rc, out = setup
    assert rc == 0
    md = (out / "results.md").read_text()
    for head in ("Fig. 7 (fp32)", "Fig. 8", "Fig. 9", "Numerical IK", "Headline, all robots"):
        assert head in md
    assert "PARTIAL: 2 of 8 partitions trained" in md
    assert "hardware spec" in md
    for f in (
        "drv90l_fig7_fp32.csv",
        "drv90l_fig8.csv",
        "drv90l_fig9.csv",
        "drv90l_ik.csv",
        "drv90l_sweep.csv",
        "drv90l_fig7_fp32.png",
        "drv90l_fig8.png",
        "drv90l_fig9.png",
    ):
        assert (out / f).is_file(), f


def test_quick_bench_accounting_is_consistent(setup):
    _, out = setup
    rows = {r["method"]: r for r in csv.DictReader(open(out / "drv90l_fig7_fp32.csv"))}
    star, mem = rows["STAR"], rows["Memory-rich"]
    # STAR: a 6-wide actor fits the SRAM: at most one load per task (3 tasks).
    assert 1 <= int(star["loads"]) <= 3
    # Memory-rich: 1 MiB does not fit: one streamed load per inference.
    assert int(mem["loads"]) == int(mem["inferences"])
    assert float(mem["MB_loaded"]) == pytest.approx(
        int(mem["inferences"]) * int(mem["net_bytes"]) / 1e6
    )
    assert int(mem["net_bytes"]) <= 1024 * 1024 and int(mem["net_bytes"]) > 1000 * 1000
    h8, h512 = rows["Heuristic P=8"], rows["Heuristic P=512"]
    # P=8: 128 KiB networks do not fit the 16 KiB SRAM either: streamed per inference.
    assert int(h8["loads"]) == int(h8["inferences"])
    # P=512: 8 KiB networks fit: loaded on entering a partition, kept while inside.
    assert 1 <= int(h512["loads"]) <= int(h512["inferences"])
    # each P runs its own networks: the P = 8 one, and P = 128's turned for P = 512
    assert (h8["trained_at_P"], h512["trained_at_P"]) == ("8", "128")
    assert int(h8["net_bytes"]) > 100_000 and int(h512["net_bytes"]) <= 8192
    assert float(mem["time_vs_STAR"]) > 1


def test_star_loads_at_most_once_per_task_at_any_P(setup):
    _, out = setup
    rows = {r["method"]: r for r in csv.DictReader(open(out / "drv90l_fig7_fp32.csv"))}
    acc = rows["STAR P=512 (accounting)"]
    assert int(acc["inferences"]) == int(rows["STAR"]["inferences"])
    assert 1 <= int(acc["loads"]) <= 3  # 3 tasks, one target partition each


def test_fig9_uses_search_records(setup):
    _, out = setup
    rows = {
        (r["size_bytes"], r["precision"]): r for r in csv.DictReader(open(out / "drv90l_fig9.csv"))
    }
    r = rows[("8192", "fp32")]
    assert r["P"] == "16" and float(r["success"]) == 0.985  # smallest accepted P
    assert int(r["total_bytes"]) == 16 * 7856  # 16 actors of K = 22 (8 KiB budget)
    assert rows[("1048576", "fp32")]["source"] == "not trained"
    # where a pool lands on a searched size, both rows are kept
    at4k = [r for r in csv.DictReader(open(out / "drv90l_fig9.csv")) if r["size_bytes"] == "4096"]
    at4k = [r for r in at4k if r["precision"] == "fp32"]
    assert {r["P"] for r in at4k} == {"64", "8"}, at4k
    assert any(r["source"].startswith("search record") for r in at4k)


def test_cold_sram_row_reloads_every_task(setup):
    _, out = setup
    rows = {r["method"]: r for r in csv.DictReader(open(out / "drv90l_fig7_fp32.csv"))}
    warm, cold = rows["STAR"], rows["STAR (cold SRAM per task)"]
    assert int(cold["loads"]) == 3  # every task (each needs inferences) loads its actor
    assert int(cold["loads"]) >= int(warm["loads"])
    assert cold["inferences"] == warm["inferences"]


def test_fig9_plot_draws_the_least_storage_per_size():
    from star.paper.figures import fig9_curve

    rows = [
        dict(size_bytes=32768, precision="fp32", P=128, total_bytes=128 * 32476, success=0.99),
        dict(size_bytes=32768, precision="fp32", P=8, total_bytes=8 * 32476, success=0.98),
        dict(size_bytes=32768, precision="fp32", P=8, total_bytes=8 * 32476, success=0.99),
        dict(size_bytes=65536, precision="fp32", P=None, total_bytes=None, success=None),
        dict(size_bytes=16384, precision="int16", P=8, total_bytes=8 * 16238, success=0.97),
    ]
    got = {(r["size_bytes"], r["P"], r["success"]) for r in fig9_curve(rows, "fp32")}
    assert got == {(32768, 8, 0.99)}
    assert [r["P"] for r in fig9_curve(rows, "int16")] == [8]


def test_memory_rich_slot_prefers_the_ppo_trained_network(tmp_path):
    robot = load_robot("drv90l")
    meta = {"mapping": "relative", "max_step": 0.25, "command": "fixture", "seconds": 0.0}
    save_network(tmp_path / "drv90l-memrich", _layers(robot.dof, 8, 1), meta | {"K": 8})
    inp = bench.load_inputs("drv90l", [], str(tmp_path))
    assert inp.baselines["memrich"][1]["kind"] == "memrich"  # the FK one while it is alone
    save_network(tmp_path / "drv90l-memrich-ppo", _layers(robot.dof, 12, 2), meta | {"K": 12})
    inp = bench.load_inputs("drv90l", [], str(tmp_path))
    layers, got = inp.baselines["memrich"]
    assert (got["kind"], got["K"], layers[0][0].shape[0]) == ("memrich-ppo", 12, 12)
    # star-bench --relative-trainer fk
    fk = bench.load_inputs("drv90l", [], str(tmp_path), relative="fk")
    assert fk.baselines["memrich"][1]["kind"] == "memrich"
    assert any("drv90l-abs-p0of32 not found" in n for n in inp.notes)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--spec", "no-such-spec"], "unknown hardware spec 'no-such-spec'"),
        (["--robot", "nosuch"], "unknown robot 'nosuch'"),
    ],
)
def test_bench_bad_input_is_one_line(tmp_path, capsys, args, message):
    from star.paper.bench import main as bench_main

    assert bench_main([*args, "--quick", "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and "Traceback" not in err


def test_stdout_is_a_compact_report_that_fits_120_columns(setup):
    _, out = setup
    text = (out / "stdout.txt").read_text()
    lines = text.splitlines()
    assert lines[1].startswith("SMOKE RUN (--quick)")
    assert max(len(line) for line in lines) <= 120
    # the headline comes before any table, provenance after all of them
    assert text.index("Headline, Memory-rich / STAR") < text.index("Fig. 7 (fp32)")
    assert text.index("Fig. 9") < text.index("Provenance") < text.index("baseline `memrich`")
    fig7 = text.split("Fig. 7 (fp32)", 1)[1].splitlines()[1]
    assert len(fig7.split()) <= 10  # the compact columns; results.md has all of them
    assert "compute_uj" in (out / "results.md").read_text()


def test_quick_bench_ik_table_has_each_solver_with_and_without_restarts(setup):
    _, out = setup
    rows = {r["method"]: r for r in csv.DictReader(open(out / "drv90l_ik.csv"))}
    want = [
        "numerical IK (DLS, mj_jacSite, 0 restarts)",
        "numerical IK (DLS, mj_jacSite, 3 restarts)",
    ]
    try:
        import pinocchio

        want += [f"Pinocchio {pinocchio.__version__} (DLS on its FK, {n} restarts)" for n in (0, 3)]
    except ImportError:
        pass
    assert [m for m in rows if m != "STAR host-side inference (this CPU)"] == want
    for m in want:
        r = rows[m]
        assert 0 <= float(r["success_5mm"]) <= 1
        assert 0 < float(r["median_ms"]) <= float(r["ms_per_task"]) * 3
    # restarts only start where the first descent missed: never a lower success
    assert float(rows[want[1]]["success_5mm"]) >= float(rows[want[0]]["success_5mm"])


def test_stdout_has_no_cut_labels_scientific_cells_or_duplicate_headline_rows(setup):
    _, out = setup
    text = (out / "stdout.txt").read_text()
    assert "~" not in text and "e+0" not in text
    assert "STAR (cold SRAM per task)" in text  # in full
    head = text.split("Headline", 1)[1].split("\n\n", 1)[0].splitlines()[2:]
    runs = [line.split("  ")[1].strip() for line in head if line.startswith("drv90l")]
    assert runs and len(runs) == len(set(runs))


def test_abbreviate_runs_and_cells():
    from star.paper.bench import _cell, _same_as_warm, abbreviate_runs

    cmd = "--retrain " + " ".join(map(str, range(1, 512))) + " --out x 3 4 5"
    assert abbreviate_runs(cmd) == "--retrain 1 2 ... 511 (511 numbers) --out x 3 4 5"
    assert (_cell(1033502.4), _cell(0.00352), _cell(12.5)) == ("1,033,502", "0.00352", "12.5")
    warm = {
        "robot": "a",
        "run": "fp32, Memory-rich / STAR",
        "time": 2.0,
        "energy": 3.0,
        "memory": 4,
    }
    cold = {**warm, "run": "fp32, Memory-rich / STAR cold"}
    assert _same_as_warm(cold, [warm, cold]) and not _same_as_warm(warm, [warm, cold])
    assert not _same_as_warm({**cold, "time": 2.5}, [warm, cold])
