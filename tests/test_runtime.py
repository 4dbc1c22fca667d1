"""Runtime accounting on the C++ emulator: loads, residency, streaming, replay, stopping rules."""

import numpy as np
import pytest

from star import _core
from star.deploy.runtime import (
    RELATIVE,
    Controller,
    MissingPartitionError,
    Network,
    replay,
    summarize,
)
from star.hardware.accelerator import make_accelerator, with_fields
from star.hardware.quantize import quantize
from star.hardware.sizing import layer_sizes
from star.kinematics.robots import load_robot
from star.kinematics.task_space import UnreachableTargetError, partition_of, sample_targets
from star.pool import WeightPool

P = 4
K = 6


def _layers(dof, K, seed):
    rng = np.random.default_rng(seed)
    return [
        (0.1 * rng.standard_normal((o, i)).astype(np.float32), np.zeros(o, np.float32))
        for i, o in layer_sizes(dof, K)
    ]


@pytest.fixture(scope="module")
def robot():
    return load_robot("drv90l")


@pytest.fixture
def pool(tmp_path, robot):
    pool = WeightPool.create(
        tmp_path / "pool",
        robot=robot,
        P=P,
        K=K,
        precision="fp32",
        budget_bytes=4096,
        trainer="test",
        train_config={},
        seed=0,
        command="test",
        task_space={},
    )
    for i in (0, 1, 2):  # partial: partition 3 is missing
        pool.write_partition(i, _layers(robot.dof, K, i), success_rate=0.0)
    return WeightPool.load(pool.path, robot)


def _targets(robot, i, n, seed=0):
    return sample_targets(robot, P, i, n, np.random.default_rng(seed))


def _acc(sram):
    acc = make_accelerator("star-paper", sram_bytes=sram)
    assert isinstance(acc, _core.Accelerator) and acc.spec.sram_bytes == sram
    return acc


def _ctrl(robot, pool, sram=1 << 20, **kw):
    acc = _acc(sram)
    kw.setdefault("max_inferences", 3)
    kw.setdefault("settle_seconds", 0.5)
    return Controller.from_pool(robot, pool, accelerator=acc, **kw), acc


def _net_bytes(dof, K, bpp):
    return sum(i * o + o for i, o in layer_sizes(dof, K)) * bpp


def test_one_partition_task_loads_once(robot, pool):
    ctrl, acc = _ctrl(robot, pool)
    (tar,), _ = _targets(robot, 1, 1)
    tr = ctrl.reach(tar, q_start=robot.sample_q(1, np.random.default_rng(3))[0])
    assert tr.target_partition == 1 and tr.networks == [f"{pool.path.name}/p1/fp32"]
    assert not tr.success and tr.inferences == 3  # random weights never reach
    assert tr.loads == 1 and tr.bursts == 1
    net = ctrl.chooser(tar, tar)[0].charged_net()
    assert isinstance(net, _core.Fp32Network)
    net_bytes = _net_bytes(robot.dof, K, 4)
    assert tr.bytes_loaded == net.param_bytes == net_bytes
    # the spec's formula (1 bit per 25 ns SPI transfer) and the core's own figure
    assert tr.load_ns == pytest.approx(net_bytes * 8 * 25.0)
    assert tr.load_ns == pytest.approx(acc.load_cost(net_bytes).load_ns)
    one = acc.inference_cost(net)
    assert tr.macs == 3 * net.macs == 3 * sum(i * o for i, o in layer_sizes(robot.dof, K))
    assert tr.compute_ns == pytest.approx(3 * one.compute_ns)
    assert tr.activation_ns == pytest.approx(3 * 4 * K * 2.0)
    assert tr.compute_pj == pytest.approx(3 * one.compute_pj) and tr.compute_pj > 0
    assert tr.load_pj == pytest.approx(acc.load_cost(net_bytes).load_pj) and tr.load_pj > 0
    # the trace is exactly what the accelerator's own counters saw
    c = acc.counters
    assert (c.inferences, c.bytes_loaded, c.macs) == (3, tr.bytes_loaded, tr.macs)
    assert c.total_ns == pytest.approx(tr.accel_ns) and c.total_pj == pytest.approx(tr.energy_pj)
    assert tr.motion_s > 0 and tr.wall_s > 0 and "star-paper" in tr.backend


def test_resident_network_is_not_reloaded(robot, pool):
    ctrl, acc = _ctrl(robot, pool)
    tars, _ = _targets(robot, 2, 2)
    other, _ = _targets(robot, 0, 1)
    seq = np.stack([tars[0], tars[1], other[0], tars[0]])
    traces = ctrl.run(seq)
    assert [t.loads for t in traces] == [1, 0, 1, 1]  # one network resident at a time
    assert traces[1].bytes_loaded == 0 and traces[1].load_ns == 0
    assert traces[1].inferences >= 1
    s = summarize(traces)
    assert s["loads"] == 3 and s["tasks"] == 4
    assert s["bytes_loaded"] == 3 * _net_bytes(robot.dof, K, 4) == acc.counters.bytes_loaded


