"""Baselines: sizes, the heuristic's partition-entry loads, relative steps, storage."""

import numpy as np
import pytest

from star.hardware.accelerator import make_accelerator
from star.hardware.network_file import NetworkFileError
from star.hardware.sizing import layer_sizes
from star.kinematics.robots import load_robot
from star.kinematics.task_space import partition_of, sample_targets
from star.paper.baselines import (
    MEMORY_RICH_BYTES,
    RelativeConfig,
    heuristic_bytes,
    heuristic_controller,
    load_network,
    memory_rich_controller,
    memory_rich_shape,
    save_network,
    train_relative,
)


@pytest.fixture(scope="module")
def robot():
    return load_robot("drv90l")


def _layers(dof, K, seed, scale=0.01):
    rng = np.random.default_rng(seed)
    return [
        (scale * rng.standard_normal((o, i)).astype(np.float32), np.zeros(o, np.float32))
        for i, o in layer_sizes(dof, K)
    ]


def test_sizes(robot):
    for prec, bpp in (("fp32", 4), ("int16", 2)):
        shape = memory_rich_shape(robot.dof, prec)
        nbytes = sum(i * o + o for i, o in shape) * bpp
        assert 0.98 * MEMORY_RICH_BYTES < nbytes <= MEMORY_RICH_BYTES
    assert heuristic_bytes(8, 8192) == 128 * 1024  # paper IV-B: 128 KB at P = 8
    assert heuristic_bytes(512, 8192) == 8192  # ... down to STAR's 8 KB


def test_heuristic_loads_on_every_partition_entry(robot):
    # A relative "network" that always turns joint 1 by +max_step: the flange sweeps
    # through the azimuth sectors, loading one network per sector it enters.
    K = 4
    layers = _layers(robot.dof, K, 0, scale=0.0)
    layers[-1][1][0] = 1.0  # bias of the output for joint 1
    P = 64
    meta = {"max_step": 0.1, "K": K, "partitions": 16}  # trained at 16: serves 64
    acc = make_accelerator("star-paper", sram_bytes=1 << 20)
    ctrl = heuristic_controller(
        robot, layers, meta, P, accelerator=acc, max_inferences=12, settle_seconds=1.0
    )
    xyz, q = sample_targets(robot, P, 5, 1, np.random.default_rng(0))
    q0 = q[0].copy()
    q0[0] = 0.0
    # target: a point half a turn away (unreachable by the sweep within 12 steps)
    tr = ctrl.reach(-xyz[0] * np.array([1, 1, 0]) + np.array([0, 0, xyz[0][2]]), q_start=q0)
    assert tr.inferences == 12
    entries = len(tr.partitions_visited)
    # the network of each partition the arm was in when it inferred: all but the last
    # visited (entered after the final move) were loaded, consecutively
    assert tr.loads == len(tr.networks)
    assert entries - 1 <= tr.loads <= entries
    assert tr.loads >= 3  # 12 x 0.1 rad = 1.2 rad of azimuth, about 12 sectors of 64
    assert tr.bytes_loaded == tr.loads * ctrl.chooser(xyz[0], xyz[0])[0].nbytes


def test_relative_step_is_clipped(robot):
    layers = _layers(robot.dof, 4, 0, scale=0.0)
    layers[-1][1][:] = 5.0  # asks for +5 rad on every joint
    meta = {"max_step": 0.05, "K": 4}
    ctrl = memory_rich_controller(
        robot,
        layers,
        meta,
        accelerator=make_accelerator("star-paper"),
        max_inferences=1,
        settle_seconds=2.0,
    )
    q0 = np.zeros(robot.dof)
    xyz, _ = sample_targets(robot, 4, 1, 1, np.random.default_rng(1))
    tr = ctrl.reach(xyz[0], q_start=q0)
    assert tr.inferences == 1 and tr.loads == 1  # streamed: 1 MiB > 32 KiB SRAM
    q = robot.joint_angles(ctrl.data)
    assert np.max(np.abs(q - q0)) <= 0.05 + 2e-3


