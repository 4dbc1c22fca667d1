"""The Ray backend (star.learning.ray_backend) on a local Ray instance of 2 CPUs, loopback
only: the same pool as the process backend, a killed worker retried, a failing job
reported and not retried, another star refused, a killed driver resumed.

Ray is an optional extra (pip install ".[ray]"); without it these tests skip."""

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest

ray = pytest.importorskip("ray", reason='Ray is an optional extra: pip install ".[ray]"')

from star.learning.fk_trainer import FKConfig  # noqa: E402
from star.learning.jobs import Job, run_job  # noqa: E402
from star.learning.keys import ActorKey  # noqa: E402
from star.learning.plan import plan_jobs, wanted_keys  # noqa: E402
from star.learning.pool_run import open_pool, train_pool  # noqa: E402
from star.learning.ray_backend import RayBackend  # noqa: E402
from star.learning.runner import JobsFailed, run_jobs  # noqa: E402
from star.learning.spec import TrainSpec, default_ppo_config, default_reach_config  # noqa: E402
from star.learning.store import ResultStore  # noqa: E402

TESTS = Path(__file__).resolve().parent
# driver and workers vouched the same star: this tree may be edited while the tests run,
# which would change the source hash between them (star.learning.jobs.star_version)
SAME = {"STAR_VERSION": "0.1.0+tests"}
LIMIT_S = 240  # each test's bound (no pytest-timeout in the test extra)


@pytest.fixture(autouse=True)
def _bounded():
    def expired(signum, frame):
        raise TimeoutError(f"a Ray test ran past {LIMIT_S} s")

    old = signal.signal(signal.SIGALRM, expired)
    signal.alarm(LIMIT_S)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, old)


@pytest.fixture(scope="module")
def local_ray():
    """One local instance for the module (2 CPUs, no dashboard); its workers can import
    this module (the test job functions below)."""
    before = os.environ.get("STAR_VERSION")
    os.environ.update(SAME)  # this process's drivers, and every worker (started from it)
    path = os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])
    ray.init(
        num_cpus=2,
        include_dashboard=False,
        _node_ip_address="127.0.0.1",  # loopback only
        runtime_env={"env_vars": {"PYTHONPATH": path, "OMP_NUM_THREADS": "1", **SAME}},
    )
    yield ray.get_runtime_context().gcs_address
    ray.shutdown()
    if before is None:
        del os.environ["STAR_VERSION"]
    else:
        os.environ["STAR_VERSION"] = before


def _fk_spec():
    """An FK partition of about a second."""
    return TrainSpec(
        robot="panda",
        K=6,
        trainer="fk",
        reach=default_reach_config(),
        fk=FKConfig(max_steps=30, eval_every=10, eval_targets=64),
        eval_targets=5,
        bank_size=2000,
    )


def _ppo_spec():
    ppo = default_ppo_config()
    ppo.batch_size, ppo.num_steps, ppo.eval_targets = 240, 15, 64
    ppo.max_iterations = 3
    return replace(_fk_spec(), trainer="ppo", ppo=ppo)


def _sha(pool):
    return [pool.info(i)["sha256"] for i in pool.finished()]


def test_a_batched_pool_on_ray_is_the_process_backends(tmp_path, local_ray):
    """--batch on Ray: each task trains its batch's PPO runs together, as a worker
    process does (two slots each way, so the batches are the same)."""
    spec, kw = _ppo_spec(), dict(P=4, rho=0.5, transfer=None, workers=2, batch=2)
    a = train_pool(spec, 1024, "fp32", tmp_path / "process", **kw)
    b = train_pool(spec, 1024, "fp32", tmp_path / "ray", backend="ray", address=local_ray, **kw)
    assert a.is_complete() and b.is_complete()
    assert _sha(a) == _sha(b)
    assert all(b.info(i)["ppo_iterations"] == 3 for i in b.finished())


def test_ray_stores_the_same_pool_as_the_process_backend(tmp_path, local_ray):
    for spec in (_fk_spec(), _ppo_spec()):
        name = spec.trainer
        a = train_pool(spec, 1024, "fp32", tmp_path / f"{name}-serial", P=2, rho=0.5)
        b = train_pool(spec, 1024, "fp32", tmp_path / f"{name}-ray", P=2, rho=0.5, backend="ray")
        assert a.is_complete() and b.is_complete()
        assert _sha(a) == _sha(b)


# ---- job functions the tests' Ray workers run (they import this module)


def kill_worker_once(job: Job):
    """Partition 1's first try kills its own worker process mid-job (SIGKILL)."""
    marker = Path(job.run_dir) / f"killed-{job.key.partition}"
    if job.key.partition == 1 and not marker.exists():
        marker.parent.mkdir(parents=True, exist_ok=True)
        marker.write_text("")
        os.kill(os.getpid(), signal.SIGKILL)
    _count(job)
    return run_job(job)


