"""Turning actors between azimuth sectors (star.learning.transfer) and pool training by transfer."""

import json
import math

import numpy as np
import pytest

from star.hardware.quantize import forward_q_reference, quantize
from star.kinematics.robots import load_robot
from star.kinematics.task_space import partition_of, sample_targets
from star.learning.envs import calibration_observations
from star.learning.transfer import (
    joint_shifts,
    sector_angle,
    turn_actor,
    turned_scores,
    wave_parents,
    widen_layers,
)
from star.pool import WeightPool, layers_forward


def random_layers(rng, dof, K=8, zero_nuisance=False):
    dims = [dof + 7] + [K] * 4 + [dof]
    layers = [
        (rng.normal(0, 1 / np.sqrt(i), (o, i)), rng.normal(0, 0.3, o))
        for i, o in zip(dims[:-1], dims[1:], strict=True)
    ]
    if zero_nuisance:  # an actor reading p_tar only, as the default trainer's
        layers[0][0][:, : dof + 3] = 0.0
        layers[0][0][:, -1] = 0.0
    return [(W.astype(np.float32), b.astype(np.float32)) for W, b in layers]


def rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@pytest.mark.parametrize("robot_name", ["panda", "drv90l"])
def test_turned_actor_is_the_actor_on_the_turned_input(robot_name):
    robot = load_robot(robot_name)
    rng = np.random.default_rng(1)
    layers = random_layers(rng, robot.dof)
    P, src, dst = 16, 3, 11
    obs = calibration_observations(robot, 256).astype(np.float64)
    for beta in joint_shifts(robot, src, dst, P):
        turned = turn_actor(robot, layers, src, dst, P, beta)
        R = rot_z(sector_angle(src, dst, P))
        n = robot.dof
        moved = obs.copy()
        moved[:, 0] -= beta
        moved[:, n : n + 3] = obs[:, n : n + 3] @ R.T
        moved[:, n + 3 : n + 6] = obs[:, n + 3 : n + 6] @ R.T
        want = layers_forward(layers, moved)
        want[:, 0] += beta
        got = layers_forward(turned, obs)
        np.testing.assert_allclose(got, want, atol=2e-5)
        assert [W.shape for W, _ in turned] == [W.shape for W, _ in layers]


@pytest.mark.parametrize("robot_name", ["panda", "drv90l"])
def test_turn_maps_sector_onto_sector_and_reach_onto_reach(robot_name):
    """The geometry the fold rests on: R takes sector dst onto src, and joint 1 + beta
    takes a reach of R x back to x."""
    robot = load_robot(robot_name)
    rng = np.random.default_rng(2)
    P, src, dst = 32, 0, 21
    x, _ = sample_targets(robot, P, dst, 200, rng)
    R = rot_z(sector_angle(src, dst, P))
    assert np.all(partition_of(x @ R.T, P) == src)
    q = robot.sample_q(200, rng)
    for beta in joint_shifts(robot, src, dst, P):
        q2 = q.copy()
        q2[:, 0] += beta
        np.testing.assert_allclose(
            robot.fk(q2), robot.fk(q) @ rot_z(-sector_angle(src, dst, P)).T, atol=1e-9
        )


def test_joint_shifts_name_both_ways_round():
    robot = load_robot("drv90l")
    near = joint_shifts(robot, 0, 1, 512)
    assert len(near) == 1 and abs(near[0] + 2 * math.pi / 512) < 1e-12
    far = joint_shifts(robot, 0, 256, 512)  # half a turn: +pi and -pi both in range
    assert sorted(round(b, 9) for b in far) == sorted([round(math.pi, 9), round(-math.pi, 9)])
    with pytest.raises(ValueError, match="does not turn"):
        turn_actor(robot, random_layers(np.random.default_rng(0), 6), 0, 1, 512, beta=0.3)
    with pytest.raises(ValueError, match="sectors must be"):
        sector_angle(0, 8, 8)


def test_turned_int16_actor_is_bit_exact_with_the_core():
    robot = load_robot("panda")
    rng = np.random.default_rng(3)
    turned = turn_actor(robot, random_layers(rng, robot.dof, 16), 2, 100, 128)
    qnet = quantize(turned, calibration_observations(robot))
    core = qnet.to_core()
    xq = rng.integers(-32768, 32768, (5000, robot.dof + 7)).astype(np.int16)
    assert np.array_equal(core.forward_q(xq), forward_q_reference(qnet, xq))


def test_widened_network_computes_the_narrow_one():
    rng = np.random.default_rng(3)
    narrow, wide = random_layers(rng, 7, K=8), random_layers(rng, 7, K=20)
    out = widen_layers(narrow, wide)
    assert [W.shape for W, _ in out] == [W.shape for W, _ in wide]
    x = rng.normal(0, 1, (500, 14))
    np.testing.assert_allclose(layers_forward(out, x), layers_forward(narrow, x), atol=1e-5)
    # the new units are live (they keep the wide network's weights) yet unread
    assert np.any(out[1][0][8:, :] != 0.0)
    assert np.all(out[1][0][:8, 8:] == 0.0) and np.all(out[-1][0][:, 8:] == 0.0)
    with pytest.raises(ValueError, match="does not widen"):
        widen_layers(wide, narrow)
    with pytest.raises(ValueError, match="depth"):
        widen_layers(narrow[:3], wide)


def test_wave_parents_are_one_step_nearer_a_seed():
    parents = wave_parents(8, [0])
    assert parents[1] == [0] and parents[7] == [0] and parents[4] == [3, 5]
    assert 0 not in parents and len(parents) == 7
    two = wave_parents(16, [0, 8])
    assert two[4] == [3, 5] and two[9] == [8] and two[12] == [11, 13]
    assert wave_parents(2, [0]) == {1: [0]}
    with pytest.raises(ValueError, match="seed partitions"):
        wave_parents(8, [8])