def test_train_relative_runs_and_round_trips(robot, tmp_path):
    cfg = RelativeConfig(
        K=8, steps=5, batch_size=64, unroll=2, max_seconds=30, eval_tasks=64, bank_size=2000
    )
    layers, info = train_relative(robot, cfg)
    assert [W.shape for W, _ in layers] == [(o, i) for i, o in layer_sizes(robot.dof, 8)]
    assert info["steps"] == 5 and 0 <= info["kinematic_success_50_steps"] <= 1
    save_network(tmp_path / "x", layers, {"K": 8, "mapping": "relative"})
    again, meta = load_network(tmp_path / "x.npz")
    assert meta["K"] == 8
    for (W, b), (W2, b2) in zip(layers, again, strict=True):
        np.testing.assert_array_equal(W, W2)
        np.testing.assert_array_equal(b, b2)
    assert partition_of(np.array([0.0, 0.5, 0.5]), 4) == 0
    # A truncated baseline file is a clear error, not a numpy traceback.
    data = (tmp_path / "x.npz").read_bytes()
    (tmp_path / "cut.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(NetworkFileError, match="truncated or corrupted"):
        load_network(tmp_path / "cut")


@pytest.mark.parametrize("kind", ["memrich-ppo", "rel-p0of32-ppo"])
def test_ppo_kinds_write_a_relative_network(robot, tmp_path, kind):
    from star.paper.baselines import main

    rc = main(
        ["--robot", "drv90l", "--kind", kind, "--hidden", "8", "--steps", "2"]
        + ["--out", str(tmp_path), "--run-dir", str(tmp_path / "run")]
    )
    assert rc == 0
    layers, meta = load_network(tmp_path / f"drv90l-{kind}")
    assert [W.shape for W, _ in layers] == [(o, i) for i, o in layer_sizes(robot.dof, 8)]
    assert (meta["trainer"], meta["mapping"], meta["iterations"]) == (
        "star.learning.ppo.train_ppo",
        "relative",
        2,
    )
    assert meta["max_step"] == 0.25 and 0 <= meta["held_out_success"] <= 1
    # the whole-space yardstick is for whole-space networks only
    assert ("whole_space_success" in meta) == (kind == "memrich-ppo")
    assert f"--kind {kind}" in meta["command"]
    assert (tmp_path / "run" / "checkpoint.pt").is_file()  # a stopped run can continue


def test_ppo_kind_refuses_a_run_folder_of_another_shape(robot, tmp_path, capsys):
    from star.paper.baselines import main

    args = ["--robot", "drv90l", "--kind", "memrich-ppo", "--steps", "1", "--out", str(tmp_path)]
    assert main(args + ["--hidden", "8", "--run-dir", str(tmp_path / "run")]) == 0
    before = (tmp_path / "drv90l-memrich-ppo.npz").read_bytes()
    capsys.readouterr()
    assert main(args + ["--hidden", "12", "--run-dir", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert "cannot be continued" in err and "'K': 8" in err
    # the same shape, another kind: its checkpoint would have been loaded without a word
    other = ["--robot", "drv90l", "--kind", "rel-p0of32-ppo", "--hidden", "8", "--steps", "1"]
    assert main(other + ["--out", str(tmp_path), "--run-dir", str(tmp_path / "run")]) == 2
    assert "'kind': 'memrich-ppo'" in capsys.readouterr().err
    assert (tmp_path / "drv90l-memrich-ppo.npz").read_bytes() == before  # nothing overwritten
    assert not (tmp_path / "drv90l-rel-p0of32-ppo.npz").exists()
    assert main(["--robot", "ur5", "--kind", "memrich-ppo", "--out", str(tmp_path)]) == 2
    assert "unknown robot 'ur5'" in capsys.readouterr().err


def test_heuristic_partition_networks_are_the_turned_partition_0_network(robot):
    """Partition i's network on a state equals partition 0's on that state turned back
    into sector 0 (joint 1 shifted, positions rotated): the same joint change."""
    from star.learning.envs import observation
    from star.learning.transfer import joint_shifts, sector_angle
    from star.paper.baselines import partition_network
    from star.pool import layers_forward

    layers = _layers(robot.dof, 8, 3, scale=0.5)
    P, i = 32, 11
    rng = np.random.default_rng(0)
    _, q = sample_targets(robot, P, i, 200, rng)
    tar, _ = sample_targets(robot, 1, 0, 200, rng)
    turned = partition_network(robot, layers, i, P)
    beta = joint_shifts(robot, 0, i, P)[0]
    q_back = q.copy()
    q_back[:, 0] -= beta
    a = sector_angle(0, i, P)
    c, s_ = np.cos(a), np.sin(a)
    R = np.array([[c, -s_, 0], [s_, c, 0], [0, 0, 1]])
    want = layers_forward(layers, observation(q_back, robot.fk(q) @ R.T, tar @ R.T))
    got = layers_forward(turned, observation(q, robot.fk(q), tar))
    np.testing.assert_allclose(got, want, atol=2e-5)
    assert partition_network(robot, layers, 0, P) is layers


def test_heuristic_network_is_picked_by_width_and_divisor(robot):
    from star.paper.baselines import heuristic_controller, heuristic_width, pick_heuristic_network

    nets = {P: (None, {"K": heuristic_width(robot, P), "partitions": P}) for P in (8, 16, 128)}
    assert pick_heuristic_network(robot, nets, 8) == 8
    assert pick_heuristic_network(robot, nets, 512) == 128  # 8 KiB from P = 128 on
    assert pick_heuristic_network(robot, nets, 32) is None  # 32 KiB: none trained
    with pytest.raises(ValueError, match="cannot serve"):
        heuristic_controller(robot, _layers(robot.dof, 4, 0), {"partitions": 3}, 64)


def test_heuristic_kind_trains_partition_0_and_widens_from_a_narrower_one(robot, tmp_path):
    from star.paper.baselines import heuristic_check, main

    base = ["--robot", "drv90l", "--kind", "heuristic-ppo", "--steps", "1", "--out", str(tmp_path)]
    assert main(base + ["--partitions", "128", "--hidden", "6"]) == 0
    narrow, meta = load_network(tmp_path / "drv90l-heuristic-P128")
    assert meta["partitions"] == 128 and 0 <= meta["heuristic_success"] <= 1
    src = str(tmp_path / "drv90l-heuristic-P128.npz")
    assert main(base + ["--partitions", "64", "--hidden", "9", "--init-from", src]) == 0
    wide, meta = load_network(tmp_path / "drv90l-heuristic-P64")
    assert [W.shape[0] for W, _ in wide[:4]] == [9] * 4
    assert meta["init_from"]["K"] == 6 and meta["init_from"]["file"] == "drv90l-heuristic-P128.npz"
    # the recorded start check is the narrow network's own
    assert meta["init_from"]["start_check"] == heuristic_check(robot, narrow, 0.25, 128)
    with pytest.raises(SystemExit):
        main(base)  # heuristic-ppo without --partitions
