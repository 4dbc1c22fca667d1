"""The job runner (star.learning.runner) and the result store (star.learning.store) on a
real pool, with a backend that makes random actors instead of training."""

from dataclasses import replace

import pytest

from conftest import new_pool, random_actor
from star.kinematics.robots import load_robot
from star.learning.jobs import JobResult
from star.learning.keys import ActorKey
from star.learning.plan import plan_jobs, wanted_keys
from star.learning.runner import run_jobs
from star.learning.spec import TrainSpec, TransferSpec
from star.learning.store import ResultStore, stored_keys

K = 5


class FakeBackend:
    """Runs nothing: each job's actor is random (seeded by its key), its record names
    what the job was given. Records the order of submission and the most at once."""

    def __init__(self, robot, slots=1):
        self.robot, self.slots = robot, slots
        self.queue, self.submitted, self.most = [], [], 0

    def submit(self, job):
        self.queue.append(job)
        self.submitted.append(job)
        self.most = max(self.most, len(self.queue))

    def wait(self):
        out, submitted = [], self.queue.pop(0)
        for job in submitted.batch or (submitted,):  # a batch's jobs, or the one job
            seed = job.key.pool_key(job.P)
            record = {"success_rate": 0.5, "train_seconds": 0.0, "sources": sorted(job.sources)}
            if job.key.inner:
                record["r_xy_max_m"] = 0.3
            out.append(JobResult(job.key, random_actor(self.robot.dof, K, seed), record))
        return out

    def close(self):
        pass


@pytest.fixture(scope="module")
def robot():
    return load_robot("panda")


def _spec():
    return TrainSpec(robot="panda", K=K, trainer="fk")


def _ppo_spec():
    """The "star" preset's PPO (its jobs train batched); nothing here runs it."""
    from star.learning.spec import default_ppo_config, default_reach_config

    return TrainSpec("panda", K, reach=default_reach_config(), ppo=default_ppo_config())


def _store(pool, redo=()):
    return ResultStore(pool, 0.0, pool.P, set(redo))


def test_a_serial_run_goes_lowest_ready_key_first(tmp_path, robot):
    pool = new_pool(tmp_path / "p", robot, 8, K, partitions=[0])
    jobs = plan_jobs(_spec(), 8, wanted_keys(8, None, ()), tmp_path, TransferSpec(), [0])
    backend = FakeBackend(robot)
    run_jobs(jobs, backend, _store(pool))
    # the order the process-less runs always stored a P = 8 transfer pool in
    assert [j.key.partition for j in backend.submitted] == [1, 2, 3, 7, 6, 5, 4]
    assert pool.is_complete()
    # a transfer job was handed its starts' stored actors; the pool got what came back
    assert pool.info(4)["sources"] == [0, 3, 5]
    assert pool.info(1)["sources"] == [0]


def test_no_more_jobs_run_at_once_than_the_backend_has_slots(tmp_path, robot):
    pool = new_pool(tmp_path / "p", robot, 8, K)
    jobs = plan_jobs(_spec(), 8, wanted_keys(8, None, ()), tmp_path)
    backend = FakeBackend(robot, slots=3)
    run_jobs(jobs, backend, _store(pool))
    assert backend.most == 3 and pool.is_complete()


def test_batched_jobs_go_evenly_to_the_free_slots_and_store_what_one_at_a_time_stores(
    tmp_path, robot
):
    plain = new_pool(tmp_path / "a", robot, 8, K)
    jobs = plan_jobs(_ppo_spec(), 8, wanted_keys(8, None, ()), tmp_path)  # all ready at once
    run_jobs(jobs, FakeBackend(robot, slots=2), _store(plain))
    pool = new_pool(tmp_path / "b", robot, 8, K)
    backend = FakeBackend(robot, slots=2)
    run_jobs(jobs, backend, _store(pool), batch=3)
    # 8 ready, 2 slots of at most 3: 3 + 3 first (evenly: ceil(6 / 2)), then the last 2
    # one per slot as each frees (a share left for the slot still busy)
    sizes = [len(j.batch) or 1 for j in backend.submitted]
    assert sizes == [3, 3, 1, 1] and backend.most == 2
    assert pool.is_complete()
    assert [pool.actor(i)[0][0].tobytes() for i in range(8)] == [
        plain.actor(i)[0][0].tobytes() for i in range(8)
    ]


def test_a_batch_leaves_a_busy_slot_its_share():
    """15 batchable actors ready while one of two slots is free: the free slot takes
    half of them, and the rest wait for the other slot (not 15 on one, none on the other)."""
    from star.learning.runner import _groups

    keys = [ActorKey(i, inner=True) for i in range(15)]
    (first,) = _groups(keys, keys, 1, 16, None, 2)
    assert first == keys[:8]
    assert _groups(keys[8:], keys[8:], 1, 16, None, 2) == [keys[8:12]]  # and so on
    assert _groups(keys, keys, 2, 16, None, 2) == [keys[:8], keys[8:]]


