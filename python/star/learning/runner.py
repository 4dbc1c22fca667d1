"""The job runner: runs a plan's jobs on a backend, each once the actors it waits for are
stored, and hands every result to the store as it arrives.

The driver (`run_jobs`, in the `star train` process) is the pool's one writer; a backend
only runs jobs (star.learning.jobs.run_job) and returns their results. Jobs are pure,
seeded functions of their Job record, so where one runs does not change its actor, and
a rerun after a fault gives the same one.

A backend implements the `Backend` protocol:
- `slots`: how many jobs it runs at once (the driver submits no more than that);
- `submit(job)`: start one job (or queue it);
- `wait()`: block until at least one submitted job has finished and return the results
  of those that have; a job that failed raises here (a dead worker: the backend's own
  error, BrokenProcessPool for the process backend);
- `close()`: end its workers (also after an error).
A backend that can tell one job's failure from its own may raise `JobFailed` from
`wait()`: the driver then carries on with every job that does not wait for that one
and raises `JobsFailed`, naming each, at the end (star.learning.ray_backend does).
`backend_for(workers, backend, address)` picks this process (`SerialBackend`),
`ProcessBackend` or Ray (star.learning.ray_backend.RayBackend).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import sys
from collections import Counter
from collections.abc import Mapping
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import replace
from typing import Protocol

from star.learning.jobs import (
    Job,
    JobFailed,
    JobResult,
    batch_of,
    keys_of,
    one_thread,
    run_job,
    trains_ppo_batched,
)
from star.learning.keys import ActorKey
from star.learning.store import ResultStore


class Backend(Protocol):
    """Where jobs run (module docstring)."""

    slots: int

    def submit(self, job: Job) -> None: ...

    def wait(self) -> list[JobResult]: ...

    def close(self) -> None: ...


class JobsFailed(RuntimeError):
    """Jobs that failed (JobFailed) and those left waiting for them; every other job of
    the run was stored, so the same command continues with these."""

    def __init__(self, failed: list[JobFailed], blocked: list[ActorKey]) -> None:
        lines = [f"{f.key} failed: {f.why}" for f in failed]
        if blocked:
            lines.append(f"not started, as they start from those: {', '.join(map(str, blocked))}")
        super().__init__("\n".join(lines))
        self.failed, self.blocked = failed, blocked


class SerialBackend:
    """Every job in this process, one at a time, when the driver waits for it."""

    slots = 1

    def __init__(self) -> None:
        self._queue: list[Job] = []

    def submit(self, job: Job) -> None:
        self._queue.append(job)

    def wait(self) -> list[JobResult]:
        return run_job(self._queue.pop(0))

    def close(self) -> None:
        self._queue.clear()


class ProcessBackend:
    """`workers` spawned processes on this machine, one torch thread each, which end
    when the driver's process does (Linux)."""

    def __init__(self, workers: int) -> None:
        self.slots = workers
        self._ex: ProcessPoolExecutor | None = None
        self._running: set[Future[list[JobResult]]] = set()

    def submit(self, job: Job) -> None:
        if self._ex is None:
            self._ex = ProcessPoolExecutor(
                max_workers=self.slots,
                mp_context=mp.get_context("spawn"),
                initializer=_die_with_parent,
                initargs=(os.getpid(),),
            )
        self._running.add(self._ex.submit(run_job, one_thread(job)))

    def wait(self) -> list[JobResult]:
        finished, self._running = wait(self._running, return_when=FIRST_COMPLETED)
        return [res for f in finished for res in f.result()]

    def close(self) -> None:
        if self._ex is not None:
            self._ex.shutdown(wait=True, cancel_futures=True)
            self._ex = None
        self._running = set()


BACKENDS = ("process", "ray")


def backend_for(workers: int, backend: str = "process", address: str | None = None) -> Backend:
    """Backend "process": this process for one worker, else `workers` processes; "ray":
    Ray tasks on the cluster at `address`, or on a local instance (of `workers` CPUs
    where more than one is asked for, else the machine's)."""
    if backend == "ray":
        from star.learning.ray_backend import RayBackend

        return RayBackend(address, num_cpus=workers if workers > 1 else None)
    if backend != "process":
        raise ValueError(f"backend {backend!r}: one of {', '.join(BACKENDS)}")
    if address is not None:
        raise ValueError("--address is for --backend ray")
    return SerialBackend() if workers <= 1 else ProcessBackend(workers)


def _die_with_parent(parent_pid: int) -> None:
    """In a worker: end when the parent process does (Linux), so that killing `star train`
    does not leave its workers training partitions nobody will store. A restart continues
    PPO partitions from their checkpoints (FK partitions, minutes long, start over)."""
    if sys.platform.startswith("linux"):
        import ctypes
        import signal

        PR_SET_PDEATHSIG = 1
        ctypes.CDLL(None).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
        if os.getppid() != parent_pid:  # the parent was gone before the call
            os._exit(1)