def test_import_layers_inverts_export_layers():
    from star.learning.actor import Actor, measure_normaliser
    from star.learning.envs import TorchReachEnv

    robot = load_robot("panda")
    env = TorchReachEnv(robot, 8, 5, 16, bank_size=2000)
    lo, hi = robot.joint_limits
    layers = random_layers(np.random.default_rng(4), robot.dof, 8, zero_nuisance=True)
    actor = Actor(measure_normaliser(env), 8, lo, hi, -2.0)
    actor.mask_to_target()
    actor.import_layers(layers)
    for (W, b), (W2, b2) in zip(layers, actor.export_layers(), strict=True):
        np.testing.assert_allclose(W2, W, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(b2, b, rtol=1e-5, atol=1e-5)
    with pytest.raises(ValueError, match="mask holds at zero"):
        actor.import_layers(random_layers(np.random.default_rng(5), robot.dof, 8))


def test_shipped_seed_turned_keeps_its_success_where_joint_1_allows():
    """The DRV90L's PPO partition 0 turned into other sectors, no training: as good as in
    its own sector away from the joint-1 wrap, and near zero inside it."""
    robot = load_robot("drv90l")
    pool = WeightPool.load(_shipped("drv90l-8KiB-fp32-ppo-P512"), robot)
    scores = turned_scores(robot, pool.actor(0), 0, 512, n=256)
    assert scores[0] >= 0.97
    assert scores[[1, 100, 200, 300, 450]].min() >= 0.96
    assert scores[380:390].max() < 0.5  # the arm needs another configuration there


def _shipped(name):
    from star.paths import models_dir

    return models_dir() / "pools" / name


def _tiny_spec():
    from star.learning.fk_trainer import FKConfig
    from star.learning.spec import TrainSpec, default_ppo_config, default_reach_config

    ppo = default_ppo_config()
    ppo.batch_size, ppo.num_steps, ppo.eval_targets = 240, 15, 64  # 16 envs, groups of 8
    return TrainSpec(
        robot="panda",
        K=6,
        trainer="fk",
        reach=default_reach_config(),
        ppo=ppo,
        fk=FKConfig(max_steps=30, eval_every=10, eval_targets=64),
        eval_targets=5,
        bank_size=2000,
    )


def _transfer_pool(out, seeds):
    """A P = 4 pool of tiny FK seeds, every other partition turned (no fine-tune, so the
    stored actors are the turned ones; fine-tuning is tested below)."""
    from star.learning.pool_run import train_pool
    from star.learning.spec import TransferSpec

    transfer = TransferSpec(seeds=seeds, fine_tune_seconds=0.0)
    return train_pool(_tiny_spec(), 1024, "fp32", out, P=4, rho=0.5, transfer=transfer)


def test_pool_by_transfer_records_where_each_partition_came_from(tmp_path):
    from star.learning.spec import TransferSpec
    from star.pool import PoolError

    out = tmp_path / "pool"
    pool = _transfer_pool(out, [0])
    assert pool.is_complete()
    meta = json.loads((out / "pool.json").read_text())
    assert meta["transfer"]["seeds"] == [0]
    want = {
        "seeds": [0],
        "fine_tune_seconds": 0.0,
        "family_fk_steps": TransferSpec.family_fk_steps,
    }
    assert meta["transfer"]["requested"] == want
    assert "start_from" not in meta["partitions"]["0"]  # the seed is trained in full
    assert meta["train_wall_seconds_total"] > 0
    robot = load_robot("panda")
    for i, starts in ((1, {0}), (3, {0}), (2, {0, 1, 3})):  # wave neighbours and the seed
        e = meta["partitions"][str(i)]
        assert e["start_from"]["partition"] in starts
        assert {c["partition"] for c in e["candidates"]} == starts
        assert e["ppo_iterations"] == 0 and e["trainer"] == "turned"
        assert e["kinematic_success_after"] == e["kinematic_success_before"]
        # the stored actor is its start turned, exactly
        src, beta = e["start_from"]["partition"], e["start_from"]["joint1_shift_rad"]
        want = turn_actor(robot, pool.actor(src), src, i, 4, beta)
        for (W, b), (W2, b2) in zip(want, pool.actor(i), strict=True):
            assert np.array_equal(W, W2) and np.array_equal(b, b2)
    # the same folder asked for other transfer settings is refused, not mixed
    with pytest.raises(PoolError, match="trained by transfer"):
        _transfer_pool(out, [0, 2])


def test_fine_tune_never_returns_a_worse_actor(tmp_path):
    from star.learning.jobs import transfer_partition

    spec = _tiny_spec()
    robot = load_robot("panda")
    src = random_layers(np.random.default_rng(6), robot.dof, 6, zero_nuisance=True)
    res = transfer_partition(spec, 4, 1, {0: src}, 0.99, 2.0, None).record
    assert res["ppo_iterations"] > 0
    assert res["kinematic_success_after"] >= res["kinematic_success_before"]
    assert res["start_from"]["partition"] == 0
    # the gate is the physics success (what rho is about), measured before the fine-tune
    assert res["physics_success_before"] < res["fine_tune_below"]
    res0 = transfer_partition(spec, 4, 1, {0: src}, 0.0, 2.0, None).record
    assert res0["ppo_iterations"] == 0 and "physics_success_before" not in res0
    assert res0["success_rate"] >= res0["fine_tune_below"]