def raise_on_partition_2(job: Job):
    _count(job)
    if job.key.partition == 2:
        raise ValueError("a job's own bug")
    return run_job(job)


def kill_worker_always(job: Job):
    _count(job)
    if job.key.partition == 3:
        os.kill(os.getpid(), signal.SIGKILL)
    return run_job(job)


def _count(job: Job):
    with open(Path(job.run_dir) / "tries", "a") as f:
        f.write(f"{job.key.partition}\n")


def _tries(run_dir):
    return [int(x) for x in (Path(run_dir) / "tries").read_text().split()]


def _run(tmp_path, fn, P=4, max_retries=3):
    run_dir = tmp_path / "runs"
    run_dir.mkdir()
    spec = _fk_spec()
    from star.kinematics.robots import load_robot

    pool = open_pool(
        spec, 1024, "fp32", tmp_path / "pool", P, 0.5, load_robot("panda"), "t", None, None
    )
    jobs = {
        k: replace(j, run_dir=str(run_dir))
        for k, j in plan_jobs(spec, P, wanted_keys(P, None, ()), tmp_path).items()
    }
    store = ResultStore(pool, time.monotonic(), P, set())
    backend = RayBackend(fn=fn, max_retries=max_retries)
    try:
        run_jobs(jobs, backend, store)
    finally:
        backend.close()
    return pool, store, run_dir


def test_a_killed_worker_is_retried_and_nothing_is_lost_or_trained_twice(tmp_path, local_ray):
    pool, store, run_dir = _run(tmp_path, kill_worker_once)
    assert (run_dir / "killed-1").exists()  # it did die once
    assert pool.is_complete()
    assert len(store.stored) == 4  # each partition stored once
    assert sorted(_tries(run_dir)) == [0, 1, 2, 3]  # and trained to the end once


def test_a_job_that_raises_is_reported_by_name_not_retried(tmp_path, local_ray):
    with pytest.raises(JobsFailed) as exc:
        _run(tmp_path, raise_on_partition_2)
    assert "partition 2 failed: raised ValueError: a job's own bug (not retried" in str(exc.value)
    assert sorted(_tries(tmp_path / "runs")) == [0, 1, 2, 3]  # partition 2 tried once
    pool = open_pool(_fk_spec(), 1024, "fp32", tmp_path / "pool", 4, 0.5, _panda(), "t", None, None)
    assert pool.finished() == [0, 1, 3]  # every other partition stored


def test_a_worker_that_keeps_dying_is_reported_after_its_retries(tmp_path, local_ray):
    with pytest.raises(JobsFailed) as exc:
        _run(tmp_path, kill_worker_always, max_retries=1)
    assert "partition 3 failed: its worker died on each of 2 tries" in str(exc.value)
    assert _tries(tmp_path / "runs").count(3) == 2


def test_a_worker_running_another_star_is_refused(tmp_path, local_ray):
    from star.learning.runner import JobFailed

    backend = RayBackend()
    job = Job(ActorKey(0), 2, _fk_spec())
    backend._task = ray.remote(num_cpus=1, max_retries=0, retry_exceptions=False)(run_job)
    ref = backend._task.remote(replace(job, star_version="0.0.1+0123456789ab"))
    backend._running[ref] = job
    with pytest.raises(
        JobFailed,
        match=r"refused: this worker runs star 0\.1\.0\+tests, the driver star 0\.0\.1\+0123",
    ):
        backend.wait()
    backend.close()


def _panda():
    from star.kinematics.robots import load_robot

    return load_robot("panda")


def _train_cmd(out, address):
    return [
        sys.executable, "-m", "star", "train", "--robot", "panda", "--budget", "2048",
        "--precision", "fp32", "--partitions", "6", "--no-transfer", "--trainer", "fk",
        "--hidden", "6", "--fk-steps", "300", "--eval-targets", "5", "--bank-size", "2000",
        "--rho", "0.5", "--backend", "ray", "--address", address, "--out", str(out),
    ]  # fmt: skip


def test_a_killed_driver_restarted_continues_training_nothing_twice(tmp_path, local_ray):
    out = tmp_path / "pool"
    env = {**os.environ, "OMP_NUM_THREADS": "1", **SAME}
    log = open(tmp_path / "first.log", "w")
    first = subprocess.Popen(_train_cmd(out, local_ray), env=env, stderr=log)
    deadline = time.monotonic() + 120
    stored: dict[str, str] = {}
    while time.monotonic() < deadline and first.poll() is None:
        if (out / "pool.json").is_file():
            parts = json.loads((out / "pool.json").read_text())["partitions"]
            stored = {k: v["sha256"] for k, v in parts.items()}
            if stored:
                break
        time.sleep(0.2)
    first.send_signal(signal.SIGKILL)
    first.wait(30)
    log.close()
    assert 0 < len(stored) < 6, (tmp_path / "first.log").read_text()[-3000:]
    parts = json.loads((out / "pool.json").read_text())["partitions"]
    kept = {k: v["sha256"] for k, v in parts.items()}
    second = subprocess.run(
        _train_cmd(out, local_ray), env=env, capture_output=True, text=True, timeout=180
    )
    assert second.returncode == 0, second.stderr[-2000:]
    meta = json.loads((out / "pool.json").read_text())
    assert len(meta["partitions"]) == 6
    for k, sha in kept.items():  # the stored ones untouched
        assert meta["partitions"][k]["sha256"] == sha
    trained = [
        ln
        for ln in second.stderr.splitlines()
        if ln.startswith("star train: partition") and " stored (" in ln
    ]
    assert len(trained) == 6 - len(kept)  # only the rest trained


