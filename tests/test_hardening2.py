"""Issue 28, "Hardening II": one section per class of the issue.

Every test here failed on the code before the fix it names; each is fast (tiny pools,
tmp_path) and needs no GPU, display or training run.
"""

import json
import os
import threading
from pathlib import Path

import numpy as np
import pytest

from star import files
from star.cli import main
from star.kinematics.robots import load_robot


@pytest.fixture
def drv(tmp_path):
    """A tiny complete drv90l pool (P = 2, K = 4) at tmp_path/mine."""
    from conftest import new_pool

    return new_pool(tmp_path / "mine", load_robot("drv90l"), P=2, K=4, partitions=(0, 1))


def _leftovers(folder: Path) -> list[str]:
    """Temporary files a writer left in folder."""
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


def _one_line(capsys) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


def _unblock_fifo_later(fifo: Path, seconds: float = 3.0) -> threading.Timer:
    """Open and close fifo's write end after `seconds`, so a reader that blocks on it
    fails the test instead of hanging it."""

    def poke() -> None:
        try:
            fd = os.open(fifo, os.O_WRONLY | os.O_NONBLOCK)
            os.close(fd)
        except OSError:
            pass  # nobody is reading: the code under test did not block

    t = threading.Timer(seconds, poke)
    t.start()
    return t


# ------------------------------------------------ 1. nothing written where not asked


def test_the_folder_lock_does_not_follow_a_symlink(tmp_path):
    victim = tmp_path / "victim"
    victim.write_text("keep me")
    folder = tmp_path / "pool"
    folder.mkdir()
    (folder / ".star-lock").symlink_to(victim)
    with pytest.raises(ValueError, match="not a plain file"):
        with files.folder_lock(folder):
            pass
    assert victim.read_text() == "keep me"


@pytest.mark.parametrize("command", ["plot-pool", "plot-task-space", "export"])
def test_a_fifo_given_as_output_is_refused_not_replaced(tmp_path, drv, capsys, command):
    fifo = tmp_path / "out.fifo"
    os.mkfifo(fifo)
    args = {
        "plot-pool": ["plot-pool", "--pool", str(drv.path), "-o", str(fifo)],
        "plot-task-space": [
            *("plot-task-space", "--robot", "panda", "--samples", "50", "-o", str(fifo))
        ],
        "export": [*("export", "--pool", str(drv.path), "--partition", "0", "--header", str(fifo))],
    }[command]
    assert main(args) == 2
    assert "not a regular file" in _one_line(capsys)
    assert fifo.is_fifo() and _leftovers(tmp_path) == []


def test_a_failed_figure_write_leaves_no_temporary_file(tmp_path, drv, capsys, monkeypatch):
    import errno

    from matplotlib.figure import Figure

    def half_then_full(self, fname, **kw):
        Path(fname).write_bytes(b"\x89PNG half")
        raise OSError(errno.ENOSPC, "No space left on device", str(fname))

    monkeypatch.setattr(Figure, "savefig", half_then_full)
    out = tmp_path / "plots" / "pool.png"
    assert main(["plot-pool", "--pool", str(drv.path), "-o", str(out)]) == 2
    err = _one_line(capsys)
    assert str(out) in err and "free some space" in err
    assert not out.exists() and _leftovers(out.parent) == []


# ------------------------------------------------ 2. every input read bounded


def test_a_fifo_as_network_file_is_refused_at_once(tmp_path):
    from star.hardware.network_file import NetworkFileError, load_network

    fifo = tmp_path / "net.npz"
    os.mkfifo(fifo)
    timer = _unblock_fifo_later(fifo)
    try:
        with pytest.raises(NetworkFileError, match="not a regular file"):
            load_network(fifo)
    finally:
        timer.cancel()


