"""The training plan (star.learning.plan) and ActorKey: pure functions, no training."""

import pickle
from pathlib import Path

import numpy as np
import pytest

from star.kinematics.robots import load_robot
from star.learning.arm_family import SPLIT_R_XY_M
from star.learning.keys import ActorKey
from star.learning.plan import (
    Sectors,
    back_seed,
    choose_seeds,
    plan_jobs,
    retrain_keys,
    run_dir,
    sectors,
    wanted_keys,
)
from star.learning.spec import TrainSpec, TransferSpec
from star.learning.transfer import wave_parents

OUT = Path("/pool")


def _spec(**kw):
    return TrainSpec(robot="panda", K=5, trainer="fk", **kw)


def test_actor_keys_sort_and_number_as_the_pool_does():
    keys = [ActorKey(3, inner=True), ActorKey(5), ActorKey(1, inner=True), ActorKey(0)]
    assert sorted(keys) == [ActorKey(0), ActorKey(5), ActorKey(1, True), ActorKey(3, True)]
    assert [k.pool_key(8) for k in sorted(keys)] == [0, 5, 9, 11]  # i, then P + i
    assert all(ActorKey.from_pool_key(k.pool_key(8), 8) == k for k in keys)
    assert str(ActorKey(3)) == "partition 3"
    assert str(ActorKey(3, True)) == "partition 3's inner actor"
    with pytest.raises(ValueError):
        ActorKey(8).pool_key(8)
    with pytest.raises(ValueError):
        ActorKey.from_pool_key(16, 8)


def test_without_transfer_every_actor_trains_from_scratch():
    keys = wanted_keys(4, None, ())
    jobs = plan_jobs(_spec(), 4, keys, OUT)
    assert list(jobs) == [ActorKey(i) for i in range(4)]
    assert all(j.kind == "train" and j.after == () and j.spec == _spec() for j in jobs.values())
    assert jobs[ActorKey(2)].run_dir == "/pool/train/partition_0002"


def test_by_transfer_each_partition_waits_for_its_wave_parents_and_the_seeds():
    transfer = TransferSpec(seeds=[0, 4], fine_tune_seconds=7.0, seed_trainer="ppo")
    jobs = plan_jobs(_spec(), 8, wanted_keys(8, None, ()), OUT, transfer, [0, 4], rho=0.9)
    parents = wave_parents(8, [0, 4])
    for k, job in jobs.items():
        if k.partition in (0, 4):  # the seeds: in full, by the seed trainer
            assert job.kind == "train" and job.after == () and job.spec.trainer == "ppo"
        else:
            starts = sorted(set(parents[k.partition]) | {0, 4})
            assert job.kind == "transfer" and job.spec.trainer == "fk"
            assert job.after == tuple(ActorKey(j) for j in starts)
            assert (job.rho, job.fine_tune_seconds) == (0.9, 7.0)
            assert job.sources == {}  # the driver fills them in once `after` is stored


def test_family_sectors_and_inner_actors_train_in_their_window():
    where = Sectors(family=frozenset({22, 25}), split=frozenset({23, 24}))
    transfer = TransferSpec(seeds=[23, 24], fine_tune_seconds=5.0, family_fk_steps=300)
    keys = wanted_keys(32, [21, 22, 23, 24, 25, 26], where.split)
    assert keys[-2:] == [ActorKey(23, True), ActorKey(24, True)]
    jobs = plan_jobs(_spec(), 32, keys, OUT, transfer, [23, 24], where, rho=0.95)
    for k in (ActorKey(22), ActorKey(25), ActorKey(23, True), ActorKey(24, True)):
        fam = jobs[k].spec
        assert jobs[k].kind == "train" and fam.trainer == "fk+ppo"
        assert fam.fk.max_steps == 300 and fam.ppo.max_seconds == 5.0
        assert fam.ppo.stop_success == 0.95
    assert jobs[ActorKey(22)].after == ()
    assert jobs[ActorKey(23, True)].after == (ActorKey(23),)  # stored beside its sector's
    assert jobs[ActorKey(23, True)].run_dir == "/pool/train/partition_0023/inner"
    # 21 starts from 22 (a family sector, one step nearer a seed) and from the seeds
    assert jobs[ActorKey(21)].after == (ActorKey(22), ActorKey(23), ActorKey(24))
    # a split sector's own actor is trained and measured beyond its inner actor's band,
    # every other actor on its whole sector (or band)
    for k, job in jobs.items():
        own_of_split = not k.inner and k.partition in where.split
        assert job.spec.r_xy_min == (SPLIT_R_XY_M if own_of_split else None), k
    assert "r_xy_min" not in _spec().to_dict()  # pools' recorded configs stay as they were
    assert jobs[ActorKey(23)].spec.to_dict()["r_xy_min"] == SPLIT_R_XY_M