# ---- the baselines' training and the Fig. 3 sweep through the same backend choice


def _network(path):
    from star.paper.baselines.storage import load_network

    layers, meta = load_network(path)
    where = ("seconds", "created_unix", "command")  # when and how it was asked for
    return layers, {k: v for k, v in meta.items() if k not in where}


def test_a_baseline_trained_on_ray_is_the_one_trained_here(tmp_path, local_ray):
    # a user's arm file (its bytes travel with the task), the cheapest kind, 2 steps
    import shutil

    import numpy as np

    from star.paper.baselines.training import main
    from star.paths import models_dir

    arm = tmp_path / "my_arm.xml"
    shutil.copy(models_dir() / "panda.xml", arm)
    common = ["--robot", str(arm), "--kind", "abs-p0of32", "--steps", "2", "--hidden", "8"]
    assert main([*common, "--out", str(tmp_path / "here")]) == 0
    assert main([*common, "--backend", "ray", "--out", str(tmp_path / "ray")]) == 0
    (a, meta_a), (b, meta_b) = (
        _network(next((tmp_path / d).glob("*-abs-p0of32.npz"))) for d in ("here", "ray")
    )
    assert len(a) == len(b) == 5
    for (Wa, ba), (Wb, bb) in zip(a, b, strict=True):
        assert np.array_equal(Wa, Wb) and np.array_equal(ba, bb)
    assert meta_a == meta_b


def _fk_sweep(out, *extra):
    cmd = [
        sys.executable, str(TESTS.parent / "experiments" / "fig3" / "fk_sweep.py"),
        "--out", str(out), "--setups", "drv90l-5dof", "--widths", "4", "8", "--steps", "3",
    ]  # fmt: skip
    env = {**os.environ, "OMP_NUM_THREADS": "1", **SAME}
    done = subprocess.run([*cmd, *extra], env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    doc = json.loads(out.read_text())
    points = {p["K"]: {k: v for k, v in p.items() if k != "train_seconds"} for p in doc["points"]}
    return points, doc["commands"]


def test_fig3_fk_sweep_points_on_ray_are_the_ones_trained_here(tmp_path, local_ray):
    here, cmd_here = _fk_sweep(tmp_path / "here.json")
    there, cmd_there = _fk_sweep(tmp_path / "ray.json", "--backend", "ray", "--address", local_ray)
    assert sorted(here) == [4, 8] and here == there
    # where it ran is not recorded: the same command line apart from --out
    assert cmd_here[0].replace("here.json", "ray.json") == cmd_there[0]


def test_fig3_ppo_sweep_on_ray_records_its_finished_pools_as_here(tmp_path, local_ray):
    # finished one-partition pools (written here, the sweep's own are not in the repository):
    # nothing to train, the records the same either way
    from conftest import new_pool, random_actor
    from star.kinematics.robots import load_robot

    robot = load_robot("drv90l-5dof", floor=None)
    for K in (64, 256):
        pool = new_pool(tmp_path / "pools" / f"drv90l-5dof-K{K}", robot, P=1, K=K)
        measured = {"success_one_shot": 0.5, "median_distance_m": 0.01, "train_seconds": 1.0}
        pool.write_partition(0, random_actor(5, K, 0, 0.1), success_rate=0.6, **measured)
    script = str(TESTS.parent / "experiments" / "fig3" / "ppo_sweep.py")
    env = {**os.environ, "OMP_NUM_THREADS": "1", **SAME}
    docs = []
    for name, extra in (("here", []), ("ray", ["--backend", "ray", "--address", local_ray])):
        out = tmp_path / f"{name}.json"
        where = ["--pools", str(tmp_path / "pools"), "--setups", "drv90l-5dof"]
        cmd = [sys.executable, script, "--out", str(out), *where, *extra]
        done = subprocess.run(
            cmd, env=env, cwd=TESTS.parent, capture_output=True, text=True, timeout=60
        )
        assert done.returncode == 0, done.stderr[-2000:]
        docs.append(json.loads(out.read_text())["points"])
    assert [p["K"] for p in docs[0]] == [64, 256] and docs[0] == docs[1]
