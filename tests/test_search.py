"""Partition search (Algorithm 1) and the resumable `star train` run."""

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace

import pytest

from star.learning.fk_trainer import FKConfig
from star.learning.pool_run import train_pool
from star.learning.search import next_candidate, prior_bounds
from star.learning.spec import TrainSpec
from star.pool import PoolError, WeightPool


def _search(oracle, start=1, records=(), max_P=4096):
    """Drive next_candidate like run_search does; returns (answer, tried)."""
    recs = list(records)
    tried = []
    while True:
        fail, ok = prior_bounds(recs, "panda", 100, "fp32", "ppo")
        P = next_candidate(fail, ok, start, max_P)
        if P is None:
            return ok, tried
        tried.append(P)
        recs.append(
            {
                "robot": "panda",
                "budget_bytes": 100,
                "precision": "fp32",
                "trainer": "ppo",
                "P": P,
                "accepted": oracle(P),
            }
        )


@pytest.mark.parametrize("need", [1, 2, 16, 128, 1024])
def test_search_finds_smallest_power_of_two(need):
    ans, tried = _search(lambda P: P >= need)
    assert ans == need
    assert len(tried) == len(set(tried))  # nothing evaluated twice
    assert len(tried) <= 2 * 11 + 1


def test_search_starts_high_and_comes_down():
    ans, tried = _search(lambda P: P >= 8, start=64)
    assert ans == 8 and tried == [64, 8, 2, 4]  # success at 64 decreases P (binary search)


def test_prior_bounds_from_other_budgets_narrow_the_search():
    def rec(budget, P, ok):
        return {
            "robot": "panda",
            "budget_bytes": budget,
            "precision": "fp32",
            "trainer": "ppo",
            "P": P,
            "accepted": ok,
        }

    # A smaller network succeeded at 32: 32 suffices here. A bigger one failed at 4: 4 does not.
    prior = [rec(50, 32, True), rec(200, 4, False), rec(50, 2, False), rec(200, 512, True)]
    assert prior_bounds(prior, "panda", 100, "fp32", "ppo") == (4, 32)
    assert prior_bounds(prior, "drv90l", 100, "fp32", "ppo") == (None, None)
    ans, tried = _search(lambda P: P >= 16, records=prior)
    assert ans == 16 and set(tried) <= {8, 16}
    assert next_candidate(None, None, 1, 4096) == 1
    assert next_candidate(4096, None, 1, 4096) is None  # nothing left to try


def _cmd(out, extra=()):
    return [
        sys.executable,
        "-m",
        "star.cli",
        "train",
        "--robot",
        "panda",
        "--budget",
        "1KiB",
        "--trainer",
        "fk",
        "--fk-steps",
        "20",
        "--eval-targets",
        "5",
        "--bank-size",
        "2000",
        "--fine-tune-seconds",
        "0",
        "--out",
        str(out),
        *extra,
    ]


def _partitions(out):
    try:
        return json.loads((out / "pool.json").read_text())["partitions"]
    except (FileNotFoundError, json.JSONDecodeError):
        return {}


def test_killed_run_resumes_without_redoing_partitions(tmp_path):
    out = tmp_path / "pool"
    cmd = _cmd(out, ["--partitions", "4"])
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(cmd, env=env, stderr=subprocess.PIPE, stdout=subprocess.PIPE)
    t0 = time.monotonic()
    while len(_partitions(out)) < 1 and proc.poll() is None and time.monotonic() - t0 < 60:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    first = _partitions(out)
    assert 1 <= len(first) < 4, "kill the run between partitions"
    stamps = {i: (out / e["file"]).stat().st_mtime_ns for i, e in first.items()}
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    final = _partitions(out)
    assert sorted(final) == ["0", "1", "2", "3"]
    for i, e in first.items():  # finished partitions kept, not redone
        assert final[i]["sha256"] == e["sha256"]
        assert (out / e["file"]).stat().st_mtime_ns == stamps[i]
        assert f"partition {i} stored" not in res.stderr
    pool = WeightPool.load(out, "panda")
    assert pool.is_complete() and len(pool.actor(3)) == 5
    # Different options into the same folder are refused, not mixed: another P, or
    # another robot ref (`star train` put the floor at z = 0; _spec has none).
    with pytest.raises(PoolError, match="holds a pool made with"):
        train_pool(replace(_spec(), robot="panda?floor=0.0"), 1024, "fp32", out, P=8)
    with pytest.raises(PoolError, match="another floor"):
        train_pool(_spec(), 1024, "fp32", out, P=4)


def _spec():
    fk = FKConfig(max_steps=20, eval_every=10, batch_size=512, eval_targets=256)
    return TrainSpec(robot="panda", K=5, trainer="fk", fk=fk, eval_targets=5, bank_size=2000)