def test_an_oversized_network_file_is_refused_before_it_is_read(tmp_path):
    from star.hardware.network_file import NetworkFileError, load_network

    big = tmp_path / "big.npz"
    with open(big, "wb") as f:
        f.truncate(files.MAX_INPUT_BYTES + 1)  # sparse: no disk used
    with pytest.raises(NetworkFileError, match="larger than"):
        load_network(big)


def test_a_fifo_as_calibration_file_is_refused(tmp_path, capsys):
    from conftest import random_actor
    from star.hardware.network_file import save_network

    net = tmp_path / "net.npz"
    save_network(net, random_actor(6, 4, 0))
    fifo = tmp_path / "calib.npy"
    os.mkfifo(fifo)
    timer = _unblock_fifo_later(fifo)
    try:
        args = ["export", "--network", str(net), "--calibration", str(fifo)]
        assert main([*args, "--header", str(tmp_path / "n.h")]) == 2
    finally:
        timer.cancel()
    assert "not a regular file" in _one_line(capsys)
    assert not (tmp_path / "n.h").exists()


# ------------------------------------------------ 9. odd output folders


@pytest.fixture
def no_training(monkeypatch):
    """train_pool replaced: a test that reaches it has not refused its --out."""
    import star.learning.pool_run as pool_run

    def refuse(*a, **k):
        raise AssertionError("train_pool was called: --out was not checked first")

    monkeypatch.setattr(pool_run, "train_pool", refuse)


@pytest.mark.parametrize("out", ["", "file", "file/pool"])
def test_train_refuses_an_odd_out_before_training(tmp_path, capsys, monkeypatch, no_training, out):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "file").write_text("x")
    args = ["train", "--robot", "panda", "--budget", "1KiB", "--partitions", "2"]
    assert main([*args, "--out", out]) == 2
    assert "--out" in _one_line(capsys)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


@pytest.mark.parametrize("where", ["file/x.h", "dir"])
def test_export_header_under_a_file_or_at_a_folder_is_one_line(tmp_path, drv, capsys, where):
    (tmp_path / "file").write_text("x")
    (tmp_path / "dir").mkdir()
    args = ["export", "--pool", str(drv.path), "--partition", "0"]
    assert main([*args, "--header", str(tmp_path / where)]) == 2
    _one_line(capsys)
    assert (tmp_path / "file").read_text() == "x"


@pytest.mark.parametrize("where", ["file/x.png", "dir", ""])
def test_plot_output_under_a_file_at_a_folder_or_empty_is_one_line(tmp_path, capsys, where):
    (tmp_path / "file").write_text("x")
    (tmp_path / "dir").mkdir()
    out = str(tmp_path / where) if where else ""
    assert main(["plot-task-space", "--robot", "panda", "--samples", "50", "-o", out]) == 2
    _one_line(capsys)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dir", "file"]


# ------------------------------------------------ 4. no silent wrong answer, no poisoned state


def _home_target(robot) -> np.ndarray:
    return robot.fk(robot.q_home[None])[0]


@pytest.mark.parametrize("precision", ["fp32", "int16"])
def test_predict_refuses_a_target_too_far_to_compute(drv, precision):
    from star.deploy.policy import PoolPolicy

    with pytest.raises(ValueError, match="within 1000 m"):
        PoolPolicy(drv, precision).predict([1e155, 0.0, 0.0])


def test_a_refused_reach_leaves_the_controller_as_it_was(drv):
    from star.deploy.runtime import Controller

    robot = load_robot("drv90l")
    ctrl = Controller.from_pool(robot, drv, settle_seconds=0.2, max_inferences=1)
    tar = _home_target(robot)
    before = ctrl.data.qpos.copy()
    with pytest.raises(ValueError, match="joint limits"):
        ctrl.reach(tar, q_start=np.full(robot.dof, 1e300))
    np.testing.assert_array_equal(ctrl.data.qpos, before)
    assert np.isfinite(ctrl.reach(tar).final_distance_m)