def test_only_ppo_jobs_that_train_batched_are_batched(tmp_path, robot):
    """FK jobs, transfer jobs and a critic's PPO go one each (a batch would only make
    their results land later)."""
    from star.learning.ppo import PPOConfig

    critic = replace(_ppo_spec(), ppo=PPOConfig())  # the paper's: a critic
    for spec, transfer in ((_spec(), None), (critic, None), (_ppo_spec(), TransferSpec())):
        pool = new_pool(tmp_path / f"p{len(list(tmp_path.iterdir()))}", robot, 8, K,
                        partitions=[0])  # fmt: skip
        seeds = [0] if transfer else ()
        jobs = plan_jobs(spec, 8, wanted_keys(8, None, ()), tmp_path, transfer, seeds)
        backend = FakeBackend(robot, slots=2)
        run_jobs(jobs, backend, _store(pool), batch=4)
        assert all(not j.batch for j in backend.submitted) and pool.is_complete()


def test_seeds_go_alone_so_that_transfer_jobs_are_not_held_back(tmp_path, robot):
    pool = new_pool(tmp_path / "p", robot, 8, K)
    plan = plan_jobs(_ppo_spec(), 8, wanted_keys(8, None, ()), tmp_path, TransferSpec(), [0, 4])
    backend = FakeBackend(robot, slots=1)  # one slot: the two seeds would share a batch
    run_jobs(plan, backend, _store(pool), batch=4)
    assert [len(j.batch) for j in backend.submitted[:2]] == [0, 0]  # seeds 0 and 4, alone
    assert pool.is_complete()


def test_the_seeds_start_before_lower_keys_that_nothing_waits_for(tmp_path, robot):
    """Family sectors are ready at once too, and their keys may be lower than a seed's;
    every transfer job waits for the seeds, and one (sector 2) for family sector 1, so the
    seeds take the free slots first."""
    from star.learning.plan import Sectors

    where = Sectors(family=frozenset({1, 3}), split=frozenset())
    pool = new_pool(tmp_path / "p", robot, 8, K)
    plan = plan_jobs(_ppo_spec(), 8, wanted_keys(8, None, ()), tmp_path, TransferSpec(),
                     [0, 5], where)  # fmt: skip
    backend = FakeBackend(robot, slots=2)
    run_jobs(plan, backend, _store(pool), batch=4)
    assert [j.key.partition for j in backend.submitted[:2]] == [0, 5]
    assert pool.is_complete()


def test_a_failed_batch_fails_each_of_its_actors(tmp_path, robot):
    from star.learning.jobs import JobFailed
    from star.learning.runner import JobsFailed

    class FailingBatches(FakeBackend):
        def wait(self):
            job = self.queue[0]
            if job.batch:
                self.queue.pop(0)
                raise JobFailed(job.key, "its worker died")
            return super().wait()

    pool = new_pool(tmp_path / "p", robot, 4, K)
    jobs = plan_jobs(_ppo_spec(), 4, wanted_keys(4, None, ()), tmp_path)
    with pytest.raises(JobsFailed) as err:
        run_jobs(jobs, FailingBatches(robot, slots=1), _store(pool), batch=2)
    assert sorted(f.key.partition for f in err.value.failed) == [0, 1, 2, 3]


def test_an_inner_actor_is_stored_after_its_sector(tmp_path, robot):
    pool = new_pool(tmp_path / "p", robot, 4, K)
    keys = wanted_keys(4, None, {2})
    jobs = plan_jobs(_spec(), 4, keys, tmp_path, TransferSpec(seeds=[0, 1, 2, 3]), [0, 1, 2, 3])
    run_jobs(jobs, FakeBackend(robot), _store(pool))
    assert stored_keys(pool) == set(keys)
    assert pool.finished_keys() == [0, 1, 2, 3, 4 + 2]  # the pool's own numbering
    assert pool.info(6)["r_xy_max_m"] == 0.3


def test_a_start_neither_stored_nor_asked_for_is_an_error(tmp_path, robot):
    pool = new_pool(tmp_path / "p", robot, 8, K)
    jobs = plan_jobs(_spec(), 8, wanted_keys(8, [1], ()), tmp_path, TransferSpec(), [0])
    with pytest.raises(ValueError, match=r"partition 1 starts from partition\(s\) \[0\]"):
        run_jobs(jobs, FakeBackend(robot), _store(pool))


def test_stored_actors_are_skipped_unless_retrained(tmp_path, robot):
    pool = new_pool(tmp_path / "p", robot, 4, K, partitions=[0, 1, 2, 3])
    for i in range(4):
        pool.info(i)["success_rate"] = 0.4  # the random stand-ins below score 0.5
    redo = {ActorKey(0)}
    jobs = plan_jobs(_spec(), 4, wanted_keys(4, None, ()), tmp_path, TransferSpec(), [0], rho=1)
    backend = FakeBackend(robot)
    store = _store(pool, redo)
    run_jobs(jobs, backend, store)
    assert [j.key for j in backend.submitted] == [ActorKey(0)]
    assert pool.info(0)["success_rate"] == 0.5 and pool.info(0)["replaced"]["success_rate"] == 0.4
    assert store.redo == set()