def _workers_of(pid):
    """Live processes whose parent is pid and that run a multiprocessing worker."""
    found = []
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            stat = open(f"/proc/{d}/stat").read()
            cmd = open(f"/proc/{d}/cmdline", "rb").read()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        if int(fields[1]) == pid and b"spawn_main" in cmd:
            found.append(int(d))
    return found


def _alive(pid):
    try:
        state = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"  # a zombie has exited; nobody may reap it in a container


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="parent-death signal: Linux")
def test_killing_star_train_ends_its_workers(tmp_path):
    # two seeds: both trained in full, at once (with transfer, 1 would start from 0)
    cmd = _cmd(tmp_path / "pool", ["--partitions", "2", "--workers", "2", "--seeds", "0", "1"])
    cmd[cmd.index("--fk-steps") + 1] = "10000000"  # would train for minutes
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0, workers = time.monotonic(), []
    while len(workers) < 2 and time.monotonic() - t0 < 60:
        time.sleep(0.2)
        workers = _workers_of(proc.pid)
    assert len(workers) == 2, "the workers did not start"
    time.sleep(3)  # let them get into training
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    t0 = time.monotonic()
    while any(_alive(w) for w in workers) and time.monotonic() - t0 < 20:
        time.sleep(0.2)
    assert not any(_alive(w) for w in workers), "workers outlived their parent"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_a_killed_worker_is_a_clear_error(tmp_path):
    # two seeds: both trained in full, at once (with transfer, 1 would start from 0)
    cmd = _cmd(tmp_path / "pool", ["--partitions", "2", "--workers", "2", "--seeds", "0", "1"])
    cmd[cmd.index("--fk-steps") + 1] = "10000000"
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    t0, workers = time.monotonic(), []
    while len(workers) < 2 and time.monotonic() - t0 < 60:
        time.sleep(0.2)
        workers = _workers_of(proc.pid)
    assert workers, "the workers did not start"
    time.sleep(3)
    os.kill(workers[0], signal.SIGKILL)  # as the kernel's out-of-memory killer would
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 1
    assert "a worker process died" in err and "Traceback" not in err


def test_parallel_workers_fill_the_pool(tmp_path):
    pool = train_pool(_spec(), 1024, "fp32", tmp_path / "w", P=2, workers=2)
    assert pool.is_complete()
    assert all(0.0 <= pool.info(i)["success_rate"] <= 1.0 for i in range(2))


def test_a_pool_finished_by_another_command_records_it(tmp_path):
    out = tmp_path / "p"
    train_pool(_spec(), 1024, "fp32", out, P=2, only=[0], command="first --only 0")
    train_pool(_spec(), 1024, "fp32", out, P=2, command="second")
    train_pool(_spec(), 1024, "fp32", out, P=2, command="second")  # nothing left to do
    pool = WeightPool.load(out, "panda")
    assert pool.is_complete()
    assert pool.meta["command"] == "first --only 0"
    assert pool.meta["later_commands"] == ["second"]


def test_search_run_records_and_reuses(tmp_path, capsys):
    out = tmp_path / "s"
    pool = train_pool(_spec(), 1024, "fp32", out, P=None, rho=0.0)
    recs = json.loads((out / "search.json").read_text())["records"]
    assert [r["P"] for r in recs] == [1] and recs[0]["accepted"]
    assert pool.P == 1 and pool.meta["search"]["P"] == 1 and pool.finished() == [0]
    capsys.readouterr()
    train_pool(_spec(), 1024, "fp32", out, P=None, rho=0.0)
    assert "trying P" not in capsys.readouterr().err  # the search is not redone


def test_search_rejudges_records_and_reports_failure(tmp_path):
    out = tmp_path / "s"
    train_pool(_spec(), 1024, "fp32", out, P=None, rho=0.0)
    with pytest.raises(ValueError, match="no P up to 2 reached success 2.0"):
        train_pool(_spec(), 1024, "fp32", out, P=None, rho=2.0, max_P=2)
    recs = json.loads((out / "search.json").read_text())["records"]
    assert [r["P"] for r in recs] == [1, 2]  # P = 1 re-judged as failing, only P = 2 trained


def test_a_second_writer_on_one_pool_is_refused(tmp_path):
    """Two `star train` on one --out would each rewrite pool.json and lose the other's
    partitions; the second is refused while the first holds the pool folder's lock."""
    from star.files import folder_lock

    out = tmp_path / "pool"
    out.mkdir()
    with folder_lock(out, "weight pool"):
        with pytest.raises(PoolError, match=r"another process \(pid \d+\) is writing"):
            train_pool(_spec(), 1024, "fp32", out, P=2, only=[1])
    assert not (out / "pool.json").exists()
    # the lock goes with its holder: a later writer gets in
    train_pool(_spec(), 1024, "fp32", out, P=2, only=[0], command="later")
    assert WeightPool.load(out, "panda").finished() == [0]