def test_the_plan_is_a_pure_function_and_its_jobs_travel():
    transfer = TransferSpec(seeds=[0])
    a = plan_jobs(_spec(), 8, wanted_keys(8, None, ()), OUT, transfer, [0])
    b = plan_jobs(_spec(), 8, wanted_keys(8, None, ()), OUT, transfer, [0])
    assert a == b
    job = a[ActorKey(3)]
    assert pickle.loads(pickle.dumps(job)) == job


def test_a_retrain_runs_in_its_own_folder():
    redo = {ActorKey(2), ActorKey(3, True)}
    assert run_dir(OUT, ActorKey(2), redo) == "/pool/train/partition_0002/retrain"
    assert run_dir(OUT, ActorKey(3, True), redo) == "/pool/train/partition_0003/inner/retrain"
    assert run_dir(OUT, ActorKey(3), redo) == "/pool/train/partition_0003"


def test_wanted_keys_check_only():
    assert wanted_keys(4, [2, 1, 2], ()) == [ActorKey(1), ActorKey(2)]
    with pytest.raises(ValueError, match=r"--only partitions must be in \[0, 4\)"):
        wanted_keys(4, [4], ())


def test_automatic_seeds_skip_family_sectors_and_good_sectors():
    scores = np.array([1.0, 0.9, 0.2, 0.5, 0.1])
    assert choose_seeds(scores, (), 0.95) == [0, 4]
    assert choose_seeds(scores, {4}, 0.95) == [0, 2]  # 4 trains on its own
    assert choose_seeds(scores, (), 0.05) == [0]  # every sector carries over well enough


def test_the_back_seed_is_the_middle_of_the_sectors_behind_the_base():
    assert back_seed(frozenset(), 32) is None
    assert back_seed({23, 24, 25}, 32) == 24
    assert back_seed({23, 24}, 32) == 23  # a tie: the lower one
    assert back_seed({30, 31, 0, 1, 2}, 32) == 0  # round the ring's end
    assert back_seed(set(range(4)), 4) == 0
    robot = load_robot("panda")
    where = sectors(_spec(), robot, 32, TransferSpec())
    assert back_seed(where.split, 32) == 23


def test_sectors_and_retrain_keys_from_the_arm():
    robot = load_robot("panda")
    transfer = TransferSpec()
    where = sectors(_spec(), robot, 32, transfer)
    assert where == Sectors(frozenset({22, 25}), frozenset({23, 24}))
    assert sectors(_spec(), robot, 32, None) == Sectors()
    assert sectors(_spec(arm_families=False), robot, 32, transfer) == Sectors()
    assert sectors(_spec(), robot, 1, transfer) == Sectors()
    fam = {ActorKey(22), ActorKey(25), ActorKey(23, True), ActorKey(24, True)}
    assert retrain_keys("families", _spec(), robot, 32) == fam
    assert retrain_keys([1, 32 + 23], _spec(), robot, 32) == {ActorKey(1), ActorKey(23, True)}
    with pytest.raises(ValueError, match="--retrain takes"):
        retrain_keys([32 + 1], _spec(), robot, 32)  # sector 1 has no inner actor
    with pytest.raises(ValueError, match="needs the arm families"):
        retrain_keys("families", _spec(arm_families=False), robot, 32)
