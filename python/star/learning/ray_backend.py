"""Ray as a job runner backend (star.learning.runner.Backend): each job a Ray task, on a
local Ray instance or on a cluster (`star train ... --backend ray [--address ADDR]`).

Ray is an optional extra (`pip install ".[ray]"`), imported only here and only when this
backend is made. What the design leans on (docs/training.md, "Training on a cluster"):
- a job is a pure, seeded function of its Job record (star.learning.jobs), so a task Ray
  reruns on another worker gives the same actor; the driver alone writes the pool;
- a task whose worker (or node) dies is retried by Ray up to `max_retries` times; once
  those are spent, `wait()` raises JobFailed naming the actor, and the runner carries on
  with every job that does not start from it (a rerun of the command trains it);
- a task whose own code raises is not retried (retry_exceptions=False: it would fail the
  same way) but reported, with the exception, the same way;
- nothing is read from a shared file system: a job travels with its spec (configurations
  and seed), the stored actors it starts from and, for a user's arm, the arm file's bytes
  (star.learning.jobs.portable); results come back as arrays and records. A worker that
  runs another star than the driver refuses the job (StarVersionError), naming both.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any

from star.learning.jobs import Job, JobFailed, JobResult, StarVersionError, portable, run_job

MAX_RETRIES = 3  # Ray's default: reruns of a task whose worker died


def import_ray() -> Any:
    """The ray module, or a ValueError saying how to install it."""
    try:
        import ray
    except ImportError:
        raise ValueError(
            '--backend ray needs Ray, an optional extra: pip install ".[ray]" '
            '(or pip install "star-robotics[ray]")'
        ) from None
    return ray


class RayBackend:
    """Jobs as Ray tasks of one CPU each. address: a running cluster's ("HEAD:6379"), or
    None for a local instance of num_cpus CPUs (None: the machine's); an instance this
    process already joined is used as it is. slots: the cluster's CPUs when it starts.

    fn: the function a task runs (run_job; a test swaps in one that kills its worker)."""

    def __init__(
        self,
        address: str | None = None,
        num_cpus: int | None = None,
        max_retries: int = MAX_RETRIES,
        fn: Callable[[Job], JobResult] = run_job,
    ) -> None:
        ray = self._ray = import_ray()
        self._started = not ray.is_initialized()
        if self._started:
            if address is not None:
                ray.init(address=address, log_to_driver=True)
            else:
                ray.init(num_cpus=num_cpus, include_dashboard=False)
        self.slots = max(1, int(ray.cluster_resources().get("CPU", 1)))
        self.max_retries = max_retries
        self._task = ray.remote(num_cpus=1, max_retries=max_retries, retry_exceptions=False)(fn)
        self._running: dict[Any, Job] = {}  # ObjectRef -> its job

    def submit(self, job: Job) -> None:
        one_thread = replace(job, spec=replace(job.spec, threads=1))
        self._running[self._task.remote(portable(one_thread))] = job

    def wait(self) -> list[JobResult]:
        ray = self._ray
        ready, _ = ray.wait(list(self._running), num_returns=1)
        ref = ready[0]
        job = self._running.pop(ref)
        try:
            return [ray.get(ref)]
        except ray.exceptions.RayTaskError as exc:  # the job's own code raised
            cause = exc.cause if exc.cause is not None else exc
            if isinstance(cause, StarVersionError):
                raise JobFailed(job.key, f"refused: {cause}") from None
            raise JobFailed(
                job.key,
                f"raised {type(cause).__name__}: {cause} (not retried: it would fail the same way)",
            ) from None
        except ray.exceptions.RayError as exc:  # its worker or node died, on every try
            raise JobFailed(
                job.key,
                f"its worker died on each of {self.max_retries + 1} tries ({type(exc).__name__})",
            ) from None

    def close(self) -> None:
        ray = self._ray
        for ref in self._running:
            ray.cancel(ref, force=True)
        self._running = {}
        if self._started and ray.is_initialized():
            ray.shutdown()
            self._started = False


__all__ = ["MAX_RETRIES", "RayBackend", "import_ray"]