@pytest.mark.parametrize(
    "kw, message",
    [
        ({"tau": float("nan")}, "tau"),
        ({"tau": -1.0}, "tau"),
        ({"settle_seconds": float("inf")}, "settle_seconds"),
    ],
)
def test_controller_settings_are_checked_where_they_enter(drv, kw, message):
    from star.deploy.runtime import Controller

    with pytest.raises(ValueError, match=message):
        Controller.from_pool(load_robot("drv90l"), drv, **kw)


@pytest.mark.parametrize(
    "kw, message",
    [
        ({"episode_steps": 0}, "episode_steps"),
        ({"tau": float("nan")}, "tau"),
        ({"settle_seconds": float("inf")}, "settle_seconds"),
    ],
)
def test_reach_env_settings_are_checked(kw, message):
    from star.learning.envs import ReachEnv

    with pytest.raises(ValueError, match=message):
        ReachEnv(robot="drv90l", **kw)


def test_a_refused_env_reset_leaves_the_env_as_it_was():
    from star.learning.envs import ReachEnv

    env = ReachEnv(robot="drv90l")
    obs, _ = env.reset(seed=0)
    with pytest.raises(ValueError, match="joint limits"):
        env.reset(options={"q": [1e300] * 6})
    with pytest.raises(ValueError, match="target"):
        env.reset(options={"q": env.robot.q_home, "target": [np.nan, 0, 0]})
    np.testing.assert_array_equal(env._obs(), obs)


def test_policy_reach_refuses_a_nan_tau(drv):
    from star.deploy.policy import PoolPolicy

    with pytest.raises(ValueError, match="tau"):
        PoolPolicy(drv).reach([0.3, 0.0, 0.3], tau=float("nan"))


def test_a_robot_that_does_not_match_the_pool_is_refused_by_name(drv):
    from star.deploy.evaluate import evaluate_pool
    from star.deploy.runtime import Controller

    panda = load_robot("panda")
    with pytest.raises(ValueError, match="made for robot 'drv90l'"):
        Controller.from_pool(panda, drv)
    with pytest.raises(ValueError, match="made for robot 'drv90l'"):
        evaluate_pool(drv, panda, n_targets=1)


# ------------------------------------------------ 8. a malformed optional field skips one pool


def _edit_meta(pool_dir: Path, edit) -> None:
    meta = json.loads((pool_dir / "pool.json").read_text())
    edit(meta)
    (pool_dir / "pool.json").write_text(json.dumps(meta))


BAD_FIELDS = {
    "budget null": lambda m: m.update(budget_bytes=None),
    "evaluations a string": lambda m: m.update(evaluations="many"),
    "an evaluation's success a string": lambda m: m.update(
        evaluations=[{"partition": None, "precision": "fp32", "success": "0.9"}]
    ),
    "success_rate a string": lambda m: m["partitions"]["0"].update(success_rate="0.5"),
    "transfer a list": lambda m: m.update(transfer=[1]),
}


@pytest.mark.parametrize("edit", BAD_FIELDS.values(), ids=BAD_FIELDS.keys())
def test_a_malformed_optional_field_is_a_pool_error(drv, edit):
    from star.pool import PoolError, WeightPool

    _edit_meta(drv.path, edit)
    with pytest.raises(PoolError, match=str(drv.path)):
        WeightPool.load(drv.path, check_model=False)


@pytest.mark.parametrize("edit", BAD_FIELDS.values(), ids=BAD_FIELDS.keys())
def test_star_pools_skips_and_names_a_malformed_pool(tmp_path, drv, capsys, edit):
    from conftest import new_pool

    new_pool(tmp_path / "good", load_robot("drv90l"), P=2, K=4, partitions=(0,))
    _edit_meta(drv.path, edit)
    assert main(["pools", "--dir", str(tmp_path), "--json"]) == 0
    out = capsys.readouterr()
    names = {r["name"] for r in json.loads(out.out)}
    assert "good (user)" in names and "mine (user)" not in names
    assert f"skipped {drv.path}" in out.err