def run_jobs(
    jobs: Mapping[ActorKey, Job], backend: Backend, store: ResultStore, batch: int = 1
) -> None:
    """Run every job whose actor is not stored yet (or is being retrained: store.redo),
    each once the actors it waits for are stored, the ones most transfer jobs wait for
    first (the seeds: all of them), then lowest key first; store each result
    as it lands. batch > 1: the PPO jobs ready at once (jobs.trains_ppo_batched) go to
    the free slots in batches of at most `batch` (jobs.batch_of: their PPO runs train
    together), as evenly as the slots allow; the other jobs, and the ones transfer jobs
    wait for, one each."""
    have = store.finished()
    pending = {k: job for k, job in jobs.items() if k not in have or k in store.redo}
    for k, job in pending.items():
        missing = [d.partition for d in job.after if d not in pending and d not in have]
        if missing:
            raise ValueError(
                f"{k} starts from partition(s) {missing}, which are neither trained "
                "nor asked for: add them to --only"
            )
    # an actor transfer jobs start from (a seed) goes alone: in a batch it would hold
    # them back until the whole batch is done; the more wait for it, the sooner it starts
    waiters = Counter(d for job in pending.values() if job.kind == "transfer" for d in job.after)
    running: dict[ActorKey, set[ActorKey]] = {}  # a submission's key -> actors not back yet
    failed: list[JobFailed] = []
    blocked: list[ActorKey] = []
    while pending or running:
        lost = {f.key for f in failed} | set(blocked)
        for k in sorted(k for k, job in pending.items() if any(d in lost for d in job.after)):
            del pending[k]
            blocked.append(k)
        done = store.done()
        ready = sorted(k for k, job in pending.items() if all(d in done for d in job.after))
        batched = [k for k in ready if batch > 1 and trains_ppo_batched(pending[k])
                   and k not in waiters]  # fmt: skip
        free = backend.slots - len(running)
        for group in _groups(ready, batched, free, batch, waiters, backend.slots):
            chosen = [_with_sources(pending.pop(k), store) for k in group]
            job = chosen[0] if len(chosen) == 1 else batch_of(chosen)
            backend.submit(job)
            running[job.key] = set(keys_of(job))
        if not running:
            if not pending:
                break  # the rest wait for failed jobs
            # cannot happen: every dependency is a seed or nearer one
            raise RuntimeError(f"{', '.join(map(str, sorted(pending)))} wait on each other")
        try:
            results = backend.wait()
        except JobFailed as exc:  # a batch fails as a whole
            failed += [JobFailed(k, exc.why) for k in sorted(running.pop(exc.key))]
            continue
        for res in results:
            sub = next(s for s, keys in running.items() if res.key in keys)
            running[sub].discard(res.key)
            if not running[sub]:
                del running[sub]
            store.put(res)
    if failed:
        raise JobsFailed(failed, blocked)


def _groups(
    ready: list[ActorKey],
    batched: list[ActorKey],
    free: int,
    batch: int,
    waiters: Mapping[ActorKey, int] | None = None,
    slots: int | None = None,
) -> list[list[ActorKey]]:
    """The ready actors to submit now, at most one submission per free slot, those most
    jobs wait for first (`waiters`: actor -> how many; the seeds, which every transfer
    job waits for, before a family sector one neighbour waits for), then lowest key
    first: those in `batched` in batches of at most `batch`, split evenly over all the
    backend's `slots` (so that a slot freed a moment later gets its share; 15 inner
    actors ready while one of two slots was free went to it as one batch, and the other
    slot stood idle for 18 minutes), the others one each."""
    waiters = waiters or {}
    if free <= 0 or not ready:
        return []
    slots = max(free, slots or free)
    take = batched[: slots * batch]
    n = min(slots, len(take)) if take else 1
    size = max(1, -(-len(take) // n))  # ceil
    units = [take[i : i + size] for i in range(0, len(take), size)]
    units += [[k] for k in ready if k not in set(batched)]
    return sorted(units, key=lambda u: (-waiters.get(u[0], 0), u[0]))[:free]


def _with_sources(job: Job, store: ResultStore) -> Job:
    """A transfer job with the stored actors it starts from (the driver reads them, so
    a worker needs no access to the pool)."""
    if job.kind != "transfer":
        return job
    return replace(job, sources={d.partition: store.layers(d) for d in job.after})


__all__ = [
    "BACKENDS",
    "Backend",
    "JobFailed",
    "JobsFailed",
    "ProcessBackend",
    "SerialBackend",
    "backend_for",
    "run_jobs",
]