def test_memory_rich_streams_whole_network_every_inference(robot):
    layers = _layers(robot.dof, 8, 5)
    big = layer_sizes(robot.dof, 64)  # charged shape, far above the SRAM below
    net = Network("big", layers, mapping=RELATIVE, accounting_sizes=big, max_step=0.1)
    acc = _acc(4096)
    charged = net.charged_net()
    assert charged is not net.compute_net() and charged.layer_sizes == [
        big[0][0],
        *[o for _, o in big],
    ]
    assert net.nbytes == charged.param_bytes == _net_bytes(robot.dof, 64, 4) > 4096
    assert not acc.fits(charged)
    ctrl = Controller(
        robot, lambda t, c: (net, 0), 1, accelerator=acc, max_inferences=4, settle_seconds=0.5
    )
    (tar,), _ = _targets(robot, 0, 1, seed=9)
    traces = ctrl.run(np.stack([tar, tar]))
    per_load = acc.load_cost(net.nbytes)
    for tr in traces:
        assert tr.inferences >= 1
        assert tr.loads == tr.inferences
        assert tr.bursts == tr.inferences * -(-net.nbytes // 4096) == tr.inferences * per_load.loads
        assert tr.bytes_loaded == tr.inferences * net.nbytes
        assert tr.load_ns == pytest.approx(tr.inferences * per_load.load_ns)
        assert tr.macs == tr.inferences * net.macs
        assert not acc.is_resident(charged)


def test_stand_in_computes_with_its_own_layers(robot):
    layers = _layers(robot.dof, 8, 6)
    net = Network("s", layers, accounting_sizes=layer_sizes(robot.dof, 32))
    x = np.random.default_rng(0).standard_normal((5, net.input_dim)).astype(np.float32)
    np.testing.assert_array_equal(
        net.compute_net().forward(x), _core.Fp32Network(layers).forward(x)
    )


def test_reached_target_needs_no_inference_and_bad_targets_raise(robot, pool):
    ctrl, _ = _ctrl(robot, pool)
    xyz, q = _targets(robot, 1, 1)
    ctrl.reset_arm(q[0])
    tr = ctrl.reach(robot.ee_pos(ctrl.data))
    assert tr.success and tr.inferences == 0 and tr.loads == 0
    with pytest.raises(UnreachableTargetError):
        ctrl.reach([5.0, 5.0, 5.0])
    missing, _ = _targets(robot, 3, 1)
    assert partition_of(missing[0], P) == 3
    with pytest.raises(MissingPartitionError, match="not trained"):
        ctrl.reach(missing[0])


def test_int16_precision_uses_star_quantize_and_halves_bytes(robot, pool):
    ctrl, _ = _ctrl(robot, pool, precision="int16")
    (tar,), _ = _targets(robot, 1, 1)
    tr = ctrl.reach(tar)
    assert tr.bytes_loaded == _net_bytes(robot.dof, K, 2)
    net = ctrl.chooser(tar, tar)[0]
    core = net.compute_net()
    assert isinstance(core, _core.Int16Network) and net.charged_net() is core
    ref = quantize(net.layers, ctrl.calibration_obs())
    assert core.input_frac == ref.input_frac and core.output_frac == ref.output_frac
    assert list(core.weight_frac) == list(ref.weight_frac)
    for (W, b), (Wr, br) in zip(core.layers(), ref.layers, strict=True):
        np.testing.assert_array_equal(W, Wr)
        np.testing.assert_array_equal(b, br)


def test_replay_reproduces_the_run_and_recosts_it_under_another_spec(robot, pool):
    ctrl, acc = _ctrl(robot, pool, sram=2048)
    tars = np.stack([_targets(robot, i, 1, seed=j)[0][0] for j, i in enumerate((1, 1, 2, 0))])
    s = summarize(ctrl.run(tars))
    same = replay(ctrl.calls, make_accelerator(acc.spec))
    assert (same.loads, same.bursts, same.bytes_loaded) == (
        s["loads"],
        s["bursts"],
        s["bytes_loaded"],
    )
    assert (same.inferences, same.macs) == (s["inferences"], s["macs"])
    assert same.total_ns == pytest.approx(s["accel_ns"])
    assert same.total_pj == pytest.approx(s["energy_pj"])
    # Swept spec: 4x faster SPI, 10x slower MACs: the same calls, costed by the core.
    sp = with_fields(acc.spec, spi_ns_per_transfer=6.25, mac_latency_ns_fp32=10.0)
    swept = replay(ctrl.calls, make_accelerator(sp))
    assert swept.loads == same.loads and swept.bytes_loaded == same.bytes_loaded
    assert swept.load_ns == pytest.approx(same.load_ns / 4)
    assert swept.compute_ns == pytest.approx(same.compute_ns * 10)
    assert swept.activation_ns == pytest.approx(same.activation_ns)
    # Cold SRAM per task: every task that infers loads its network again.
    cold = replay(ctrl.calls, make_accelerator(acc.spec), cold=True)
    assert cold.loads == 4 >= same.loads
    assert cold.bytes_loaded == 4 * _net_bytes(robot.dof, K, 4)


def test_a_target_near_the_axis_of_a_split_sector_loads_its_inner_actor(robot, pool):
    pool.write_partition(P + 1, _layers(robot.dof, K, 9), success_rate=0.0, r_xy_max_m=0.3)
    ctrl, _ = _ctrl(robot, WeightPool.load(pool.path, robot), max_inferences=1)
    tar, _ = _targets(robot, 1, 60)
    near = np.hypot(tar[:, 0], tar[:, 1]) < 0.3
    assert 0 < near.sum() < len(tar)
    for t, n in zip(tar[:10], near[:10], strict=True):
        ctrl.reach(t, q_start=robot.q_home)
        net = ctrl.calls[-1][1]
        assert net.key.split("/")[1] == ("p1.inner" if n else "p1")
        want = pool.actor(P + 1 if n else 1)
        assert np.array_equal(net.layers[0][0], want[0][0])
