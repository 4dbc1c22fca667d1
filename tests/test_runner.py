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
        job = self.queue.pop(0)
        seed = job.key.pool_key(job.P)
        record = {"success_rate": 0.5, "train_seconds": 0.0, "sources": sorted(job.sources)}
        if job.key.inner:
            record["r_xy_max_m"] = 0.3
        return [JobResult(job.key, random_actor(self.robot.dof, K, seed), record)]

    def close(self):
        pass


@pytest.fixture(scope="module")
def robot():
    return load_robot("panda")


def _spec():
    return TrainSpec(robot="panda", K=K, trainer="fk")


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
    first, second = run_job(job), run_job(job)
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