def _tiny_ppo_spec():
    """A PPO spec of a few seconds a partition: the "star" preset (alpha adaptation on),
    16 environments, 3 iterations."""
    from star.learning.spec import default_ppo_config, default_reach_config

    ppo = default_ppo_config()
    ppo.batch_size, ppo.num_steps, ppo.eval_targets = 240, 15, 64  # 16 envs, groups of 8
    ppo.max_iterations = 3
    return TrainSpec(
        robot="panda",
        K=6,
        trainer="ppo",
        reach=default_reach_config(),
        ppo=ppo,
        eval_targets=5,
        bank_size=2000,
    )


def test_a_batch_of_ppo_jobs_trains_each_like_its_own_job(tmp_path):
    """run_job on a batch: every job's steps, the PPO runs batched; each actor measured
    in physics with its own record, as a job alone records it."""
    from star.learning.jobs import Job, batch_of, run_job

    spec = _tiny_ppo_spec()
    jobs = [Job(ActorKey(i), 4, spec, run_dir=str(tmp_path / f"p{i}")) for i in (1, 3)]
    results = run_job(batch_of(jobs))
    assert [r.key for r in results] == [ActorKey(1), ActorKey(3)]
    (alone,) = run_job(jobs[0])
    for res in results:
        assert res.record["ppo_iterations"] == 3 and res.record["trainer"] == "ppo"
        assert set(res.record) == set(alone.record)
        assert (tmp_path / f"p{res.key.partition}" / "ppo" / "log.csv").is_file()
    assert _weights(results[0].layers) != _weights(results[1].layers)


def _weights(layers):
    import hashlib

    h = hashlib.sha256()
    for W, b in layers:
        h.update(W.tobytes() + b.tobytes())
    return h.hexdigest()


def test_a_ppo_job_is_a_pure_function_of_its_job():
    # PPO's alpha adaptation used to write into spec.reach, which every job of a process
    # shares: the second run of the same Job started from the alpha the first ended with
    from star.learning.jobs import Job, run_job

    spec = _tiny_ppo_spec()
    alpha = spec.reach.alpha
    job = Job(ActorKey(1), 4, spec)
    (first,), (second,) = run_job(job), run_job(job)
    assert spec.reach.alpha == alpha
    assert _weights(first.layers) == _weights(second.layers)


def test_one_worker_and_two_store_the_same_ppo_pool(tmp_path):
    from star.learning.pool_run import train_pool

    pools = [
        train_pool(_tiny_ppo_spec(), 1024, "fp32", tmp_path / f"w{w}", P=2, rho=0.5, workers=w)
        for w in (1, 2)
    ]
    sha = [[p.info(i)["sha256"] for i in range(2)] for p in pools]
    assert sha[0] == sha[1]


def test_a_user_arm_file_travels_in_the_job(tmp_path):
    # a worker on another machine cannot read the driver's files: portable() carries the
    # arm file's bytes, the worker writes them to a temporary folder and loads them there
    import shutil

    import numpy as np

    from star.learning.jobs import Job, _arrived, portable, star_version
    from star.paths import models_dir

    arm = tmp_path / "my_arm.xml"
    shutil.copy(models_dir() / "panda.xml", arm)
    ref = load_robot(str(arm)).ref
    job = portable(Job(ActorKey(0), 2, TrainSpec(robot=ref, K=K)))
    assert job.robot_file is not None and job.robot_file.name == "my_arm.xml"
    assert job.star_version == star_version()
    want = load_robot(ref).fk(np.zeros((1, 7)))
    arm.unlink()  # not on the worker's machine
    there = _arrived(job)
    assert there.spec.robot != ref and there.robot_file is None
    assert np.array_equal(load_robot(there.spec.robot).fk(np.zeros((1, 7))), want)
    bad = replace(job.robot_file, data=job.robot_file.data + b" ")
    with pytest.raises(ValueError, match="do not match their sha256"):
        _arrived(replace(job, robot_file=bad))
    with pytest.raises(RuntimeError, match=r"this worker runs star .*, the driver star 0\.0\.0"):
        _arrived(replace(job, star_version="0.0.0"))


def test_the_ray_backend_without_ray_says_how_to_install_it(monkeypatch):
    import sys

    from star.learning.runner import backend_for

    monkeypatch.setitem(sys.modules, "ray", None)  # import ray fails
    with pytest.raises(ValueError, match=r'pip install "\.\[ray\]"'):
        backend_for(2, "ray")
    with pytest.raises(ValueError, match="--address is for --backend ray"):
        backend_for(1, "process", "HEAD:6379")
