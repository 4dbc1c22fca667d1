"""Arm families behind the base (star.learning.arm_family) and their use in pool training."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from star.kinematics.robots import load_robot
from star.kinematics.task_space import azimuth, partition_of
from star.learning.arm_family import (
    SIDE_REACH_RAD,
    SPLIT_R_XY_M,
    _pointing_angle,
    joint1_window,
    split_sectors,
    wrap_sectors,
)


@pytest.mark.parametrize("name", ["panda", "drv90l"])
def test_pointing_angle_turns_the_arm_to_the_azimuth(name):
    robot = load_robot(name)
    rng = np.random.default_rng(3)
    lo, hi = robot.joint_limits
    q = np.zeros((50, robot.dof))
    q[:, 0] = rng.uniform(lo[0], hi[0], 50)
    phi = azimuth(robot.fk(q))
    got = _pointing_angle(robot, phi)
    assert np.allclose(np.remainder(got - q[:, 0] + math.pi, 2 * math.pi) - math.pi, 0, atol=1e-9)


def test_drv90l_side_sectors_at_the_design_point():
    robot = load_robot("drv90l")
    lo, hi = (float(v[0]) for v in robot.joint_limits)
    w = wrap_sectors(robot, 512)
    ks = sorted(w)
    # the sectors up to 5 degrees past each joint-1 limit (+-170), 0.7 degrees wide
    assert len(ks) == 14
    for k in ks:
        assert 0 < w[k].beyond_rad <= SIDE_REACH_RAD
        assert w[k].to_dict()["family"] == "side"
        assert w[k].lo == lo or w[k].hi == hi  # at a limit
        assert w[k].hi - w[k].lo == pytest.approx(math.radians(20))
    near_lo = [k for k in ks if w[k].lo == lo]
    near_hi = [k for k in ks if w[k].hi == hi]
    assert len(near_lo) == len(near_hi) == 7
    assert near_lo == list(range(near_lo[0], near_lo[0] + 7))
    # straight behind (-x, azimuth 3 pi / 2) lies 10 degrees past both limits: the side
    # family does not cover it, so no window; nor has a sector in front
    behind = partition_of(np.array([-0.5, 0.0, 0.5]), 512)
    assert near_lo[-1] < behind < near_hi[0]
    assert joint1_window(robot, 512, behind) is None
    assert joint1_window(robot, 512, 0) is None


@pytest.mark.parametrize(("name", "P"), [("panda", 4), ("panda", 8), ("drv90l", 16)])
def test_wide_sectors_that_joint_1_partly_points_at_get_no_window(name, P):
    assert wrap_sectors(load_robot(name), P) == {}


def test_env_holds_joint_1_to_the_window_and_rejects_bad_ones():
    from star.learning.envs import TorchReachEnv

    robot = load_robot("drv90l")
    env = TorchReachEnv(robot, 512, 384, 4, bank_size=100, joint1_window=(-0.4, 0.4))
    env.reset()
    a = torch.zeros(4, robot.dof)
    a[:, 0] = torch.tensor([-3.0, -0.1, 0.2, 3.0])
    env.step(a)
    assert torch.allclose(env.q[:, 0], torch.tensor([-0.4, -0.1, 0.2, 0.4]))
    with pytest.raises(ValueError, match="joint-1 window"):
        TorchReachEnv(robot, 512, 384, 4, bank_size=100, joint1_window=(0.5, 0.4))
    with pytest.raises(ValueError, match="joint-1 window"):
        TorchReachEnv(robot, 512, 384, 4, bank_size=100, joint1_window=(-4.0, 0.4))


def _tiny_spec(**kw):
    from test_transfer import _tiny_spec as spec

    s = spec()
    for k, v in kw.items():
        setattr(s, k, v)
    return s


def test_transfer_run_trains_family_sectors_in_their_window(tmp_path):
    from star.learning.pool_run import train_pool
    from star.learning.spec import TransferSpec

    robot = load_robot("panda")
    fam = wrap_sectors(robot, 128)
    k = min(fam)
    transfer = TransferSpec(seeds=[0], fine_tune_seconds=0.5, family_fk_steps=30)
    out = tmp_path / "pool"
    train_pool(_tiny_spec(), 1024, "fp32", out, P=128, rho=0.5, only=[0, k], transfer=transfer)
    e = json.loads((out / "pool.json").read_text())["partitions"][str(k)]
    assert e["joint1_window"]["family"] == "side"
    assert e["joint1_window"]["lo_rad"] == pytest.approx(fam[k].lo)
    assert e["trainer"] == "fk+ppo" and "start_from" not in e  # from scratch, not turned
    # without arm families the same sector is turned like any other (from seed k + 1)
    out2 = tmp_path / "pool2"
    spec = _tiny_spec(arm_families=False)
    transfer = TransferSpec(seeds=[0, k + 1], fine_tune_seconds=0.0)
    only = [0, k, k + 1]
    train_pool(spec, 1024, "fp32", out2, P=128, rho=0.5, only=only, transfer=transfer)
    e2 = json.loads((out2 / "pool.json").read_text())["partitions"][str(k)]
    assert "joint1_window" not in e2 and "start_from" in e2


def test_retrain_keeps_the_stored_actor_unless_the_new_one_scores_higher(tmp_path):
    from star.learning.pool_run import train_pool
    from star.learning.spec import TransferSpec

    out = tmp_path / "pool"
    transfer = TransferSpec(seeds=[0], fine_tune_seconds=0.0)
    spec = _tiny_spec()
    train_pool(spec, 1024, "fp32", out, P=4, rho=0.5, transfer=transfer)
    before = json.loads((out / "pool.json").read_text())["partitions"]["1"]
    data = (out / before["file"]).read_bytes()
    # the same training again scores the same: the stored actor stays, both recorded
    train_pool(spec, 1024, "fp32", out, P=4, rho=0.5, transfer=transfer, retrain=[1])
    after = json.loads((out / "pool.json").read_text())["partitions"]["1"]
    assert after["file"] == before["file"] and (out / after["file"]).read_bytes() == data
    assert len(after["retrained"]) == 1
    assert after["retrained"][0]["success_rate"] <= before["success_rate"]
    # a retrained seed trains in a fresh run folder (the stored one's holds finished
    # checkpoints a resume would pick up)
    train_pool(spec, 1024, "fp32", out, P=4, rho=0.5, transfer=transfer, retrain=[0])
    assert (out / "train" / "partition_0000" / "retrain" / "fk" / "log.csv").is_file()
    assert len(json.loads((out / "pool.json").read_text())["partitions"]["0"]["retrained"]) == 1
    with pytest.raises(ValueError, match="--retrain"):
        train_pool(spec, 1024, "fp32", out, P=4, rho=0.5, transfer=transfer, retrain=[7])


def test_the_sectors_straight_behind_get_an_inner_band():
    robot = load_robot("drv90l")
    lo, hi = (float(v[0]) for v in robot.joint_limits)
    split, side = split_sectors(robot, 512), wrap_sectors(robot, 512)
    # between the two runs of side sectors, every sector joint 1 cannot point at
    assert sorted(split) == list(range(376, 392))
    assert max(k for k in side if k < 376) == 375 and min(k for k in side if k > 391) == 392
    for b in split.values():
        assert b.r_xy_max == SPLIT_R_XY_M
        assert b.window.lo == lo or b.window.hi == hi
        assert b.window.beyond_rad > SIDE_REACH_RAD and b.window.nearest_rad > 0
    assert split[376].window.lo == lo and split[391].window.hi == hi
    # sectors joint 1 partly points at get none
    assert split_sectors(robot, 16) == {} and split_sectors(load_robot("panda"), 8) == {}


def test_an_inner_env_draws_its_targets_inside_the_band():
    from star.kinematics.task_space import sample_targets
    from star.learning.actor import held_out_tasks
    from star.learning.envs import TorchReachEnv

    robot = load_robot("drv90l")
    env = TorchReachEnv(robot, 512, 380, 4, bank_size=400, r_xy_max=SPLIT_R_XY_M)
    _, held = held_out_tasks(env, 200, 0)
    for xyz in (env.bank.xyz, held.double().numpy()):
        assert (np.hypot(xyz[:, 0], xyz[:, 1]) < SPLIT_R_XY_M).all()
        assert (partition_of(xyz, 512) == 380).all()
    with pytest.raises(ValueError, match="r_xy_max"):
        sample_targets(robot, 512, 380, 10, np.random.default_rng(0), r_xy_max=0.0)
    # the sector's own actor's env: the rest of the sector, beyond the band
    env = TorchReachEnv(robot, 512, 380, 4, bank_size=400, r_xy_min=SPLIT_R_XY_M)
    _, held = held_out_tasks(env, 200, 0)
    for xyz in (env.bank.xyz, held.double().numpy()):
        assert (np.hypot(xyz[:, 0], xyz[:, 1]) >= SPLIT_R_XY_M).all()
        assert (partition_of(xyz, 512) == 380).all()
    for bad in ({"r_xy_min": -0.1}, {"r_xy_min": 0.4, "r_xy_max": 0.3}):
        with pytest.raises(ValueError, match="r_xy_min"):
            sample_targets(robot, 512, 380, 10, np.random.default_rng(0), **bad)


def test_a_transfer_run_trains_an_inner_actor_for_a_split_sector(tmp_path):
    from star.kinematics.task_space import sample_targets
    from star.learning.pool_run import train_pool
    from star.learning.spec import TransferSpec
    from star.pool import WeightPool

    robot = load_robot("panda")
    P = 128
    k = min(split_sectors(robot, P))
    transfer = TransferSpec(seeds=[0, k], fine_tune_seconds=0.5, family_fk_steps=30)
    out = tmp_path / "pool"
    train_pool(_tiny_spec(), 1024, "fp32", out, P=P, rho=0.5, only=[0, k], transfer=transfer)
    pool = WeightPool.load(out)
    assert pool.finished_keys() == [0, k, P + k]
    e = pool.info(P + k)
    assert e["r_xy_max_m"] == SPLIT_R_XY_M and e["trainer"] == "fk+ppo"
    assert e["joint1_window"]["family"] == "side"
    assert "joint1_window" not in pool.info(k)  # the sector's own actor: the whole range
    assert pool.info(k)["r_xy_min_m"] == SPLIT_R_XY_M  # and the targets beyond the band
    assert (out / "train" / f"partition_{k:04d}" / "inner" / "fk" / "log.csv").is_file()
    # the selector sends the sector's near targets to the inner actor
    tar, _ = sample_targets(robot, P, k, 300, np.random.default_rng(1))
    near = np.hypot(tar[:, 0], tar[:, 1]) < SPLIT_R_XY_M
    assert 0 < near.sum() < len(near)
    assert np.array_equal(pool.select(tar), np.where(near, P + k, k))
    # it retrains like a partition, by its key; other keys past P are refused
    train_pool(
        _tiny_spec(),
        1024,
        "fp32",
        out,
        P=P,
        rho=0.5,
        only=[0, k],
        transfer=transfer,
        retrain=[P + k],
    )
    again = WeightPool.load(out).info(P + k)
    # kept (the try recorded beside it) or replaced (the old record kept inside)
    assert len(again.get("retrained", [])) + ("replaced" in again) == 1
    assert again["r_xy_max_m"] == SPLIT_R_XY_M
    with pytest.raises(ValueError, match="inner actor"):
        train_pool(_tiny_spec(), 1024, "fp32", out, P=P, rho=0.5, transfer=transfer, retrain=[P])


def test_the_front_sector_is_where_joint_1_points_from_mid_range():
    """The DRV90L's zero pose, joint 1 in mid-range, reaches into the front sector; for
    both arms it lies across the base from the sectors straight behind it."""
    from star.kinematics.task_space import partition_of
    from star.learning.arm_family import front_sector
    from star.learning.plan import back_seed
    from star.learning.transfer import ring_distance

    robot = load_robot("drv90l")
    q = np.zeros((1, robot.dof))
    q[0, 0] = float(np.mean([v[0] for v in robot.joint_limits]))
    for P in (32, 512):
        assert abs(int(partition_of(robot.fk(q), P)[0]) - front_sector(robot, P)) <= 1
    for name, P in (("drv90l", 512), ("panda", 32), ("panda", 512)):  # with split sectors
        robot = load_robot(name)
        front, back = front_sector(robot, P), back_seed(split_sectors(robot, P), P)
        assert ring_distance(front, [back], P) >= P // 2 - 1, (name, P, front, back)


def test_automatic_seeds_are_the_front_sector_and_the_middle_of_the_split_sectors(tmp_path):
    from star.learning.pool_run import train_pool
    from star.learning.spec import TransferSpec
    from star.pool import WeightPool

    transfer = TransferSpec(fine_tune_seconds=0.5, family_fk_steps=30)  # seeds "auto"
    with pytest.raises(ValueError, match=r"from partitions \[7, 23\], and \[7, 23\] are"):
        train_pool(_tiny_spec(), 1024, "fp32", tmp_path / "a", P=32, rho=0.5, only=[1],
                   transfer=transfer)  # fmt: skip
    out = tmp_path / "b"
    train_pool(_tiny_spec(), 1024, "fp32", out, P=32, rho=0.5, only=[7, 23], transfer=transfer)
    pool = WeightPool.load(out)
    assert pool.meta["transfer"]["seeds"] == [7, 23]
    assert pool.finished_keys() == [7, 23, 32 + 23]
    assert pool.info(23)["r_xy_min_m"] == SPLIT_R_XY_M and "r_xy_min_m" not in pool.info(7)


def test_star_eval_of_an_inner_actor_draws_its_band(tmp_path, monkeypatch):
    import star.deploy.evaluate
    import star.learning.physics
    from conftest import new_pool, random_actor

    robot = load_robot("drv90l")
    pool = new_pool(tmp_path / "pool", robot, P=512, K=4, partitions=[380])
    pool.write_partition(512 + 380, random_actor(robot.dof, 4, 1, 0.1), r_xy_max_m=0.35)
    seen = []
    run = star.learning.physics.run_tasks

    def spy(robot, tar, *rest):
        seen.append(tar)
        return run(robot, tar, *rest)

    monkeypatch.setattr(star.learning.physics, "run_tasks", spy)
    res = star.deploy.evaluate.evaluate_pool(pool, robot, 512 + 380, n_targets=20, max_inferences=1)
    assert res["partition"] == 380 and res["inner_actor_of"] == 380
    assert (np.hypot(seen[0][:, 0], seen[0][:, 1]) < 0.35).all()
    assert (partition_of(seen[0], 512) == 380).all()
    with pytest.raises(Exception, match="inner actor for partition 381"):
        star.deploy.evaluate.evaluate_pool(pool, robot, 512 + 381, n_targets=3)
    # the sector's own actor: the targets the selector sends it, beyond the band
    res = star.deploy.evaluate.evaluate_pool(pool, robot, 380, n_targets=20, max_inferences=1)
    assert res["partition"] == 380 and res["r_xy_min_m"] == 0.35
    assert (np.hypot(seen[1][:, 0], seen[1][:, 1]) >= 0.35).all()
    assert (partition_of(seen[1], 512) == 380).all()


def test_a_retrain_is_judged_on_the_larger_kinematic_check_where_both_have_one():
    from star.learning.store import scores_higher as _scores_higher

    old = {"success_rate": 0.992, "kinematic_success_after": 0.9910}
    # the same 250-task physics score, a higher check on the 4,096 held-out tasks: better
    assert _scores_higher({"success_rate": 0.992, "kinematic_success_after": 0.9950}, old)
    # a lucky physics draw does not beat a lower kinematic check
    assert not _scores_higher({"success_rate": 1.0, "kinematic_success_after": 0.9900}, old)
    # a tie on the check: physics decides; without a check on both: physics alone
    assert _scores_higher({"success_rate": 0.996, "kinematic_success_after": 0.9910}, old)
    assert not _scores_higher({"success_rate": 0.992, "kinematic_success_after": 0.9910}, old)
    assert _scores_higher({"success_rate": 0.996}, old)
    assert not _scores_higher({"success_rate": 0.99, "ppo_kinematic_success": 1.0}, old)


def test_a_kept_record_holds_one_level_of_history():
    from star.learning.store import summary as _summary

    rec = {
        "file": "partition_0001.npz",
        "sha256": "0" * 64,
        "success_rate": 0.99,
        "candidates": [{"partition": 0}],
        "inner": {"file": "partition_0001.inner.npz"},
        "replaced": {"success_rate": 0.98, "replaced": {"success_rate": 0.97}},
        "retrained": [{"success_rate": 0.985}],
        "start_from": {"partition": 0, "joint1_shift_rad": -0.06135923151542565},
    }
    assert _summary(rec) == {
        "success_rate": 0.99,
        "start_from": {"partition": 0, "joint1_shift_rad": -0.0613592},
    }