# ------------------------------------------------ 6. names resolve as documented

SHIPPED_NAME = "drv90l-8KiB-fp32-ppo-P512"


def test_a_user_pool_with_a_shipped_name_is_said_to_be_shadowed_and_stays_reachable(
    tmp_path, monkeypatch, capsys
):
    from conftest import new_pool
    from star.catalog import POOL_PATH_ENV, resolve_pool, shipped_pools_dir

    mine = new_pool(tmp_path / SHIPPED_NAME, load_robot("drv90l"), P=2, K=4, partitions=(0,))
    monkeypatch.setenv(POOL_PATH_ENV, str(tmp_path))
    assert resolve_pool(SHIPPED_NAME) == shipped_pools_dir() / SHIPPED_NAME
    err = capsys.readouterr().err
    assert "shipped pool" in err and str(mine.path) in err  # which wins, and the other
    assert resolve_pool(mine.path) == mine.path
    assert main(["pools", "--json"]) == 0
    rows = [r for r in json.loads(capsys.readouterr().out) if r["path"] == str(mine.path)]
    assert len(rows) == 1 and rows[0]["shadowed"] and str(mine.path) in rows[0]["name"]


def test_a_300_character_pool_name_is_one_line(capsys):
    assert main(["eval", "--pool", "x" * 300, "--targets", "1"]) == 2
    assert "no weight pool named" in _one_line(capsys)


# ------------------------------------------------ 5. readers beside a writer


def test_a_reader_sees_the_new_pair_while_a_writer_rewrites_partitions(drv):
    from conftest import random_actor
    from star.pool import WeightPool

    reader = WeightPool.load(drv.path, check_model=False)
    writer = WeightPool.load(drv.path, check_model=False)
    for seed in (7, 8, 9):  # the first rewrite removes the reader's file, the second reuses it
        new = random_actor(6, 4, seed)
        writer.write_partition(0, new, success_rate=0.5)
        np.testing.assert_array_equal(reader.actor(0)[0][0], new[0][0])
    assert reader.info(0)["sha256"] == writer.info(0)["sha256"]


def test_a_long_lived_policy_survives_a_retrain(drv):
    from conftest import random_actor
    from star.deploy.policy import PoolPolicy
    from star.pool import WeightPool

    pol = PoolPolicy(WeightPool.load(drv.path, check_model=False))
    tar = np.array([[0.0, 0.5, 0.4], [0.0, -0.5, 0.4]])  # one target in each sector
    pol.predict(tar[:1])
    writer = WeightPool.load(drv.path, check_model=False)
    for seed in (3, 4):
        for i in (0, 1):
            writer.write_partition(i, random_actor(6, 4, seed + 10 * i), success_rate=0.5)
    assert np.isfinite(pol.predict(tar)).all()


def test_a_pool_replaced_by_another_says_reload(drv, tmp_path):
    from conftest import new_pool, random_actor
    from star.pool import PoolError, WeightPool

    reader = WeightPool.load(drv.path, check_model=False)
    for f in drv.path.glob("partition_*"):
        f.unlink()
    other = new_pool(drv.path, load_robot("drv90l"), P=4, K=4)
    other.write_partition(0, random_actor(6, 4, 5), success_rate=0.5)
    with pytest.raises(PoolError, match="changed since it was loaded.*load it again"):
        reader.actor(0)


# ------------------------------------------------ 3. sizes that cannot fit are refused


@pytest.fixture
def no_rendering(monkeypatch):
    """Scene replaced: a test that reaches it did not refuse the size first."""
    import star.deploy.render as render

    def refuse(*a, **k):
        raise AssertionError("rendering started: the size was not checked first")

    monkeypatch.setattr(render, "Scene", refuse)


def test_a_film_that_cannot_fit_in_memory_is_refused_up_front(drv, no_rendering):
    from star.deploy.render import reach_frames

    robot = load_robot("drv90l")
    tar = np.tile(_home_target(robot), (50, 1))
    with pytest.raises(ValueError, match=r"GB.*limit"):
        reach_frames(robot, drv, tar, fps=60, seconds_per_target=10.0)


def test_a_frame_beyond_the_models_framebuffer_says_so():
    from star.deploy.render import Scene

    robot = load_robot("drv90l")
    wide = int(robot.model.vis.global_.offwidth) + 1
    with pytest.raises(ValueError, match="offscreen framebuffer"):
        Scene(robot, width=wide, height=100)


def test_eval_refuses_a_target_count_that_cannot_fit(drv, capsys, monkeypatch):
    def boom(*a, **k):
        raise AssertionError("targets drawn: the count was not checked first")

    monkeypatch.setattr(type(load_robot("drv90l")), "sample_q", boom)
    assert main(["eval", "--pool", str(drv.path), "--targets", str(10**9)]) == 2
    err = _one_line(capsys)
    assert "--targets 1000000000" in err and "limit" in err


# ------------------------------------------------ 7. full and read-only disks, locked pools


def _read_only(monkeypatch) -> None:
    """Every new file in star.files fails as on a read-only file system."""
    import errno

    def refuse(*a, dir=None, **k):
        raise OSError(errno.EROFS, "Read-only file system", str(dir))

    monkeypatch.setattr(files.tempfile, "mkstemp", refuse)


@pytest.fixture
def no_evaluation(monkeypatch):
    import star.deploy.evaluate as evaluate

    def refuse(*a, **k):
        raise AssertionError("the evaluation ran: --record was not checked first")

    monkeypatch.setattr(evaluate, "evaluate_pool", refuse)


def test_record_into_a_read_only_pool_is_refused_before_the_work(
    drv, capsys, monkeypatch, no_evaluation
):
    _read_only(monkeypatch)
    assert main(["eval", "--pool", str(drv.path), "--targets", "1", "--record"]) == 2
    err = _one_line(capsys)
    assert str(drv.path) in err and "read-only" in err and "cp -r" in err


def test_record_into_a_pool_another_process_holds_is_refused_before_the_work(
    drv, capsys, no_evaluation
):
    with files.folder_lock(drv.path, "weight pool"):  # another open file: flock refuses
        assert main(["eval", "--pool", str(drv.path), "--targets", "1", "--record"]) == 2
    assert "is writing the weight pool" in _one_line(capsys)


def test_an_evaluation_whose_record_fails_is_still_printed(drv, capsys, monkeypatch):
    import errno

    import star.catalog as catalog

    def full(path, *a, **k):
        raise OSError(errno.ENOSPC, "No space left on device", str(path / "pool.json"))

    monkeypatch.setattr(catalog, "record_evaluation", full)
    args = ["eval", "--pool", str(drv.path), "--partition", "0", "--targets", "1"]
    assert main([*args, "--max-inferences", "1", "--record"]) == 2
    out = capsys.readouterr()
    assert "success one-shot" in out.out and "free some space" in out.err


def test_train_into_a_read_only_folder_is_one_line(tmp_path, capsys, monkeypatch, no_training):
    _read_only(monkeypatch)
    args = ["train", "--robot", "panda", "--budget", "1KiB", "--partitions", "2"]
    assert main([*args, "--out", str(tmp_path / "pool")]) == 2
    assert "read-only" in _one_line(capsys)


@pytest.mark.parametrize("case", ["a file", "read-only"])
def test_star_bench_out_is_checked_before_the_work(tmp_path, capsys, monkeypatch, case):
    import star.paper.bench as bench

    def refuse(*a, **k):
        raise AssertionError("the benchmark ran: --out was not checked first")

    monkeypatch.setattr(bench, "bench_robot", refuse)
    out = tmp_path / "out"
    if case == "a file":
        out.write_text("x")
    else:
        _read_only(monkeypatch)
    assert bench.main(["--quick", "--robot", "panda", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert str(out) in err and "Traceback" not in err
